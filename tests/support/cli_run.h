// Running the endodepth binary from a test as a user would, with its exit status and what it printed. Test targets
// that use it define ENDODEPTH_BINARY="$<TARGET_FILE:endodepth>" and depend on the endodepth target
// (tests/CMakeLists.txt).
#pragma once

#include <string>

namespace endodepth::testing {

struct CliResult {
  int status = -1;  // exit status (-1 when the process did not exit normally)
  std::string out;  // stdout (and stderr too, unless split)
  std::string err;  // stderr when split, else empty
};

// Runs `<env> <binary> <args>` through the shell (quote paths with spaces); `env` is prepended verbatim
// ("A=1 B=2"). With `split_stderr`, stderr goes to `err` (e.g. to parse a JSON object from stdout), else it is
// interleaved into `out`.
CliResult runCli(const std::string& binary, const std::string& args, const std::string& env = "",
                 bool split_stderr = false);

}  // namespace endodepth::testing
