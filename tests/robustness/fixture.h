// The inputs of the bad-input battery (tests/robustness/test_robustness.cpp): a small synthetic dataset, weights,
// calibrations, and damaged copies of each (truncated, corrupt, NaN, huge headers). Built once per build tree,
// under a lock, so that the battery's processes share it; every case checks afterwards that none of it changed.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <string>

namespace endodepth::robustness {

namespace fs = std::filesystem;

// The fixture folder, built on first use (by whichever test process comes first) and rebuilt when a file in it no
// longer has the content it was built with.
const fs::path& fixtureDir();

// Relative path -> FNV-1a 64 of the content, for every file under `dir` (folders as entries with hash 0).
std::map<std::string, std::uint64_t> hashTree(const fs::path& dir);

}  // namespace endodepth::robustness
