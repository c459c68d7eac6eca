// `endodepth bench --what train-step|infer --size HxW [--repeat N] [--device ...]`: times whole STTR-light steps
// (train/whole_step.h: random weights, one synthetic pair rendered at the size) on the selected device and
// prints one JSON object, so that anyone can measure their own device:
//
//   {"what":"train-step","size":"256x512","height":256,"width":512,"device":"...","repeat":3,
//    "times_s":[...],"median_s":..,"mean_s":..,"min_s":..,"max_s":..,"warmup_s":..,
//    "peak_device_bytes":..,"device_bytes_persistent":..,"device_bytes_held":..,"host_peak_rss_bytes":..,...}
//
// One untimed warm-up step runs first (it builds the OpenCL programs, allocates the pool's buffers and the AdamW
// state); `warmup_s` is its time. peak_device_bytes is the buffer pool's peak of bytes in use (runtime/
// buffer_pool.h, capacities of the size classes handed out) over the timed steps, counted from what is alive
// when they start (model parameters, AdamW moments, the batch: `device_bytes_persistent`). device_bytes_held
// adds what the pool caches in its free lists at the end (what the process holds from the driver).
// host_peak_rss_bytes is getrusage's ru_maxrss of the whole process (on a CPU device the buffers are host memory).
// With --profile the per-kernel device times of the timed steps go to stderr, and the top kernels into the JSON;
// --memory-stages adds where a training step's device memory goes (train::SttrBenchStep::trainMemoryStages).
#include <fmt/core.h>
#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <numeric>
#include <string>
#include <vector>

#include "cli/common.h"
#include "cli/sttr_cli.h"
#include "nets/sttr.h"
#include "runtime/context.h"
#include "runtime/error.h"
#include "train/whole_step.h"

