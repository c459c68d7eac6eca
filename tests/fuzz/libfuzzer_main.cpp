// The libFuzzer binary of one entry point (clang, -DENDODEPTH_LIBFUZZER=ON): ENDODEPTH_FUZZ_ENTRY names it.
// An exception other than endodepth::Error escapes LLVMFuzzerTestOneInput and aborts: libFuzzer reports it as
// a crash and writes the input.
#include <cstddef>
#include <cstdint>

#include "tests/fuzz/fuzz_targets.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  return endodepth::fuzz::ENDODEPTH_FUZZ_ENTRY(data, size);
}
