// The packed GEMM's layout-specific paths (kernels/gemm_packed.cl) at sizes the small GemmGrad shapes do not reach:
// a row-major B read in place (gemm_tile_direct_b: N a multiple of the tile width, thin M), the transposed-B
// packing fast path (16 x 16 blocks, with tails in k and n), the transposed-A packing fast path (runs of 16 m,
// with tails in m and k), batched and shared operands, deep products (k-chunks). Forward against a double
// host reference (1e-5 relative + 1e-5 absolute, scaled with K beyond 500); the backward products reuse the same paths through their views.
#include <gtest/gtest.h>

#include <algorithm>
#include <vector>

#include "runtime/ops.h"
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

}  // namespace
}  // namespace endodepth
