// endodepth_bench: Google Benchmark micro-benchmarks of the kernels on the selected OpenCL device
// (ENDODEPTH_DEVICE), with host references (Eigen) in the same binary so that one run gives comparable
// figures.
//
//   build/bin/endodepth_bench --benchmark_filter='Gemm'        # ours vs Eigen at 256..1024
//   ENDODEPTH_DEVICE=gpu build/bin/endodepth_bench             # another device
//   build/bin/endodepth_bench --profile ...                     # also a per-kernel device-time table
//
//   build/bin/endodepth_bench --benchmark_filter=Tune           # GEMM tile candidates (tools/tune_gemm.sh)
//   build/bin/endodepth_bench --benchmark_filter=Sttr           # whole STTR-light steps (bench_sttr.cpp)
//
// Counters: `flops` (FLOP/s) for products, `bytes_per_second` for memory-bound kernels. With --profile, the
// per-kernel device times of each benchmark's last run are printed after the results (one table per benchmark).
#include <benchmark/benchmark.h>

#include <Eigen/Core>
#include <cmath>
#include <cstdio>
#include <map>
#include <random>
#include <string>
#include <vector>

#include "benchmarks/bench_common.h"
#include "loss/oploss.h"
#include "runtime/autograd.h"
#include "runtime/context.h"
#include "runtime/gemm_tuning.h"
#include "runtime/ops.h"
#include "runtime/ops_attention.h"
#include "runtime/ops_conv.h"
#include "runtime/ops_sinkhorn.h"

#ifdef ENDODEPTH_HAVE_CLBLAST
#include <clblast.h>
#endif

namespace endodepth {
namespace {

std::vector<float> randomVector(std::size_t n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> d(-1.0f, 1.0f);
  std::vector<float> v(n);
  for (auto& x : v) x = d(rng);
  return v;
}

using bench::ProfileScope;

void BM_Gemm(benchmark::State& state) {
  const auto n = state.range(0);
  auto& ctx = Context::global();
  const Tensor a = Tensor::fromHost(randomVector(static_cast<std::size_t>(n * n), 1), {n, n});
  const Tensor b = Tensor::fromHost(randomVector(static_cast<std::size_t>(n * n), 2), {n, n});
  { Tensor warm = matmul(a, b); }
  ProfileScope prof(state, "BM_Gemm", 1);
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
  ProfileScope prof(state, "BM_GemmShape", 4);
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
  axpbyInto(1.0f, x, 0.0f, y);
  ProfileScope prof(state, "BM_Copy", 1);
  for (auto _ : state) {
    axpbyInto(1.0f, x, 0.0f, y);
    ctx.finish();
  }
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations()) * n * 2 * 4);
}
// 1 << 22: 32 MiB moved per call (beyond the caches); 1310720 = 1280 x 1024, the OP loss benchmark's pixel count
// (10 MiB), so that loss and copy are compared at the same working-set size.
BENCHMARK(BM_Copy)->Arg(1 << 22)->Arg(1280 * 1024)->Unit(benchmark::kMillisecond)->UseRealTime();

