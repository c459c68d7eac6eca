// Errors raised by the runtime. Every message names what failed (op, file, device) so that a user can act on
// it.
#pragma once

#include <stdexcept>
#include <string>

namespace endodepth {

// Base class of every error the product throws on purpose; the CLI prints what() and exits non-zero.
class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& msg) : std::runtime_error(msg) {}
};

// An OpenCL call failed: carries the call, the error code and its symbolic name.
class ClError : public Error {
 public:
  ClError(const std::string& what, int code);
  int code() const { return code_; }

 private:
  int code_;
};

// A kernel program failed to build: carries the file, the kernel asked for, the device and the whole build
// log.
class BuildError : public Error {
 public:
  BuildError(const std::string& file, const std::string& kernel, const std::string& device,
             const std::string& options, const std::string& log);
  const std::string& log() const { return log_; }

 private:
  std::string log_;
};

// Symbolic name of an OpenCL error code ("CL_OUT_OF_RESOURCES"), or "CL_ERROR(<code>)".
std::string clErrorName(int code);

// Throws ClError when code != CL_SUCCESS.
void checkCl(int code, const char* what);

}  // namespace endodepth
