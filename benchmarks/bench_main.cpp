// endodepth_bench: Google Benchmark micro-benchmarks of the kernels on the selected OpenCL device
// (ENDODEPTH_DEVICE), with host references (Eigen) in the same binary so that one run gives comparable
// figures.
//
//   build/bin/endodepth_bench --benchmark_filter='Gemm'        # ours vs Eigen at 256..1024
//   ENDODEPTH_DEVICE=gpu build/bin/endodepth_bench             # another device
//   build/bin/endodepth_bench --profile ...                     # also a per-kernel device-time table
//
// Counters: `flops` (FLOP/s) for products, `bytes_per_second` for memory-bound kernels.
#include <benchmark/benchmark.h>

#include <Eigen/Core>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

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

// The products STTR-light makes: a 3x3 conv as im2col x weights (M = Cout, K = 9 Cin, N = H W per image) and the
// attention's batched q.k^T over 128-wide rows.
void BM_GemmShape(benchmark::State& state) {
  const int batch = static_cast<int>(state.range(0)), M = static_cast<int>(state.range(1)),
            N = static_cast<int>(state.range(2)), K = static_cast<int>(state.range(3));
  auto& ctx = Context::global();
  const Tensor a = Tensor::fromHost(randomVector(static_cast<std::size_t>(M) * K, 3), {M, K});
  const Tensor b = Tensor::fromHost(randomVector(static_cast<std::size_t>(batch) * K * N, 4), {batch, K, N});
  { Tensor warm = matmul(a, b); }
  ctx.finish();
  for (auto _ : state) {
    Tensor c = matmul(a, b);
    ctx.finish();
  }
  state.counters["flops"] = benchmark::Counter(2.0 * batch * M * N * static_cast<double>(K),
                                               benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_GemmShape)
    ->ArgNames({"batch", "M", "N", "K"})
    ->Args({2, 64, 64 * 128, 576})   // conv3x3 64->64 at 64x128 (1/4 of 256x512), batch 2
    ->Args({2, 16, 128 * 256, 144})  // conv3x3 16->16 at 128x256
    ->Args({128, 128, 128, 32})      // attention logits per head: 128 rows, W = 128, head dim 32
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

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

int main(int argc, char** argv) {
  bool profile = false;
  std::vector<char*> args;
  for (int i = 0; i < argc; ++i) {
    if (std::string(argv[i]) == "--profile") {
      profile = true;
    } else {
      args.push_back(argv[i]);
    }
  }
  int n = static_cast<int>(args.size());
  endodepth::Context::configure(endodepth::ContextOptions{"", profile});
  benchmark::Initialize(&n, args.data());
  if (benchmark::ReportUnrecognizedArguments(n, args.data())) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  if (profile) std::printf("\n%s", endodepth::Context::global().profiler().report().c_str());
  return 0;
}
