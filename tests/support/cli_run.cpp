#include "tests/support/cli_run.h"

#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iterator>

namespace endodepth::testing {

CliResult runCli(const std::string& binary, const std::string& args, const std::string& env,
                 bool split_stderr) {
  std::string err_path;
  if (split_stderr) {
    std::string tmpl = "/tmp/endodepth_cli_err_XXXXXX";
    const int fd = ::mkstemp(tmpl.data());
    if (fd < 0) return {-1, "", "mkstemp failed"};
    ::close(fd);
    err_path = tmpl;
  }
  const std::string cmd =
      env + " " + binary + " " + args + (split_stderr ? " 2>" + err_path : std::string(" 2>&1"));
  FILE* p = ::popen(cmd.c_str(), "r");
  if (p == nullptr) return {-1, "", "popen failed: " + cmd};
  CliResult r;
  std::array<char, 4096> buf{};
  while (std::fgets(buf.data(), static_cast<int>(buf.size()), p) != nullptr) r.out += buf.data();
  const int st = ::pclose(p);
  r.status = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  if (split_stderr) {
    std::ifstream f(err_path);
    r.err.assign(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
    std::remove(err_path.c_str());
  }
  return r;
}

}  // namespace endodepth::testing
