// safetensors files (https://huggingface.co/docs/safetensors): an 8-byte little-endian header length, a JSON
// header {name: {dtype, shape, data_offsets}, "__metadata__": {...}}, then the raw little-endian data. Used
// for weights, checkpoints and the PyTorch-generated test fixtures. Host-side only.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "runtime/tensor.h"

namespace endodepth {

struct HostTensor {
  std::string dtype;  // "F32", "F64", "I64", "I32", "U8", ...
  Shape shape;
  std::vector<std::uint8_t> data;

  std::int64_t numel() const { return shapeNumel(shape); }
  // Values converted to float / double (F32, F64, I32, I64, U8, BOOL); throws for other dtypes.
  std::vector<float> toFloat() const;
  std::vector<double> toDouble() const;
  static HostTensor fromFloat(const std::vector<float>& v, const Shape& shape);
};

struct SafetensorsFile {
  std::map<std::string, HostTensor> tensors;
  std::map<std::string, std::string> metadata;

  bool contains(const std::string& name) const { return tensors.count(name) != 0; }
  // The tensor called `name`; throws naming the file's path (if known) and the missing name.
  const HostTensor& at(const std::string& name) const;
  std::string path;  // where it was read from (for messages)
};

// The metadata entry holding a file's checksum, "fnv1a64:<16 hex digits>": 64-bit FNV-1a over the metadata
// (but this entry) and every tensor's name, dtype, shape and data, in name order (safetensorsChecksum).
inline constexpr const char* kChecksumKey = "endodepth.checksum";
std::string safetensorsChecksum(const SafetensorsFile& file);
// 64-bit FNV-1a of `n` bytes continuing from `h` (0xcbf29ce484222325 to start).
std::uint64_t fnv1a64(const void* data, std::size_t n, std::uint64_t h = 0xcbf29ce484222325ull);

// Reads a whole file. Errors (missing file, truncated data, bad JSON, offsets out of range) name the file. A file
// with a checksum (kChecksumKey) is verified: a mismatch is an error saying the file is corrupt; files without
// one (older files, other writers) load unchecked.
SafetensorsFile readSafetensors(const std::filesystem::path& path);

// Writes atomically: to `<path>.tmp.<pid>` then rename, so an interrupted write leaves any previous file
// intact. The checksum entry is computed and added (replacing one in `file.metadata`).
void writeSafetensors(const std::filesystem::path& path, const SafetensorsFile& file);

// Device tensor -> host F32 tensor (synchronises).
HostTensor toHostTensor(const Tensor& t);

}  // namespace endodepth
