// The packed GEMM's layout-specific paths (kernels/gemm_packed.cl) at sizes the small GemmGrad shapes do not reach:
// a row-major B read in place (gemm_tile_direct_b: N a multiple of the tile width, thin M), the transposed-B
// packing fast path (16 x 16 blocks, with tails in k and n), the transposed-A packing fast path (runs of 16 m,
// with tails in m and k), batched and shared operands, deep products (k-chunks). Forward against a double
// host reference (1e-5 relative + 1e-5 absolute, scaled with K beyond 500); the backward products reuse the same paths through their views.
// A read in place (gemm_tile_direct_a: N <= 2 tile widths by default) is reached by the thin-N cases. The bias
// epilogue (gemmBias) against the double reference and bit for bit against filling C and accumulating.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <vector>

#include "runtime/gemm.h"
#include "runtime/ops.h"
#include "runtime/ops_linear.h"
#include "tests/kernels/gemm_reference.h"
#include "tests/support/compare.h"
#include "tests/support/gradcheck.h"

namespace endodepth {
namespace {

using testing::allClose;
using testing::randomValues;

struct PathCase {
  Shape a, b;
  bool ta, tb;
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
  const Tensor out = matmul(ta, tb, c.ta, c.tb);
  // fp32 rounding of a K-term sum grows with K: 1e-5 absolute up to K = 500, proportionally beyond.
  const double K = static_cast<double>(c.ta ? c.a[c.a.size() - 2] : c.a.back());
  const double atol = 1e-5 * std::max(1.0, K / 500.0);
  EXPECT_TRUE(
      allClose(out.toHost(), testing::refMatmul(a32, c.a, b32, c.b, c.ta, c.tb), 1e-5, atol, "matmul"));
}

INSTANTIATE_TEST_SUITE_P(
    Shapes, GemmPaths,
    ::testing::Values(PathCase{{24, 40}, {40, 64}, false, false},       // row-major B, N % 32 == 0
                      PathCase{{3, 9, 70}, {3, 70, 96}, false, false},  // batched, in place
                      PathCase{{13, 35}, {2, 35, 128}, false, false},   // shared A, batched B
                      PathCase{{37, 20}, {37, 64}, true, false},        // transposed A, in-place B
                      PathCase{{20, 37}, {48, 37}, false, true},  // transposed B: 16 x 16 blocks + k tail
                      PathCase{{17, 33}, {40, 33}, false, true},  // transposed B: n tail
                      // Transposed (column-major) A: runs of 16 m copied as vectors, with tails in m and k.
                      PathCase{{45, 53}, {45, 40}, true, false},          // M = 53, K = 45
                      PathCase{{3, 29, 35}, {3, 29, 48}, true, false},    // batched, M = 35, K = 29
                      PathCase{{2, 33, 64}, {2, 48, 33}, true, true},     // batched, both transposed, M = 64
                      PathCase{{31, 16}, {31, 64}, true, false},          // M = 16: one run, in-place B
                      PathCase{{2, 16, 300}, {2, 50, 300}, false, true},  // batched transposed B (conv dW)
                      PathCase{{64, 48}, {48, 32}, false, false},
                      PathCase{{8, 5000}, {5000, 40}, false, false},  // deep K: k-chunks
                      PathCase{{2, 16, 4500},
                               {2, 48, 4500},
                               false,
                               true}));  // deep K, transposed B       // M = 64, one tile column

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
      gemm(batch, M, N, K, 1.0f, va, vb, 0.0f, GemmOutput{&c.buffer(), 0, M * N, N});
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
// width (B in place) and not (B packed), A read in place (up to 2 column tiles) and packed (N = 160: 5 tiles).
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
      gemm(batch, M, N, K, 1.0f, GemmOperand{&a.buffer(), 0, M * K, K, 1},
           GemmOperand{&table.buffer(), 3, ld, ld, 1}, 0.0f, GemmOutput{&c.buffer(), 0, M * N, N});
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
  gemmBias(c.batch, c.M, c.N, c.K, 1.0f, va, vb, bias.buffer(), boff,
           GemmOutput{&wide.buffer(), coff, c.M * ldc, ldc});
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

INSTANTIATE_TEST_SUITE_P(Shapes, GemmBiasPaths,
                         ::testing::Values(BiasCase{1, 37, 96, 20, false},  // A in place (3 tiles), full in n
                                           BiasCase{1, 37, 200, 20, false},  // packed A (7 tiles), n tail
                                           BiasCase{1, 29, 70, 33, false},   // n tail
                                           BiasCase{3, 21, 32, 45, false},   // batched, A in place
                                           BiasCase{2, 19, 50, 17, true},    // transposed A in place, n tail
                                           BiasCase{1, 9, 40, 5000, false},  // deep K: k-chunks, A in place
                                           BiasCase{1, 12, 130, 4400, true}  // deep K, packed
                                           ));

}  // namespace
}  // namespace endodepth
