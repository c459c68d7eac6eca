// The packed GEMM's layout-specific paths (kernels/gemm_packed.cl) at sizes the small GemmGrad shapes do not reach:
// a row-major B read in place (gemm_tile_direct_b: N a multiple of the tile width, thin M or a banded B), the
// transposed-B packing fast path (16 x 16 blocks, with tails in k and n), the transposed-A packing fast path (runs of
// 16 m, with tails in m and k), batched and shared operands, deep products (k-chunks). Forward against a double
// host reference (1e-5 relative + 1e-5 absolute, scaled with K beyond 500); the backward products reuse the same
// paths through their views. A read in place (gemm_tile_direct_a: up to 2 tile widths, 4 for near rows, by default)
// is reached by the thin-N cases. The bias epilogue (gemmBias) against the double reference and bit for bit against
// filling C and accumulating.
//
// Every product also checks which kernels ran (the profiler's launch counts): those of the code's own plan
// (packedPlan) for the active configuration, which the ENDODEPTH_GEMM variants of tests/CMakeLists.txt change, and
// each case's path under the default "packed" tuning (GemmConfig{}), so that a case reaches what it claims to.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "runtime/context.h"
#include "runtime/gemm.h"
#include "runtime/gemm_packed.h"
#include "runtime/ops.h"
#include "runtime/ops_linear.h"
#include "tests/kernels/gemm_reference.h"
#include "tests/support/compare.h"
#include "tests/support/gradcheck.h"