// The cost of one kernel launch: state.range(0) launches of a 64-element copy queued back to back, then one
// finish. A whole training step makes ~5000 launches, so this per-launch time, times that count, is the part of
// the step that no kernel's speed can remove.
void BM_Launch(benchmark::State& state) {
  const auto launches = state.range(0);
  auto& ctx = Context::global();
  const Tensor x = Tensor::full({64}, 1.0f);
  Tensor y = Tensor::empty({64});
  axpbyInto(1.0f, x, 0.0f, y);
  ctx.finish();
  for (auto _ : state) {
    for (std::int64_t i = 0; i < launches; ++i) axpbyInto(1.0f, x, 0.0f, y);
    ctx.finish();
  }
  state.counters["us_per_launch"] =
      benchmark::Counter(static_cast<double>(state.iterations() * launches) * 1e-6,
                         benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
}
BENCHMARK(BM_Launch)->Arg(1000)->Unit(benchmark::kMillisecond)->UseRealTime();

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

// --- conv2d (im2col + gemm; backward gemm + col2im and the batch-summed weight gemm) ---------------------------
// FLOPs: forward 2 N Cout (Cin kh kw) Ho Wo; forward + backward 3x that (dx and dW each cost one forward).
double convFlops(const benchmark::State& state) {
  const double N = static_cast<double>(state.range(0)), Cin = static_cast<double>(state.range(1)),
               H = static_cast<double>(state.range(2)), W = static_cast<double>(state.range(3)),
               Cout = static_cast<double>(state.range(4));
  return 2.0 * N * Cout * Cin * 9.0 * H * W;  // 3x3, stride 1, pad 1
}

void BM_Conv2d(benchmark::State& state) {
  const int N = static_cast<int>(state.range(0)), Cin = static_cast<int>(state.range(1)),
            H = static_cast<int>(state.range(2)), W = static_cast<int>(state.range(3)),
            Cout = static_cast<int>(state.range(4));
  const bool backward = state.range(5) != 0;
  auto& ctx = Context::global();
  const float ws = 1.0f / std::sqrt(9.0f * static_cast<float>(Cin));
  std::vector<float> wv = randomVector(static_cast<std::size_t>(Cout) * Cin * 9, 6);
  for (auto& v : wv) v *= ws;
  const Tensor x =
      Tensor::fromHost(randomVector(static_cast<std::size_t>(N) * Cin * H * W, 5), {N, Cin, H, W}, backward);
  const Tensor w = Tensor::fromHost(wv, {Cout, Cin, 3, 3}, backward);
  const Tensor b = Tensor::fromHost(randomVector(static_cast<std::size_t>(Cout), 7), {Cout}, backward);
  const Tensor g =
      Tensor::fromHost(randomVector(static_cast<std::size_t>(N) * Cout * H * W, 8), {N, Cout, H, W});
  const auto step = [&] {
    if (backward) {
      Tensor y = conv2d(x, w, b, 1, 1);
      y.backward(g);
    } else {
      NoGradGuard no_grad;
      Tensor y = conv2d(x, w, b, 1, 1);
      benchmark::DoNotOptimize(y.impl());
    }
  };
  step();
  ProfileScope prof(state, "BM_Conv2d", 6);
  for (auto _ : state) {
    step();
    ctx.finish();
  }
  state.counters["flops"] = benchmark::Counter((backward ? 3.0 : 1.0) * convFlops(state),
                                               benchmark::Counter::kIsIterationInvariantRate);
}
// The reference shape (3x3 64->64 on 2x64x128x256) and STTR-light's: the backbone/tokenizer 16->16 at 1/2 of
// 256x512 and 64->64 at 1/4 (batch 2: left and right images), and the context adjustment layer's full-resolution
// 17->64 and 64->16 (with their input gradients' 64->17 and 16->64) at 256x512.
BENCHMARK(BM_Conv2d)
    ->ArgNames({"N", "Cin", "H", "W", "Cout", "bwd"})
    ->Args({2, 64, 128, 256, 64, 0})
    ->Args({2, 64, 128, 256, 64, 1})
    ->Args({2, 16, 128, 256, 16, 1})
    ->Args({2, 64, 64, 128, 64, 1})
    ->Args({1, 17, 256, 512, 64, 0})
    ->Args({1, 16, 256, 512, 64, 0})
    ->Args({1, 64, 256, 512, 16, 0})
    ->Args({1, 64, 256, 512, 17, 0})
    ->Args({1, 17, 256, 512, 64, 1})
    ->Args({1, 64, 256, 512, 16, 1})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// --- one relative-position self-attention layer at STTR-light's 256x512 size --------------------------------
// B = 128 sequences (2 images x 64 rows at 1/4 resolution) of W = 128 tokens, C = 128, 4 heads. FLOPs of what
// this implementation computes (the gather trick): q|k|v and output projections, the 2W-1 encodings' projection,
// q.k, the two banded relative terms and A V; forward + backward counted as 3x the forward.
void BM_Attention(benchmark::State& state) {
  const int B = static_cast<int>(state.range(0)), W = static_cast<int>(state.range(1)),
            C = static_cast<int>(state.range(2));
  const bool backward = state.range(3) != 0;
  auto& ctx = Context::global();
  const auto rnd = [](std::size_t n, unsigned seed, float a) {
    std::vector<float> v = randomVector(n, seed);
    for (auto& x : v) x *= a;
    return v;
  };
  const std::size_t c = static_cast<std::size_t>(C);
  const Tensor x = Tensor::fromHost(rnd(static_cast<std::size_t>(B) * W * c, 11, 1.0f), {B, W, C}, backward);
  const RelAttentionWeights wts{Tensor::fromHost(rnd(3 * c * c, 12, 0.1f), {3 * C, C}, backward),
                                Tensor::fromHost(rnd(3 * c, 13, 0.1f), {3 * C}, backward),
                                Tensor::fromHost(rnd(c * c, 14, 0.1f), {C, C}, backward),
                                Tensor::fromHost(rnd(c, 15, 0.1f), {C}, backward)};
  const Tensor pos = relativePositionEncoding(W, C);
  const Tensor g = Tensor::fromHost(rnd(static_cast<std::size_t>(B) * W * c, 16, 1e-3f), {B, W, C});
  const RelAttentionOptions opt;
  const auto step = [&] {
    if (backward) {
      const auto r = multiheadAttentionRelative(x, x, pos, wts, opt);
      r.out.backward(g);
    } else {
      NoGradGuard no_grad;
      const auto r = multiheadAttentionRelative(x, x, pos, wts, opt);
      benchmark::DoNotOptimize(r.out.impl());
    }
  };
  step();
  ProfileScope prof(state, "BM_Attention", 4);
  for (auto _ : state) {
    step();
    ctx.finish();
  }
  const double R = static_cast<double>(B) * W, dc = C, dw = W;
  const double fwd = 2.0 * R * dc * 3.0 * dc + 2.0 * (2.0 * dw - 1.0) * dc * 2.0 * dc +
                     4.0 * 2.0 * static_cast<double>(B) * dw * dw * dc + 2.0 * R * dc * dc;
  state.counters["flops"] =
      benchmark::Counter((backward ? 3.0 : 1.0) * fwd, benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_Attention)
    ->ArgNames({"B", "W", "C", "bwd"})
    ->Args({128, 128, 128, 0})
    ->Args({128, 128, 128, 1})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// --- optimal transport (10 Sinkhorn iterations with dustbins) at 256x512: 64 rows of W = 128 ---------------------
// Bytes: the minimal traffic, read attn [H, W, W] and write the plan [H, W+1, W+1] (forward); + read the plan's
// gradient and write attn's (backward).
void BM_Sinkhorn(benchmark::State& state) {
  const int H = static_cast<int>(state.range(0)), W = static_cast<int>(state.range(1));
  const bool backward = state.range(2) != 0;
  auto& ctx = Context::global();
  std::vector<float> av = randomVector(static_cast<std::size_t>(H) * W * W, 21);
  for (auto& v : av) v *= 3.0f;
  const Tensor attn = Tensor::fromHost(av, {1, H, W, W}, backward);
  const Tensor phi = Tensor::fromHost({0.0f}, {}, backward);
  const Tensor g = Tensor::full({1, H, W + 1, W + 1}, 1e-3f);
  const auto step = [&] {
    if (backward) {
      Tensor plan = optimalTransport(attn, phi, 10);
      plan.backward(g);
    } else {
      NoGradGuard no_grad;
      Tensor plan = optimalTransport(attn, phi, 10);
      benchmark::DoNotOptimize(plan.impl());
    }
  };
  step();
  ProfileScope prof(state, "BM_Sinkhorn", 3);
  for (auto _ : state) {
    step();
    ctx.finish();
  }
  const std::int64_t in = std::int64_t{H} * W * W, out = std::int64_t{H} * (W + 1) * (W + 1);
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations()) * (in + out) * 4 *
                          (backward ? 2 : 1));
}
BENCHMARK(BM_Sinkhorn)
    ->ArgNames({"H", "W", "bwd"})
    ->Args({64, 128, 0})
    ->Args({64, 128, 1})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// --- the OP loss, forward + backward, on a synthetic 1280 x 1024 depth pair ------------------------------------
