// Access to PyTorch-generated reference fixtures (tests/reference/data/*.safetensors, made by the scripts in
// tests/reference/) and to the optional real-data fixtures (../shared/data or $ENDODEPTH_TEST_DATA).
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "runtime/safetensors.h"

namespace endodepth::testing {

std::filesystem::path referenceDir();

// A fixture file from referenceDir(), read once per process. Throws (failing the test) when it is missing:
// fixtures are committed, so a missing one is a real error.
const SafetensorsFile& fixture(const std::string& file);

// Convenience: the float values and shape of one tensor of a fixture file.
std::vector<float> fixtureValues(const std::string& file, const std::string& name);
Shape fixtureShape(const std::string& file, const std::string& name);

// The real-data folder: $ENDODEPTH_TEST_DATA if set, else ../shared/data beside the checkout; nullopt if
// absent.
std::optional<std::filesystem::path> sharedDataDir();

// Corrupts a file in place: XORs the byte `from_end` bytes before its end (in a safetensors file, the data section)
// with `mask`.
void flipBit(const std::filesystem::path& p, std::uintmax_t from_end = 5, unsigned char mask = 0x10);

// The bytes of a file ("" when it cannot be read).
std::string readFileBytes(const std::filesystem::path& p);

}  // namespace endodepth::testing
