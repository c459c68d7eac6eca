// Helpers for the data/ tests: the real fixtures (skipped when absent) and scratch folders.
#pragma once

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <random>
#include <string>

#include "tests/support/fixtures.h"

namespace endodepth::data::test {

namespace fs = std::filesystem;

// The fixture folder `sub` of the shared real-data folder, or an empty path when it is absent.
inline fs::path fixtureDir(const std::string& sub) {
  const auto root = endodepth::testing::sharedDataDir();
  if (!root) return {};
  const fs::path p = *root / sub;
  std::error_code ec;
  return fs::is_directory(p, ec) ? p : fs::path();
}

// Skips the test with a clear message when the fixture folder is missing.
#define ENDODEPTH_REQUIRE_FIXTURE(var, sub)                                                              \
  const ::std::filesystem::path var = ::endodepth::data::test::fixtureDir(sub);                          \
  if (var.empty()) {                                                                                     \
    GTEST_SKIP() << "real-data fixture '" << (sub) << "' not found (set ENDODEPTH_TEST_DATA or provide " \
                 << "../shared/data beside the checkout)";                                               \
  }

// A fresh folder under the system temp dir, removed on destruction.
class ScratchDir {
 public:
  ScratchDir() {
    std::random_device rd;
    path_ = fs::temp_directory_path() /
            ("endodepth_data_test_" + std::to_string(::getpid()) + "_" + std::to_string(rd()));
    fs::create_directories(path_);
  }
  ~ScratchDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  ScratchDir(const ScratchDir&) = delete;
  ScratchDir& operator=(const ScratchDir&) = delete;
  const fs::path& path() const { return path_; }
  fs::path operator/(const std::string& s) const { return path_ / s; }

 private:
  fs::path path_;
};

// Expects `fn` to throw endodepth::Error whose message contains every one of `needles`.
#define ENDODEPTH_EXPECT_ERROR(stmt, ...)                                                 \
  do {                                                                                    \
    try {                                                                                 \
      stmt;                                                                               \
      ADD_FAILURE() << "expected endodepth::Error from: " #stmt;                          \
    } catch (const ::endodepth::Error& e) {                                               \
      for (const std::string& needle : std::initializer_list<std::string>{__VA_ARGS__}) { \
        EXPECT_NE(std::string(e.what()).find(needle), std::string::npos)                  \
            << "error message '" << e.what() << "' lacks '" << needle << "'";             \
      }                                                                                   \
    }                                                                                     \
  } while (0)

}  // namespace endodepth::data::test
