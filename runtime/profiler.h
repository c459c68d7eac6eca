// Per-kernel device time from OpenCL profiling events (enabled by --profile / Context option `profiling`).
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "runtime/cl.h"

namespace endodepth {

struct KernelTiming {
  std::string name;
  std::uint64_t calls = 0;
  double total_ms = 0.0;
};

class Profiler {
 public:
  bool enabled() const { return enabled_; }
  void setEnabled(bool on) { enabled_ = on; }

  // Keeps the event of one launch; events are resolved lazily (in batches, and by report()).
  void record(const std::string& name, cl::Event event);
  // Resolves every pending event (waits for them) into the totals.
  void collect();
  // Totals per kernel name, largest total first.
  std::vector<KernelTiming> timings();
  // A table: kernel, calls, total ms, mean us, share of the total.
  std::string report();
  // Drops the timings and the counts.
  void reset();

  // Launches per kernel name while counting is on: no events, so any queue (tests that check which kernels ran).
  bool counting() const { return counting_; }
  void setCounting(bool on) { counting_ = on; }
  void count(const char* name) { ++counts_[name]; }
  const std::map<std::string, std::uint64_t, std::less<>>& counts() const { return counts_; }

 private:
  bool enabled_ = false;
  std::vector<std::pair<std::string, cl::Event>> pending_;
  std::map<std::string, KernelTiming> totals_;
  bool counting_ = false;
  std::map<std::string, std::uint64_t, std::less<>> counts_;
};

}  // namespace endodepth
