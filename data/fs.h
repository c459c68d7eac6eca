// File-system helpers shared by the data readers and writers: existence checks that throw a clear error,
// atomic writes (temporary file in the destination folder + rename, so a reader never sees a half-written
// file), and directory listing in a stable order.
#pragma once

#include <filesystem>
#include <functional>
#include <string>
#include <string_view>
#include <vector>

namespace endodepth::data {

namespace fs = std::filesystem;

// Throws endodepth::Error("<what>: file not found: <path>") when `path` is not a regular file.
void requireFile(const fs::path& path, std::string_view what);

// Throws when `path` is not a directory.
void requireDir(const fs::path& path, std::string_view what);

// Creates `dir` and its parents; throws with the OS's reason on failure.
void makeDirs(const fs::path& dir);

// A temporary sibling of `dest` that keeps its extension (so extension-driven encoders such as cv::imwrite
// pick the right format): "<dir>/.<stem>.tmp-<pid>-<n><ext>".
fs::path tempSibling(const fs::path& dest);

// Atomically writes `dest`: calls `writer(tmp)` to produce a temporary sibling, then renames it over `dest`.
// On any failure the temporary file is removed and the error is re-thrown naming `dest`.
void writeAtomic(const fs::path& dest, const std::function<void(const fs::path& tmp)>& writer);

// Atomically writes `bytes` to `dest`.
void writeFileAtomic(const fs::path& dest, std::string_view bytes);

// Reads a whole file; throws naming the file when it cannot be opened.
std::string readFile(const fs::path& path, std::string_view what);

// Regular files in `dir` whose extension (lower-case, with the dot) is one of `exts`, sorted by file name.
std::vector<fs::path> listFiles(const fs::path& dir, const std::vector<std::string>& exts);

// Lower-case extension with the dot (".png"); "" when none.
std::string lowerExt(const fs::path& path);

}  // namespace endodepth::data