// Bytes: the minimal traffic of a fused forward + backward, 12 per pixel (read pred and gt, write the gradient),
// to be compared with BM_Copy/1310720 (the same pixel count) in the same run.
void BM_OPLoss(benchmark::State& state) {
  const int W = static_cast<int>(state.range(0)), H = static_cast<int>(state.range(1));
  auto& ctx = Context::global();
  std::vector<float> gt(static_cast<std::size_t>(H) * W), pred(gt.size());
  const std::vector<float> noise = randomVector(gt.size(), 31);
  for (int y = 0; y < H; ++y) {
    for (int x = 0; x < W; ++x) {
      const std::size_t i = static_cast<std::size_t>(y) * W + x;
      gt[i] =
          80.0f + 20.0f * std::sin(0.01f * static_cast<float>(x)) * std::cos(0.013f * static_cast<float>(y));
      if ((x * 7 + y * 13) % 97 == 0) gt[i] = 0.0f;  // ~1% invalid pixels
      pred[i] = 80.0f + 20.0f * std::sin(0.011f * static_cast<float>(x)) + 0.5f * noise[i];
    }
  }
  const Tensor g = Tensor::fromHost(gt, {1, H, W});
  const Tensor p = Tensor::fromHost(pred, {1, H, W}, true);
  const Intrinsics K{1000.0f, 1000.0f, 0.5f * static_cast<float>(W), 0.5f * static_cast<float>(H)};
  const auto step = [&] {
    OPLoss l = opLoss(p, g, K);
    l.op.backward();
  };
  step();
  ProfileScope prof(state, "BM_OPLoss", 2);
  for (auto _ : state) {
    step();
    ctx.finish();
  }
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations()) * H * W * 12);
}
BENCHMARK(BM_OPLoss)->Args({1280, 1024})->Unit(benchmark::kMillisecond)->UseRealTime();