namespace endodepth::cli {
namespace {

struct BenchOptions {
  std::string what, size;
  int repeat = 3;
  float op_weight = 0.05f;
  std::uint64_t seed = 1;
  int profile_top = 15;
  bool memory_stages = false;
  std::string memory_budget = "1.5G";         // infer: nets::SttrInferOptions::memory_budget
  std::string attention_probs = "recompute";  // train-step: setAttentionRecompute
  DeviceFlags device;
};

// "HxW" -> {H, W}; errors name --size.
std::pair<int, int> parseSize(const std::string& s) {
  const auto bad = [&](const std::string& why) {
    return Error(fmt::format("--size '{}': {} (expected HxW, e.g. 256x512, each at least {})", s, why,
                             nets::kSttrMinSize));
  };
  const auto x = s.find('x');
  if (x == std::string::npos || x == 0 || x + 1 >= s.size()) throw bad("not of the form HxW");
  int v[2] = {0, 0};
  const std::string parts[2] = {s.substr(0, x), s.substr(x + 1)};
  for (int i = 0; i < 2; ++i) {
    if (parts[i].empty() || parts[i].size() > 6 ||
        !std::all_of(parts[i].begin(), parts[i].end(), [](char c) { return c >= '0' && c <= '9'; })) {
      throw bad("not of the form HxW with positive integers");
    }
    v[i] = std::stoi(parts[i]);
  }
  if (v[0] < nets::kSttrMinSize || v[1] < nets::kSttrMinSize) {
    throw bad(fmt::format("STTR-light needs at least {}x{}", nets::kSttrMinSize, nets::kSttrMinSize));
  }
  if (v[0] > 8192 || v[1] > 8192) throw bad("each side must be at most 8192");
  return {v[0], v[1]};
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 == 1 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

// CPU time of the whole process (every thread: the driver's worker threads included), seconds.
double processCpuSeconds() {
  rusage ru{};
  if (getrusage(RUSAGE_SELF, &ru) != 0) return 0.0;
  const auto tv = [](const timeval& t) {
    return static_cast<double>(t.tv_sec) + 1e-6 * static_cast<double>(t.tv_usec);
  };
  return tv(ru.ru_utime) + tv(ru.ru_stime);
}

std::int64_t hostPeakRssBytes() {
  rusage ru{};
  if (getrusage(RUSAGE_SELF, &ru) != 0) return -1;
  return static_cast<std::int64_t>(ru.ru_maxrss) * 1024;  // Linux: KiB
}

void runBench(const BenchOptions& o) {
  applyAttentionProbsFlag(o.attention_probs);
  train::SttrBenchStep::Kind kind;
  if (o.what == "train-step") {
    kind = train::SttrBenchStep::Kind::kTrain;
  } else if (o.what == "infer") {
    kind = train::SttrBenchStep::Kind::kInfer;
  } else {
    throw Error(fmt::format("--what '{}': expected train-step or infer", o.what));
  }
  const auto [H, W] = parseSize(o.size);
  if (o.repeat < 1) throw Error(fmt::format("--repeat {}: must be at least 1", o.repeat));
  if (!std::isfinite(o.op_weight) || o.op_weight < 0) {
    throw Error(fmt::format("--op-weight {}: must be finite and >= 0", o.op_weight));
  }
  applyDeviceFlags(o.device);
  auto& ctx = Context::global();
  using clock = std::chrono::steady_clock;
  const auto seconds = [](clock::time_point a, clock::time_point b) {
    return std::chrono::duration<double>(b - a).count();
  };

  const auto t_setup = clock::now();
  train::SttrBenchStep step(kind, H, W, o.op_weight, o.seed, memoryBudgetOf(o.memory_budget));
  const double setup_s = seconds(t_setup, clock::now());

  const int builds_before = ctx.programBuilds();
  const auto t_warm = clock::now();
  step.run();  // warm-up: program builds, first allocations, AdamW moments
  const double warmup_s = seconds(t_warm, clock::now());
  const int warmup_builds = ctx.programBuilds() - builds_before;

  auto& pool = *ctx.pool();
  pool.resetPeak();
  const PoolStats at_start = pool.stats();
  if (ctx.profiler().enabled()) ctx.profiler().reset();

  std::vector<double> times, cpu_times;
  float value = 0.0f;
  for (int i = 0; i < o.repeat; ++i) {
    const double c0 = processCpuSeconds();
    const auto t0 = clock::now();
    value = step.run();
    times.push_back(seconds(t0, clock::now()));
    cpu_times.push_back(processCpuSeconds() - c0);
  }
  const PoolStats at_end = pool.stats();

  nlohmann::ordered_json j;
  j["what"] = o.what;
  j["size"] = fmt::format("{}x{}", H, W);
  j["height"] = H;
  j["width"] = W;
  j["device"] = ctx.device().name;
  j["repeat"] = o.repeat;
  if (kind == train::SttrBenchStep::Kind::kTrain) j["attention_probs"] = o.attention_probs;
  j["times_s"] = times;
  j["median_s"] = median(times);
  j["mean_s"] = std::accumulate(times.begin(), times.end(), 0.0) / static_cast<double>(times.size());
  j["min_s"] = *std::min_element(times.begin(), times.end());
  j["max_s"] = *std::max_element(times.begin(), times.end());
  // Process CPU time per step (user + system, all threads): less sensitive than wall time to other load.
  j["cpu_times_s"] = cpu_times;
  j["median_cpu_s"] = median(cpu_times);
  // The untimed first step, incl. program builds (the driver caches them across runs).
  j["warmup_s"] = warmup_s;
  j["warmup_program_builds"] = warmup_builds;
  j["setup_s"] = setup_s;  // rendering the pair, building the model, uploading the batch
  j["peak_device_bytes"] = at_end.peak_bytes_in_use;
  j["device_bytes_persistent"] = at_start.bytes_in_use;
  j["device_bytes_held"] = at_end.bytes_in_use + at_end.bytes_cached;
  j["driver_allocations_timed"] = at_end.driver_allocations - at_start.driver_allocations;
  j["host_peak_rss_bytes"] = hostPeakRssBytes();
  j["parameters"] = step.model().parameterCount();
  j["seed"] = o.seed;
  if (kind == train::SttrBenchStep::Kind::kTrain) {
    j["loss"] = value;                                           // of the last timed step
    j["op_weight"] = std::stod(fmt::format("{}", o.op_weight));  // 0.05, not 0.0500000007
    j["clip"] = 0.1;
    j["lr"] = 1e-5;
  } else {
    j["mean_disparity_px"] = value;
    j["memory_budget_bytes"] = step.memory().memory_budget;
    j["transformer_chunks"] = step.lastInferStats().chunks;
    j["cal_tiles"] = step.lastInferStats().tiles;
  }
  if (o.memory_stages) {
    if (ctx.profiler().enabled()) ctx.profiler().setEnabled(false);  // the table is of the timed steps only
    nlohmann::ordered_json m = nlohmann::ordered_json::array();
    for (const auto& [name, bytes] :
         kind == train::SttrBenchStep::Kind::kTrain ? step.trainMemoryStages() : step.inferMemoryStages())
      m.push_back({{"stage", name}, {"bytes", bytes}});
    j["memory_stages"] = m;
    ctx.profiler().setEnabled(o.device.profile);
  }
  j["profiled"] = ctx.profiler().enabled();
  if (ctx.profiler().enabled()) {
    ctx.finish();
    const std::vector<KernelTiming> t = ctx.profiler().timings();
    double total = 0.0;
    for (const auto& k : t) total += k.total_ms;
    nlohmann::ordered_json top = nlohmann::ordered_json::array();
    for (std::size_t i = 0; i < t.size() && static_cast<int>(i) < o.profile_top; ++i) {
      top.push_back({{"kernel", t[i].name},
                     {"calls_per_step", static_cast<double>(t[i].calls) / o.repeat},
                     {"ms_per_step", t[i].total_ms / o.repeat},
                     {"share", total > 0 ? t[i].total_ms / total : 0.0}});
    }
    j["kernel_ms_per_step"] = total / o.repeat;
    j["top_kernels"] = top;
  }
  fmt::print("{}\n", j.dump());
  std::fflush(stdout);
  printProfileIfEnabled(o.device);
}

}  // namespace

void registerBench(CLI::App& app) {
  static BenchOptions o;
  auto* cmd = app.add_subcommand(
      "bench",
      "Time whole STTR-light steps (random weights, a synthetic pair) after one warm-up; prints JSON with "
      "median_s, min_s, times_s, peak_device_bytes, ...");
  cmd->add_option(
         "--what", o.what,
         "train-step (forward with GT occlusion, STTR losses + OP loss, backward, clip 0.1, AdamW) or "
         "infer (eval-mode forward, read-back of the disparity)")
      ->required();
  cmd->add_option("--size", o.size, "Image size HxW, e.g. 256x512 (each at least 128)")->required();
  cmd->add_option("--repeat", o.repeat, "Timed steps after the warm-up (default 3)");
  cmd->add_option("--op-weight", o.op_weight,
                  "Weight of the OP loss in a train step (default 0.05; 0 = none)");
  cmd->add_option("--seed", o.seed, "Seed of the weights and the synthetic pair (default 1)");
  cmd->add_option("--profile-top", o.profile_top, "With --profile: kernels listed in the JSON (default 15)");
  cmd->add_flag(
      "--memory-stages", o.memory_stages,
      "One more step with the forward split into its stages; adds the device bytes in use after each "
      "(train-step) or the peak during and the bytes in use after each (infer), above those before the step, "
      "as `memory_stages`");
  addMemoryBudgetFlag(*cmd, o.memory_budget);
  addAttentionProbsFlag(*cmd, o.attention_probs);
  addDeviceFlags(*cmd, o.device);
  cmd->callback([] { runBench(o); });
}

}  // namespace endodepth::cli
