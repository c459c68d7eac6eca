// Fuzz entry points for the file parsers, one per parser: each takes the bytes of a file, hands them to the
// parser (through a temporary file when the parser only takes a path) and returns 0. A rejection with
// endodepth::Error is the expected outcome for a bad file; everything else escapes to the caller and is a
// finding: another exception, a crash, a sanitizer report, a huge allocation, a hang. Used by endodepth_fuzz
// (tests/fuzz/fuzz_main.cpp, a seeded mutation loop run by CTest) and, with clang, by the libFuzzer binaries
// (tests/fuzz/libfuzzer_main.cpp). See docs/testing.md, "Fuzzing".
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace endodepth::fuzz {

int fuzzPfm(const std::uint8_t* data, std::size_t size);          // data/io_depth.h readPfm
int fuzzSafetensors(const std::uint8_t* data, std::size_t size);  // runtime/safetensors.h readSafetensors
int fuzzCalibJson(const std::uint8_t* data, std::size_t size);    // data/calib.h readCalibJson (calib.json)
int fuzzStereoCalib(const std::uint8_t* data,
                    std::size_t size);  // data/calib.h loadStereoCalib (FileStorage)
int fuzzMiddleburyCalib(const std::uint8_t* data, std::size_t size);   // data/calib.h loadMiddleburyCalib
int fuzzHamlynIntrinsics(const std::uint8_t* data, std::size_t size);  // data/calib.h loadHamlynIntrinsics

struct Target {
  const char* name;  // --target NAME, tests/fuzz/regressions/NAME/
  int (*run)(const std::uint8_t* data, std::size_t size);
  std::vector<std::string> (*seeds)();  // small valid files of the format, generated in code
};

// The message of the endodepth::Error the last call of an entry point swallowed ("" when the parser accepted
// the input): the mutation loop keeps inputs with new messages.
const std::string& lastRejection();

// Every target, in a fixed order.
const std::vector<Target>& targets();
// The target called `name`, or nullptr.
const Target* findTarget(const std::string& name);

}  // namespace endodepth::fuzz
