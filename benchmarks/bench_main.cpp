// endodepth_bench: Google Benchmark micro-benchmarks of the kernels on the selected OpenCL device
// (ENDODEPTH_DEVICE), with host references (Eigen) in the same binary so that one run gives comparable
// figures.
//
//   build/bin/endodepth_bench --benchmark_filter='Gemm'        # ours vs Eigen at 256..1024
//   ENDODEPTH_DEVICE=gpu build/bin/endodepth_bench             # another device
//
// Counters: `flops` (FLOP/s) for products, `bytes_per_second` for memory-bound kernels.
#include <benchmark/benchmark.h>

#include <Eigen/Core>
#include <random>

#include "runtime/context.h"
#include "runtime/ops.h"

namespace endodepth {
namespace {

std::vector<float> randomVector(std::size_t n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> d(-1.0f, 1.0f);
  std::vector<float> v(n);
  for (auto& x : v) x = d(rng);
  return v;
}

void BM_Gemm(benchmark::State& state) {
  const auto n = state.range(0);
  auto& ctx = Context::global();
  const Tensor a = Tensor::fromHost(randomVector(static_cast<std::size_t>(n * n), 1), {n, n});
  const Tensor b = Tensor::fromHost(randomVector(static_cast<std::size_t>(n * n), 2), {n, n});
  { Tensor warm = matmul(a, b); }
  ctx.finish();
  for (auto _ : state) {
    Tensor c = matmul(a, b);
    ctx.finish();
    benchmark::DoNotOptimize(c.impl());
  }
  state.counters["flops"] =
      benchmark::Counter(2.0 * static_cast<double>(n * n * n), benchmark::Counter::kIsIterationInvariantRate);
  state.SetLabel(ctx.device().name);
}
BENCHMARK(BM_Gemm)->Arg(256)->Arg(512)->Arg(1024)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_EigenGemm(benchmark::State& state) {
  const auto n = static_cast<Eigen::Index>(state.range(0));
  Eigen::setNbThreads(2);
  const Eigen::MatrixXf a = Eigen::MatrixXf::Random(n, n), b = Eigen::MatrixXf::Random(n, n);
  Eigen::MatrixXf c(n, n);
  for (auto _ : state) {
    c.noalias() = a * b;
    benchmark::DoNotOptimize(c.data());
  }
  state.counters["flops"] =
      benchmark::Counter(2.0 * static_cast<double>(n * n * n), benchmark::Counter::kIsIterationInvariantRate);
  state.SetLabel("Eigen " + std::to_string(Eigen::nbThreads()) + " threads");
}
BENCHMARK(BM_EigenGemm)->Arg(256)->Arg(512)->Arg(1024)->Unit(benchmark::kMillisecond)->UseRealTime();

// Device copy bandwidth (read + write), the reference for memory-bound kernels.
void BM_Copy(benchmark::State& state) {
  const auto n = state.range(0);
  auto& ctx = Context::global();
  const Tensor x = Tensor::full({n}, 1.0f);
  Tensor y = Tensor::empty({n});
  for (auto _ : state) {
    axpbyInto(1.0f, x, 0.0f, y);
    ctx.finish();
  }
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations()) * n * 2 * 4);
}
BENCHMARK(BM_Copy)->Arg(1 << 22)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_Add(benchmark::State& state) {
  const auto n = state.range(0);
  auto& ctx = Context::global();
  const Tensor a = Tensor::full({n}, 1.0f), b = Tensor::full({n}, 2.0f);
  for (auto _ : state) {
    Tensor c = add(a, b);
    ctx.finish();
  }
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations()) * n * 3 * 4);
}
BENCHMARK(BM_Add)->Arg(1 << 22)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_Sum(benchmark::State& state) {
  const auto n = state.range(0);
  auto& ctx = Context::global();
  const Tensor a = Tensor::full({n}, 1.0f);
  for (auto _ : state) {
    Tensor s = sum(a);
    ctx.finish();
  }
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations()) * n * 4);
}
BENCHMARK(BM_Sum)->Arg(1 << 22)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace endodepth

BENCHMARK_MAIN();