// --- the tuner's benchmark: run once per ENDODEPTH_GEMM candidate by tools/tune_gemm.sh ------------------------
// A square product and the conv-shaped product (M = Cout 64, K = 576, N = 2 images x 128 x 256 summed as a batch
// of 2), each reporting GFLOP/s under the configuration in the label.
void BM_TuneGemm(benchmark::State& state) {
  const int batch = static_cast<int>(state.range(0)), M = static_cast<int>(state.range(1)),
            N = static_cast<int>(state.range(2)), K = static_cast<int>(state.range(3));
  auto& ctx = Context::global();
  const Tensor a = Tensor::fromHost(randomVector(static_cast<std::size_t>(M) * K, 41), {M, K});
  const Tensor b = Tensor::fromHost(randomVector(static_cast<std::size_t>(batch) * K * N, 42), {batch, K, N});
  { Tensor warm = matmul(a, b); }
  ProfileScope prof(state, "BM_TuneGemm", 4);
  for (auto _ : state) {
    Tensor c = matmul(a, b);
    ctx.finish();
  }
  state.counters["flops"] = benchmark::Counter(2.0 * batch * M * N * static_cast<double>(K),
                                               benchmark::Counter::kIsIterationInvariantRate);
  state.SetLabel(ctx.gemmConfig().describe());
}
BENCHMARK(BM_TuneGemm)
    ->ArgNames({"batch", "M", "N", "K"})
    ->Args({1, 1024, 1024, 1024})
    ->Args({2, 64, 128 * 256, 576})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

#ifdef ENDODEPTH_HAVE_CLBLAST
// CLBlast's sgemm on the same device and queue (its default, untuned parameters unless its database knows the
// device), as a reference. Built only when CMake finds CLBlast (libclblast-dev on Debian).
void BM_ClBlastGemm(benchmark::State& state) {
  const auto n = state.range(0);
  auto& ctx = Context::global();
  const Tensor a = Tensor::fromHost(randomVector(static_cast<std::size_t>(n * n), 1), {n, n});
  const Tensor b = Tensor::fromHost(randomVector(static_cast<std::size_t>(n * n), 2), {n, n});
  Tensor c = Tensor::empty({n, n});
  const auto sn = static_cast<std::size_t>(n);
  cl_command_queue q = ctx.queue()();
  const auto run = [&] {
    const auto st = clblast::Gemm(clblast::Layout::kRowMajor, clblast::Transpose::kNo,
                                  clblast::Transpose::kNo, sn, sn, sn, 1.0f, a.buffer()(), 0, sn,
                                  b.buffer()(), 0, sn, 0.0f, c.buffer()(), 0, sn, &q, nullptr);
    if (st != clblast::StatusCode::kSuccess) state.SkipWithError("clblast::Gemm failed");
  };
  run();
  ctx.finish();
  for (auto _ : state) {
    run();
    ctx.finish();
  }
  state.counters["flops"] =
      benchmark::Counter(2.0 * static_cast<double>(n * n * n), benchmark::Counter::kIsIterationInvariantRate);
  state.SetLabel("CLBlast");
}
BENCHMARK(BM_ClBlastGemm)->Arg(256)->Arg(1024)->Unit(benchmark::kMillisecond)->UseRealTime();
#endif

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
  if (profile) {
    for (const auto& [name, report] : endodepth::bench::profileReports()) {
      std::printf("\n%s (last run)\n%s", name.c_str(), report.c_str());
    }
  }
  return 0;
}
