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

// An input of a command, for the checks below: its path and the flag (or description) that named it.
struct NamedPath {
  fs::path path;
  std::string flag;
};

// Throws, before anything is written, when the output file `out` (given by `out_flag`) is one of the inputs (the
// same file, also through links or another spelling of the path).
void refuseOverwrite(const fs::path& out, std::string_view out_flag, const std::vector<NamedPath>& inputs);

// Throws when the output folder `dir` is, or holds, one of the inputs (a command that writes files into `dir`
// could replace them).
void refuseOutputDir(const fs::path& dir, std::string_view dir_flag, const std::vector<NamedPath>& inputs);

// An output folder written all at once. Files go to a hidden sibling "<parent>/.<name>.partial-<pid>"; commit()
// puts it in place of `dir`. A StagedDir destroyed without commit() (an error) removes the partial folder, so a
// failed run leaves nothing behind and an earlier result stays untouched.
//
// `dir` may be absent, an empty folder, or a folder an earlier commit() of the same `command` wrote (it holds the
// marker file ".endodepth-output"); such a folder is replaced whole. Any other folder is refused by the
// constructor, so a user's own files are never deleted.
class StagedDir {
 public:
  StagedDir(fs::path dir, std::string command, std::string_view flag = "--out");
  ~StagedDir();
  StagedDir(const StagedDir&) = delete;
  StagedDir& operator=(const StagedDir&) = delete;

  // Where to write now (the partial folder, created on first use).
  const fs::path& path();
  // Where the files will be after commit() (the folder the user named), for messages and summaries.
  const fs::path& final() const { return shown_; }
  // Moves the partial folder into place.
  void commit();

 private:
  fs::path shown_, dir_, partial_;  // as given, absolute, the partial folder
  std::string command_;
  bool created_ = false, committed_ = false;
};

}  // namespace endodepth::data
