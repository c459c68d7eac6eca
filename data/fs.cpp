#include "data/fs.h"

#include <fmt/format.h>
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <cerrno>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include "runtime/error.h"

namespace endodepth::data {

void requireFile(const fs::path& path, std::string_view what) {
  std::error_code ec;
  if (!fs::exists(path, ec)) throw Error(fmt::format("{}: file not found: {}", what, path.string()));
  if (!fs::is_regular_file(path, ec))
    throw Error(fmt::format("{}: not a regular file: {}", what, path.string()));
}

void requireDir(const fs::path& path, std::string_view what) {
  std::error_code ec;
  if (!fs::is_directory(path, ec)) throw Error(fmt::format("{}: folder not found: {}", what, path.string()));
}

void makeDirs(const fs::path& dir) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw Error(fmt::format("cannot create folder {}: {}", dir.string(), ec.message()));
}

fs::path tempSibling(const fs::path& dest) {
  static std::atomic<unsigned long> counter{0};
  const auto n = counter.fetch_add(1);
  const std::string name = fmt::format(".{}.tmp-{}-{}{}", dest.stem().string(), static_cast<long>(::getpid()),
                                       n, dest.extension().string());
  return dest.parent_path() / name;
}

void writeAtomic(const fs::path& dest, const std::function<void(const fs::path& tmp)>& writer) {
  const fs::path tmp = tempSibling(dest);
  try {
    writer(tmp);
    std::error_code ec;
    if (!fs::is_regular_file(tmp, ec)) throw Error("the encoder produced no file");
    fs::rename(tmp, dest, ec);
    if (ec) throw Error(fmt::format("rename from {} failed: {}", tmp.string(), ec.message()));
  } catch (const std::exception& e) {
    std::error_code ec;
    fs::remove(tmp, ec);
    throw Error(fmt::format("cannot write {}: {}", dest.string(), e.what()));
  }
}

void writeFileAtomic(const fs::path& dest, std::string_view bytes) {
  writeAtomic(dest, [&](const fs::path& tmp) {
    std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
    if (!f) throw Error("cannot open a temporary file for writing");
    f.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    f.flush();
    if (!f) throw Error("write failed (disk full?)");
  });
}

