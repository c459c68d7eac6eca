// Whole STTR-light steps (train/whole_step.h, the same steps `endodepth bench` times): a training step
// (forward with GT occlusion, the four STTR losses + 0.05 OP loss, backward, clip 0.1, AdamW, clearing the tape)
// and an inference step (eval-mode forward without a tape, read-back of the disparity), on one synthetic pair
// with random weights, at 128x256 and 256x512.
//
//   build/bin/endodepth_bench --benchmark_filter=Sttr
//
// Each benchmark builds the model and runs one untimed warm-up step (program builds, first allocations, AdamW
// moments), then a fixed number of timed steps (the 256x512 steps take seconds each). Counters:
// peak_device_bytes, the buffer pool's peak of bytes in use during the timed steps (capacities of its size
// classes; includes what is alive throughout: parameters, AdamW moments, the batch), persistent_device_bytes
// (that part) and host_peak_rss_bytes (the process's ru_maxrss so far: on a CPU device the buffers are host
// memory).
#include <benchmark/benchmark.h>
#include <sys/resource.h>

#include "benchmarks/bench_common.h"
#include "runtime/context.h"
#include "train/whole_step.h"

namespace endodepth {
namespace {

double hostPeakRssBytes() {
  rusage ru{};
  if (getrusage(RUSAGE_SELF, &ru) != 0) return -1.0;
  return static_cast<double>(ru.ru_maxrss) * 1024.0;  // Linux: KiB
}

void sttrStep(benchmark::State& state, train::SttrBenchStep::Kind kind, const char* name) {
  const int H = static_cast<int>(state.range(0)), W = static_cast<int>(state.range(1));
  auto& ctx = Context::global();
  train::SttrBenchStep step(kind, H, W);
  step.run();  // warm-up
  auto& pool = *ctx.pool();
  pool.resetPeak();
  const PoolStats at_start = pool.stats();
  bench::ProfileScope prof(state, name, 2);
  float value = 0.0f;
  for (auto _ : state) value = step.run();
  const PoolStats at_end = pool.stats();
  state.counters["peak_device_bytes"] = static_cast<double>(at_end.peak_bytes_in_use);
  state.counters["persistent_device_bytes"] = static_cast<double>(at_start.bytes_in_use);
  state.counters["host_peak_rss_bytes"] = hostPeakRssBytes();
  state.counters[kind == train::SttrBenchStep::Kind::kTrain ? "loss" : "mean_disp_px"] = value;
  state.SetLabel(ctx.device().name);
}

void BM_SttrTrainStep(benchmark::State& state) {
  sttrStep(state, train::SttrBenchStep::Kind::kTrain, "BM_SttrTrainStep");
}
void BM_SttrInfer(benchmark::State& state) {
  sttrStep(state, train::SttrBenchStep::Kind::kInfer, "BM_SttrInfer");
}

// Fixed iteration counts: Google Benchmark would otherwise run a 15 s step several times to settle its count.
BENCHMARK(BM_SttrTrainStep)
    ->ArgNames({"H", "W"})
    ->Args({128, 256})
    ->Iterations(3)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK(BM_SttrTrainStep)
    ->ArgNames({"H", "W"})
    ->Args({256, 512})
    ->Iterations(1)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK(BM_SttrInfer)
    ->ArgNames({"H", "W"})
    ->Args({128, 256})
    ->Iterations(3)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK(BM_SttrInfer)
    ->ArgNames({"H", "W"})
    ->Args({256, 512})
    ->Iterations(1)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace
}  // namespace endodepth
