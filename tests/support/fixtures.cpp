#include "tests/support/fixtures.h"

#include <cstdlib>
#include <fstream>
#include <iterator>
#include <map>
#include <memory>
#include <mutex>

#ifndef ENDODEPTH_REFERENCE_DIR
#define ENDODEPTH_REFERENCE_DIR "tests/reference/data"
#endif
#ifndef ENDODEPTH_SHARED_DATA_DIR
#define ENDODEPTH_SHARED_DATA_DIR "../shared/data"
#endif

namespace fs = std::filesystem;

namespace endodepth::testing {

fs::path referenceDir() {
  return fs::path(ENDODEPTH_REFERENCE_DIR);
}

const SafetensorsFile& fixture(const std::string& file) {
  static std::mutex mutex;
  static std::map<std::string, std::unique_ptr<SafetensorsFile>> cache;
  std::lock_guard<std::mutex> lock(mutex);
  auto it = cache.find(file);
  if (it == cache.end()) {
    it = cache.emplace(file, std::make_unique<SafetensorsFile>(readSafetensors(referenceDir() / file))).first;
  }
  return *it->second;
}

std::vector<float> fixtureValues(const std::string& file, const std::string& name) {
  return fixture(file).at(name).toFloat();
}

Shape fixtureShape(const std::string& file, const std::string& name) {
  return fixture(file).at(name).shape;
}

std::optional<fs::path> sharedDataDir() {
  if (const char* env = std::getenv("ENDODEPTH_TEST_DATA"); env != nullptr && *env != '\0') {
    if (fs::is_directory(env)) return fs::path(env);
    return std::nullopt;
  }
  const fs::path p(ENDODEPTH_SHARED_DATA_DIR);
  if (fs::is_directory(p)) return fs::weakly_canonical(p);
  return std::nullopt;
}

std::string readFileBytes(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>()};
}

void flipBit(const fs::path& p, std::uintmax_t from_end, unsigned char mask) {
  std::fstream f(p, std::ios::in | std::ios::out | std::ios::binary);
  const auto off = static_cast<std::streamoff>(fs::file_size(p) - from_end);
  f.seekg(off);
  char c = 0;
  f.get(c);
  f.seekp(off);
  f.put(static_cast<char>(c ^ static_cast<char>(mask)));
}

}  // namespace endodepth::testing