namespace endodepth {
namespace {

using testing::allClose;
using testing::randomValues;

// Launches per product kernel.
using KernelCounts = std::map<std::string, std::uint64_t>;

// The product kernels one gemm() / gemmBias() of these operands launches on the active configuration, by the
// code's own plan. split: C may take k-chunk sums (gemm() with beta 0).
KernelCounts expectedKernels(int batch, int M, int N, int K, const GemmOperand& a, const GemmOperand& b,
                             bool split) {
  const GemmConfig& cfg = Context::global().gemmConfig();
  if (cfg.variant == "naive") return {{gemm_kernel::kNaive, 1}};
  if (cfg.variant == "local")
    return {{gemm_kernel::kPackA, 1}, {gemm_kernel::kPackB, 1}, {gemm_kernel::kLocal, 1}};
  const PackedPlan plan = packedPlan(cfg, batch, M, N, K, a, b);
  const int depth = gemmChunkDepth(split, K);
  const auto chunks = static_cast<std::uint64_t>((K + depth - 1) / depth);
  if (plan.direct_a) {
    KernelCounts c{{gemm_kernel::kTileDirectA, chunks}};
    if (!plan.direct_b) c[gemm_kernel::kPackB] = 1;
    return c;
  }
  if (plan.direct_b) return {{gemm_kernel::kPackA, 1}, {gemm_kernel::kTileDirectB, 1}};
  return {{gemm_kernel::kPackA, 1}, {gemm_kernel::kPackB, 1}, {gemm_kernel::kTile, chunks}};
}

// The product kernels `run` launches, from the profiler's launch counts.
KernelCounts kernelsRun(const std::function<void()>& run) {
  Profiler& profiler = Context::global().profiler();
  profiler.reset();
  profiler.setCounting(true);
  run();
  profiler.setCounting(false);
  KernelCounts ran;
  for (const char* k : {gemm_kernel::kNaive, gemm_kernel::kPackA, gemm_kernel::kPackB, gemm_kernel::kTile,
                        gemm_kernel::kTileDirectA, gemm_kernel::kTileDirectB, gemm_kernel::kLocal}) {
    if (const auto it = profiler.counts().find(k); it != profiler.counts().end()) ran[k] = it->second;
  }
  profiler.reset();
  return ran;
}

std::string describe(const KernelCounts& c) {
  std::string out;
  for (const auto& [name, calls] : c) out += (out.empty() ? "" : ", ") + name + " x" + std::to_string(calls);
  return out.empty() ? "none" : out;
}

// The kernels `run` launches are those of the plan for these operands (the active configuration), and on the
// default "packed" tuning the plan is `want`.
void expectKernels(const std::function<void()>& run, int batch, int M, int N, int K, const GemmOperand& a,
                   const GemmOperand& b, bool split, const PackedPlan& want) {
  const PackedPlan by_default = packedPlan(GemmConfig{}, batch, M, N, K, a, b);
  EXPECT_EQ(by_default.direct_a, want.direct_a) << "A read in place on the default tuning";
  EXPECT_EQ(by_default.direct_b, want.direct_b) << "B read in place on the default tuning";
  const KernelCounts expected = expectedKernels(batch, M, N, K, a, b, split);
  const KernelCounts ran = kernelsRun(run);
  EXPECT_EQ(ran, expected) << "ran " << describe(ran) << ", the plan is " << describe(expected) << " on "
                           << Context::global().gemmConfig().describe();
}

// The paths on the default tuning: A read in place (B packed, or read in place too), or A packed and B packed or
// read in place.
constexpr PackedPlan kInPlaceA{true, false}, kInPlaceAB{true, true}, kPackedAB{false, false},
    kInPlaceB{false, true};

struct PathCase {
  Shape a, b;
  bool ta, tb;
  PackedPlan want;  // on the default tuning
};

class GemmPaths : public ::testing::TestWithParam<PathCase> {};

TEST_P(GemmPaths, MatchesReference) {
  const PathCase c = GetParam();
  const auto na = static_cast<std::size_t>(shapeNumel(c.a)), nb = static_cast<std::size_t>(shapeNumel(c.b));
  const auto a = randomValues(na, -1, 1, 51), b = randomValues(nb, -1, 1, 52);
  const Tensor ta = Tensor::fromHost(std::vector<float>(a.begin(), a.end()), c.a);
  const Tensor tb = Tensor::fromHost(std::vector<float>(b.begin(), b.end()), c.b);
  // The reference sees the same fp32-rounded inputs.
  const std::vector<float> ha = ta.toHost(), hb = tb.toHost();
  const std::vector<double> a32(ha.begin(), ha.end()), b32(hb.begin(), hb.end());
  // The product's operands as matmul views them.
  const bool a3 = c.a.size() == 3, b3 = c.b.size() == 3;
  const int ar = static_cast<int>(c.a[c.a.size() - 2]), ac = static_cast<int>(c.a.back());
  const int br = static_cast<int>(c.b[c.b.size() - 2]), bc = static_cast<int>(c.b.back());
  const int batch = static_cast<int>(a3 ? c.a[0] : (b3 ? c.b[0] : 1));
  const int M = c.ta ? ac : ar, K = c.ta ? ar : ac, N = c.tb ? br : bc;
  Tensor out;
  expectKernels([&] { out = matmul(ta, tb, c.ta, c.tb); }, batch, M, N, K,
                GemmOperand::rowMajor(ta.buffer(), ar, ac, c.ta, a3),
                GemmOperand::rowMajor(tb.buffer(), br, bc, c.tb, b3), true, c.want);
  // fp32 rounding of a K-term sum grows with K: 1e-5 absolute up to K = 500, proportionally beyond.
  const double atol = 1e-5 * std::max(1.0, K / 500.0);
  EXPECT_TRUE(
      allClose(out.toHost(), testing::refMatmul(a32, c.a, b32, c.b, c.ta, c.tb), 1e-5, atol, "matmul"));
}

// On the default tuning every A with up to 4 column tiles of near rows is read in place and B is packed; the
// ENDODEPTH_GEMM variants pack A (:a0), read a row-major B in place (:dD, B's N a multiple of the tile width) or
// change the tile width (5x16x3: more column tiles, so gemm_tile_direct_b and gemm_tile).
INSTANTIATE_TEST_SUITE_P(
    Shapes, GemmPaths,
    ::testing::Values(
        PathCase{{24, 40}, {40, 64}, false, false, kInPlaceA},       // row-major B, N % 32 == 0
        PathCase{{3, 9, 70}, {3, 70, 96}, false, false, kInPlaceA},  // batched, in place
        PathCase{{13, 35}, {2, 35, 128}, false, false, kInPlaceA},   // shared A, batched B
        PathCase{{37, 20}, {37, 64}, true, false, kInPlaceA},        // transposed A, row-major B
        PathCase{{20, 37}, {48, 37}, false, true, kInPlaceA},        // transposed B: 16 x 16 blocks + k tail
        PathCase{{17, 33}, {40, 33}, false, true, kInPlaceA},        // transposed B: n tail
        PathCase{{20, 37}, {160, 37}, false, true, kPackedAB},       // transposed B, A packed (5 tiles)
        // Transposed (column-major) A: runs of 16 m copied as vectors, with tails in m and k, where A
        // is packed.
        PathCase{{45, 53}, {45, 40}, true, false, kInPlaceA},              // M = 53, K = 45
        PathCase{{45, 53}, {45, 160}, true, false, kPackedAB},             // the same, A packed
        PathCase{{3, 29, 35}, {3, 29, 48}, true, false, kInPlaceA},        // batched, M = 35, K = 29
        PathCase{{2, 33, 64}, {2, 48, 33}, true, true, kInPlaceA},         // batched, both transposed
        PathCase{{31, 16}, {31, 64}, true, false, kInPlaceA},              // M = 16: one run
        PathCase{{2, 16, 300}, {2, 50, 300}, false, true, kInPlaceA},      // batched transposed B (conv dW)
        PathCase{{64, 48}, {48, 32}, false, false, kInPlaceA},             // M = 64, one tile column
        PathCase{{8, 5000}, {5000, 40}, false, false, kInPlaceA},          // deep K: k-chunks
        PathCase{{2, 16, 4500}, {2, 48, 4500}, false, true, kInPlaceA}));  // deep K, transposed B

std::vector<float> randomValuesF(std::int64_t n, std::uint32_t seed) {
  const std::vector<double> v = randomValues(static_cast<std::size_t>(n), -1, 1, seed);
  return {v.begin(), v.end()};
}

// Views with negative strides (a reversed operand, as the attention's backward reads its logit gradient), for A
// (read in place up to four column tiles of near rows, packed beyond) and B, batched; against the double reference
// at 1e-5.
TEST(GemmReversedViews, MatchReference) {
  const int batch = 3, M = 21, K = 19;
  for (const int N : {40, 100, 200}) {  // A read in place (2 and 4 column tiles) / packed (7)
    const Tensor a = Tensor::fromHost(randomValuesF(batch * M * K, 71), {batch, M, K});
    const Tensor b = Tensor::fromHost(randomValuesF(batch * K * N, 72), {batch, K, N});
    const std::vector<float> ha = a.toHost(), hb = b.toHost();
    for (int mode = 0; mode < 3; ++mode) {
      // mode 0: A's columns reversed, 1: A's rows reversed, 2: B's rows (k) reversed and A's columns
      GemmOperand va{&a.buffer(), 0, M * K, K, 1}, vb{&b.buffer(), 0, K * N, N, 1};
      if (mode != 1) va = GemmOperand{&a.buffer(), K - 1, M * K, K, -1};
      if (mode == 1) va = GemmOperand{&a.buffer(), (M - 1) * K, M * K, -K, 1};
      if (mode == 2) vb = GemmOperand{&b.buffer(), (K - 1) * N, K * N, -N, 1};
      const Tensor c = Tensor::empty({batch, M, N});
      expectKernels(
          [&] {
            gemm(batch, M, N, K, 1.0f, va, vb, 0.0f, GemmOutput{&c.buffer(), 0, M * N, N});
          },
          batch, M, N, K, va, vb, true, N == 200 ? kPackedAB : kInPlaceA);
      std::vector<double> ref(static_cast<std::size_t>(batch) * M * N, 0.0);
      for (int z = 0; z < batch; ++z)
        for (int m = 0; m < M; ++m)
          for (int n = 0; n < N; ++n) {
            double acc = 0.0;
            for (int k = 0; k < K; ++k) {
              const int am = mode == 1 ? M - 1 - m : m, ak = mode == 1 ? k : K - 1 - k;
              const int bk = mode == 2 ? K - 1 - k : k;
              acc += static_cast<double>(ha[(z * M + am) * K + ak]) * hb[(z * K + bk) * N + n];
            }
            ref[(static_cast<std::size_t>(z) * M + m) * N + n] = acc;
          }
      EXPECT_TRUE(allClose(c.toHost(), ref, 1e-5, 1e-5, "reversed views")) << "N " << N << " mode " << mode;
    }
  }
}

// A banded B: batch entry t is rows t .. t + K - 1 of one table (the attention's relative-position products), so
// consecutive entries overlap and B is read in place instead of packed once per entry; N a multiple of the tile
// width (B in place) and not (B packed), A read in place (up to 4 column tiles of near rows) and packed (N = 160:
// 5 tiles, where gemm_tile_direct_b reads B).
// Double reference at 1e-5.
TEST(GemmBandedB, MatchesReference) {
  const int batch = 9, K = 23, ld = 170;
  const int rows = batch + K - 1;
  const Tensor table = Tensor::fromHost(randomValuesF(rows * ld, 81), {rows, ld});
  const std::vector<float> ht = table.toHost();
  for (const int N : {32, 64, 50, 160}) {
    for (const int M : {13, 40}) {
      const Tensor a = Tensor::fromHost(randomValuesF(batch * M * K, 82), {batch, M, K});
      const std::vector<float> ha = a.toHost();
      const Tensor c = Tensor::empty({batch, M, N});
      const GemmOperand va{&a.buffer(), 0, M * K, K, 1}, vb{&table.buffer(), 3, ld, ld, 1};
      // On the default tuning A is read in place up to 4 column tiles, B when N is a multiple of the tile width.
      const PackedPlan want = N == 50 ? kInPlaceA : N == 160 ? kInPlaceB : kInPlaceAB;
      expectKernels(
          [&] {
            gemm(batch, M, N, K, 1.0f, va, vb, 0.0f, GemmOutput{&c.buffer(), 0, M * N, N});
          },
          batch, M, N, K, va, vb, true, want);
      std::vector<double> ref(static_cast<std::size_t>(batch) * M * N, 0.0);
      for (int t = 0; t < batch; ++t)
        for (int m = 0; m < M; ++m)
          for (int n = 0; n < N; ++n) {
            double acc = 0.0;
            for (int k = 0; k < K; ++k)
              acc += static_cast<double>(ha[(t * M + m) * K + k]) *
                     ht[static_cast<std::size_t>(t + k) * ld + 3 + n];
            ref[(static_cast<std::size_t>(t) * M + m) * N + n] = acc;
          }
      EXPECT_TRUE(allClose(c.toHost(), ref, 1e-5, 1e-5, "banded B")) << "M " << M << " N " << N;
    }
  }
}

struct BiasCase {
  int batch, M, N, K;
  bool ta;
  PackedPlan want;  // on the default tuning
};

class GemmBiasPaths : public ::testing::TestWithParam<BiasCase> {};

TEST_P(GemmBiasPaths, EqualsFillThenAccumulate) {
  const BiasCase c = GetParam();
  const Shape sa = c.ta ? Shape{c.batch, c.K, c.M} : Shape{c.batch, c.M, c.K};
  const Shape sb{c.batch, c.K, c.N};
  const Tensor a = Tensor::fromHost(randomValuesF(shapeNumel(sa), 61), sa);
  const Tensor b = Tensor::fromHost(randomValuesF(shapeNumel(sb), 62), sb);
  // The bias starts 3 entries into its buffer, and C is a 2-column-offset window of wider rows (ldc = N + 5),
  // as the cross-attention's key/value projection writes into q | k | v.
  const int boff = 3, coff = 2, ldc = c.N + 5;
  const std::vector<float> bias_all = randomValuesF(c.N + boff, 63);
  const Tensor bias = Tensor::fromHost(bias_all, {c.N + boff});
  const Tensor bias_slice = Tensor::fromHost({bias_all.begin() + boff, bias_all.end()}, {c.N});
  const GemmOperand va = GemmOperand::rowMajor(a.buffer(), sa[1], sa[2], c.ta, true);
  const GemmOperand vb = GemmOperand::rowMajor(b.buffer(), c.K, c.N, false, true);
  const Tensor wide = Tensor::zeros({c.batch, c.M, ldc});
  // Never k-chunks: the bias epilogue takes the whole sum in one rounding.
  expectKernels(
      [&] {
        gemmBias(c.batch, c.M, c.N, c.K, 1.0f, va, vb, bias.buffer(), boff,
                 GemmOutput{&wide.buffer(), coff, c.M * ldc, ldc});
      },
      c.batch, c.M, c.N, c.K, va, vb, false, c.want);
  // The unfused path: every batch entry filled with the bias, then the product accumulated with beta 1.
  const Tensor filled = Tensor::empty({c.batch, c.M, c.N});
  detail::biasFillRows(bias_slice.buffer(), 0, filled.buffer(), c.N, c.batch * c.M * c.N);
  gemm(c.batch, c.M, c.N, c.K, 1.0f, va, vb, 1.0f, GemmOutput{&filled.buffer(), 0, c.M * c.N, c.N});
  const std::vector<float> w = wide.toHost(), u = filled.toHost();
  std::vector<float> f(u.size());
  std::size_t differ = 0, outside = 0;
  for (int r = 0; r < c.batch * c.M; ++r) {
    for (int n = 0; n < ldc; ++n) {
      const float v = w[static_cast<std::size_t>(r) * ldc + n];
      if (n < coff || n >= coff + c.N) {
        outside += v != 0.0f ? 1 : 0;
        continue;
      }
      f[static_cast<std::size_t>(r) * c.N + n - coff] = v;
    }
  }
  for (std::size_t i = 0; i < f.size(); ++i) differ += f[i] != u[i] ? 1 : 0;
  EXPECT_EQ(differ, 0U) << "gemmBias differs from fill + accumulate in " << differ << " of " << f.size();
  EXPECT_EQ(outside, 0U) << "gemmBias wrote outside its columns";
  const std::vector<float> ha = a.toHost(), hb = b.toHost(), hbias = bias_slice.toHost();
  std::vector<double> ref = testing::refMatmul(std::vector<double>(ha.begin(), ha.end()), sa,
                                               std::vector<double>(hb.begin(), hb.end()), sb, c.ta, false);
  for (std::size_t i = 0; i < ref.size(); ++i) ref[i] += hbias[i % static_cast<std::size_t>(c.N)];
  // Deep products are one K-term sum here (no k-chunks, as gemm() with beta 1): 3e-5 absolute per 500 terms.
  const double atol = 3e-5 * std::max(1.0, c.K / 500.0);
  EXPECT_TRUE(allClose(f, ref, 1e-5, atol, "gemmBias"));
}

INSTANTIATE_TEST_SUITE_P(
    Shapes, GemmBiasPaths,
    ::testing::Values(BiasCase{1, 37, 96, 20, false, kInPlaceA},   // A in place (3 tiles)
                      BiasCase{1, 37, 200, 20, false, kPackedAB},  // packed A (7 tiles), n tail
                      BiasCase{1, 29, 70, 33, false, kInPlaceA},   // n tail
                      BiasCase{3, 21, 32, 45, false, kInPlaceA},   // batched, A in place
                      BiasCase{2, 19, 50, 17, true, kInPlaceA},    // transposed A in place, n tail
                      BiasCase{1, 9, 40, 5000, false, kInPlaceA},  // deep K (one launch), A in place
                      BiasCase{1, 12, 130, 4400, true, kPackedAB}  // deep K, packed
                      ));

}  // namespace
}  // namespace endodepth
