// An environment variable set for a scope: the tests that compare two kernel paths chosen by ENDODEPTH_*
// variables (read on every call) set one for the duration of a run and get the former value, or its absence, back.
#pragma once

#include <cstdlib>
#include <optional>
#include <string>

namespace endodepth::testing {

class ScopedEnv {
 public:
  ScopedEnv(const std::string& name, const std::string& value) : name_(name) {
    if (const char* before = std::getenv(name.c_str())) before_ = before;
    ::setenv(name.c_str(), value.c_str(), 1);
  }
  ~ScopedEnv() {
    if (before_) {
      ::setenv(name_.c_str(), before_->c_str(), 1);
    } else {
      ::unsetenv(name_.c_str());
    }
  }
  ScopedEnv(const ScopedEnv&) = delete;
  ScopedEnv& operator=(const ScopedEnv&) = delete;

 private:
  std::string name_;
  std::optional<std::string> before_;
};

}  // namespace endodepth::testing
