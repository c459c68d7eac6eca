#include "runtime/profiler.h"

#include <fmt/format.h>

#include <algorithm>

namespace endodepth {

void Profiler::record(const std::string& name, cl::Event event) {
  pending_.emplace_back(name, std::move(event));
  if (pending_.size() >= 4096) collect();  // bound the number of live events
}

void Profiler::collect() {
  for (auto& [name, ev] : pending_) {
    ev.wait();
    const auto start = ev.getProfilingInfo<CL_PROFILING_COMMAND_START>();
    const auto end = ev.getProfilingInfo<CL_PROFILING_COMMAND_END>();
    auto& t = totals_[name];
    t.name = name;
    t.calls += 1;
    t.total_ms += static_cast<double>(end - start) * 1e-6;
  }
  pending_.clear();
}

std::vector<KernelTiming> Profiler::timings() {
  collect();
  std::vector<KernelTiming> out;
  for (const auto& [name, t] : totals_) out.push_back(t);
  std::sort(out.begin(), out.end(), [](const auto& a, const auto& b) { return a.total_ms > b.total_ms; });
  return out;
}

std::string Profiler::report() {
  const auto rows = timings();
  double all = 0.0;
  for (const auto& r : rows) all += r.total_ms;
  std::string out =
      fmt::format("{:<36} {:>8} {:>12} {:>12} {:>7}\n", "kernel", "calls", "total ms", "mean us", "share");
  for (const auto& r : rows) {
    out += fmt::format("{:<36} {:>8} {:>12.3f} {:>12.1f} {:>6.1f}%\n", r.name, r.calls, r.total_ms,
                       1e3 * r.total_ms / static_cast<double>(r.calls),
                       all > 0 ? 100.0 * r.total_ms / all : 0.0);
  }
  out += fmt::format("{:<36} {:>8} {:>12.3f}\n", "all kernels", "", all);
  return out;
}

void Profiler::reset() {
  pending_.clear();
  totals_.clear();
  counts_.clear();
}

}  // namespace endodepth
