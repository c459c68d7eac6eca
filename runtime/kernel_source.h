// Kernel sources: where kernels/*.cl (and the shipped weights, models/*.safetensors) are found at run time, and
// `#include "x.h"` resolution.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace endodepth {

// Directories searched for kernels, in order:
//   1. $ENDODEPTH_KERNELS (if set; it must exist)
//   2. <directory of the running binary>/kernels
//   3. <directory of the running binary>/../share/endodepth/kernels   (installed layout)
//   4. the source tree's kernels/ folder, compiled in
std::vector<std::filesystem::path> kernelSearchPath();

// The same search for the shipped weights (models/*.safetensors), except that a set $ENDODEPTH_MODELS is the only
// folder searched:
//   1. $ENDODEPTH_MODELS (if set; it must exist)
//   2. <directory of the running binary>/models
//   3. <directory of the running binary>/../share/endodepth/models   (installed layout)
//   4. the source tree's models/ folder, compiled in
std::vector<std::filesystem::path> modelSearchPath();
// The first directory of modelSearchPath() holding `file`. Throws endodepth::Error listing the search path.
std::filesystem::path findShippedModel(const std::string& file);

// The first directory of kernelSearchPath() holding `file`. Throws endodepth::Error listing the search path.
std::filesystem::path findKernelFile(const std::string& file);

// A kernel file with its `#include "..."` lines expanded recursively (each header once, like #pragma once),
// and
// `#line` directives so that build-log line numbers point into the original files.
struct KernelSource {
  std::filesystem::path path;                // the top-level .cl file
  std::string text;                          // the expanded source given to clCreateProgramWithSource
  std::vector<std::filesystem::path> files;  // every file read (top-level first)
};

// Reads and expands `path`. Includes are resolved relative to the including file's directory. A missing or
// cyclic include is an error naming the including file and line.
KernelSource loadKernelSource(const std::filesystem::path& path);

}  // namespace endodepth