std::string readFile(const fs::path& path, std::string_view what) {
  requireFile(path, what);
  std::ifstream f(path, std::ios::binary);
  if (!f) throw Error(fmt::format("{}: cannot open {}", what, path.string()));
  std::ostringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

std::string lowerExt(const fs::path& path) {
  std::string e = path.extension().string();
  std::transform(e.begin(), e.end(), e.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return e;
}

std::vector<fs::path> listFiles(const fs::path& dir, const std::vector<std::string>& exts) {
  requireDir(dir, "listing");
  std::vector<fs::path> out;
  for (const auto& entry : fs::directory_iterator(dir)) {
    if (!entry.is_regular_file()) continue;
    if (entry.path().filename().string().starts_with(".")) continue;
    const std::string e = lowerExt(entry.path());
    if (std::find(exts.begin(), exts.end(), e) != exts.end()) out.push_back(entry.path());
  }
  std::sort(out.begin(), out.end(),
            [](const fs::path& a, const fs::path& b) { return a.filename() < b.filename(); });
  return out;
}

namespace {

// The path with links and "..", "." resolved as far as it exists.
fs::path resolved(const fs::path& p) {
  std::error_code ec;
  fs::path r = fs::weakly_canonical(fs::absolute(p, ec), ec);
  return ec ? fs::absolute(p).lexically_normal() : r;
}

bool sameFile(const fs::path& a, const fs::path& b) {
  std::error_code ec;
  if (fs::exists(a, ec) && fs::exists(b, ec)) {
    const bool eq = fs::equivalent(a, b, ec);
    if (!ec) return eq;
  }
  return resolved(a) == resolved(b);
}

// True when `p` is `dir` or lies inside it.
bool inside(const fs::path& p, const fs::path& dir) {
  const fs::path rp = resolved(p), rd = resolved(dir);
  auto d = rd.begin(), q = rp.begin();
  for (; d != rd.end(); ++d, ++q) {
    if (d->empty()) continue;  // a trailing separator
    if (q == rp.end() || *q != *d) return false;
  }
  return true;
}

constexpr const char* kOutputMarker = ".endodepth-output";

}  // namespace

void refuseOverwrite(const fs::path& out, std::string_view out_flag, const std::vector<NamedPath>& inputs) {
  for (const NamedPath& in : inputs) {
    if (in.path.empty()) continue;
    if (sameFile(out, in.path)) {
      throw Error(
          fmt::format("{} {} is the same file as {} {}: the output would overwrite the input; choose "
                      "another output path",
                      out_flag, out.string(), in.flag, in.path.string()));
    }
  }
}

void refuseOutputDir(const fs::path& dir, std::string_view dir_flag, const std::vector<NamedPath>& inputs) {
  for (const NamedPath& in : inputs) {
    if (in.path.empty()) continue;
    if (inside(in.path, dir)) {
      throw Error(
          fmt::format("{} {} holds {} {}: the outputs could overwrite the input; choose another output "
                      "folder",
                      dir_flag, dir.string(), in.flag, in.path.string()));
    }
  }
}

StagedDir::StagedDir(fs::path dir, std::string command, std::string_view flag)
    : shown_(std::move(dir)), command_(std::move(command)) {
  if (shown_.empty()) throw Error(fmt::format("{}: empty path", flag));
  dir_ = fs::absolute(shown_).lexically_normal();
  if (!dir_.has_filename()) dir_ = dir_.parent_path();  // "out/" -> "out"
  std::error_code ec;
  const fs::file_status st = fs::status(dir_, ec);
  if (fs::exists(st)) {
    if (!fs::is_directory(st))
      throw Error(fmt::format("{} {}: exists and is not a folder", flag, shown_.string()));
    const bool empty = fs::is_empty(dir_, ec);
    if (ec)
      throw Error(fmt::format("{} {}: cannot read the folder: {}", flag, shown_.string(), ec.message()));
    if (!empty) {
      std::string owner;
      if (fs::is_regular_file(dir_ / kOutputMarker, ec)) {
        std::ifstream f(dir_ / kOutputMarker);
        std::getline(f, owner);
      }
      if (owner != command_) {
        throw Error(fmt::format(
            "{} {}: the folder is not empty and {}; choose a new folder (it is created) or remove this one",
            flag, shown_.string(),
            owner.empty() ? "was not written by endodepth" : fmt::format("holds the output of `{}`", owner)));
      }
    }
  }
  if (dir_ == dir_.root_path())
    throw Error(fmt::format("{} {}: cannot write into the root folder", flag, shown_.string()));
  partial_ = dir_.parent_path() /
             fmt::format(".{}.partial-{}", dir_.filename().string(), static_cast<long>(::getpid()));
  // Partial or old folders of runs that were killed (their process is gone) are removed.
  for (const char* kind : {".partial-", ".old-"}) {
    const std::string prefix = fmt::format(".{}{}", dir_.filename().string(), kind);
    for (const auto& e : fs::directory_iterator(dir_.parent_path(), ec)) {
      const std::string name = e.path().filename().string();
      if (name.rfind(prefix, 0) != 0) continue;
      char* end = nullptr;
      const long pid = std::strtol(name.c_str() + prefix.size(), &end, 10);
      if (end == nullptr || *end != '\0' || pid <= 0) continue;
      if (::kill(static_cast<pid_t>(pid), 0) != 0 && errno == ESRCH) {
        std::error_code rec;
        fs::remove_all(e.path(), rec);
      }
    }
  }
}

StagedDir::~StagedDir() {
  if (created_ && !committed_) {
    std::error_code ec;
    fs::remove_all(partial_, ec);
  }
}

const fs::path& StagedDir::path() {
  if (!created_) {
    std::error_code ec;
    fs::remove_all(partial_, ec);
    makeDirs(partial_);
    created_ = true;
  }
  return partial_;
}

void StagedDir::commit() {
  path();
  writeFileAtomic(partial_ / kOutputMarker, command_ + "\n");
  std::error_code ec;
  fs::path old;
  if (fs::exists(dir_, ec)) {
    old = dir_.parent_path() /
          fmt::format(".{}.old-{}", dir_.filename().string(), static_cast<long>(::getpid()));
    fs::remove_all(old, ec);
    fs::rename(dir_, old, ec);
    if (ec) throw Error(fmt::format("cannot replace {}: {}", shown_.string(), ec.message()));
  }
  fs::rename(partial_, dir_, ec);
  if (ec) {
    const std::string why = ec.message();
    if (!old.empty()) fs::rename(old, dir_, ec);  // put the earlier result back
    throw Error(fmt::format("cannot move the results into {}: {}", shown_.string(), why));
  }
  committed_ = true;
  if (!old.empty()) fs::remove_all(old, ec);
}

}  // namespace endodepth::data
