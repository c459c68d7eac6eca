// Helpers shared by the endodepth_bench translation units (bench_main.cpp, bench_sttr.cpp).
#pragma once

#include <benchmark/benchmark.h>

#include <map>
#include <string>

#include "runtime/context.h"

namespace endodepth::bench {

// --profile: the per-kernel table of each benchmark's last run (Google Benchmark calls a benchmark function
// several times while it settles the iteration count; the last call is the measured one).
inline std::map<std::string, std::string>& profileReports() {
  static std::map<std::string, std::string> reports;
  return reports;
}

struct ProfileScope {
  // name: the benchmark's name with its first `nargs` arguments (benchmark 1.7's State has no name()).
  ProfileScope(const benchmark::State& state, const char* func, int nargs) : name(func) {
    for (int i = 0; i < nargs; ++i) {
      name.push_back('/');
      name.append(std::to_string(state.range(i)));
    }
    auto& ctx = Context::global();
    ctx.finish();
    if (ctx.profiler().enabled()) ctx.profiler().reset();
  }
  ~ProfileScope() {
    auto& ctx = Context::global();
    if (ctx.profiler().enabled()) profileReports()[name] = ctx.profiler().report();
  }
  ProfileScope(const ProfileScope&) = delete;
  ProfileScope& operator=(const ProfileScope&) = delete;
  std::string name;
};

}  // namespace endodepth::bench
