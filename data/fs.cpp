#include "data/fs.h"

#include <fmt/format.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cctype>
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

}  // namespace endodepth::data
