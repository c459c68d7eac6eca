// GEMM: every transpose combination, batched and broadcast operands, odd sizes.
// Tolerances: forward 1e-5 relative + 1e-6 absolute against double; gradients 1e-3 (gradcheck.h); PyTorch
// 1e-5.
#include <fmt/format.h>
#include <fmt/ranges.h>
#include <gtest/gtest.h>

#include "runtime/ops.h"
#include "tests/kernels/gemm_reference.h"
#include "tests/support/compare.h"
#include "tests/support/fixtures.h"
#include "tests/support/gradcheck.h"

namespace endodepth {
namespace {

using testing::allClose;
using testing::GradInput;
using testing::randomValues;

constexpr const char* kFix = "basic.safetensors";

// Host reference of matmul in double: a is [Ba?, r, c], b likewise; batch 0 entries are shared.

struct Case {
  Shape a, b;
  bool ta, tb;
};

class GemmGrad : public ::testing::TestWithParam<Case> {};

TEST_P(GemmGrad, ForwardAndGradients) {
  const Case c = GetParam();
  const auto na = static_cast<std::size_t>(shapeNumel(c.a)), nb = static_cast<std::size_t>(shapeNumel(c.b));
  EXPECT_TRUE(testing::gradCheck(
      "matmul", [&](const std::vector<Tensor>& t) { return matmul(t[0], t[1], c.ta, c.tb); },
      [&](const auto& in) { return testing::refMatmul(in[0], c.a, in[1], c.b, c.ta, c.tb); },
      {GradInput{c.a, randomValues(na, -1, 1, 21)}, GradInput{c.b, randomValues(nb, -1, 1, 22)}},
      testing::GradCheckOptions{.fwd_rtol = 1e-5, .fwd_atol = 1e-6}));
}

INSTANTIATE_TEST_SUITE_P(
    Shapes, GemmGrad,
    ::testing::Values(Case{{7, 13}, {13, 5}, false, false}, Case{{13, 7}, {13, 5}, true, false},
                      Case{{7, 13}, {5, 13}, false, true}, Case{{13, 7}, {5, 13}, true, true},
                      Case{{1, 9}, {9, 1}, false, false},          // a dot product
                      Case{{3, 5, 11}, {3, 11, 4}, false, false},  // batched
                      Case{{2, 11, 5}, {2, 4, 11}, true, true},    // batched, both transposed
                      Case{{3, 5, 11}, {11, 6}, false, false},     // shared B (linear layer)
                      Case{{3, 11, 5}, {6, 11}, true, true},       // shared B, transposed
                      Case{{5, 11}, {3, 11, 6}, false, false},     // shared A
                      Case{{11, 5}, {3, 6, 11}, true, true}),      // shared A, transposed
    [](const ::testing::TestParamInfo<Case>& p) {
      auto dims = [](const Shape& s) { return fmt::format("{}", fmt::join(s, "x")); };
      return dims(p.param.a) + (p.param.ta ? "T" : "") + "_" + dims(p.param.b) + (p.param.tb ? "T" : "");
    });

TEST(GemmReference, MatchesPyTorch) {
  for (const char* name : {"gemm_t00", "gemm_t01", "gemm_t10", "gemm_t11", "bgemm_shared_b", "bgemm_t11"}) {
    const std::string p = name;
    const bool ta = p == "gemm_t10" || p == "gemm_t11" || p == "bgemm_t11";
    const bool tb = p == "gemm_t01" || p == "gemm_t11" || p == "bgemm_t11";
    const Tensor A =
        Tensor::fromHost(testing::fixtureValues(kFix, p + ".a"), testing::fixtureShape(kFix, p + ".a"), true);
    const Tensor B =
        Tensor::fromHost(testing::fixtureValues(kFix, p + ".b"), testing::fixtureShape(kFix, p + ".b"), true);
    const Tensor C = matmul(A, B, ta, tb);
    EXPECT_EQ(C.shape(), testing::fixtureShape(kFix, p + ".out")) << p;
    EXPECT_TRUE(allClose(C, testing::fixtureValues(kFix, p + ".out"), 1e-5, 1e-6, p + " forward"));
    C.backward(Tensor::fromHost(testing::fixtureValues(kFix, p + ".g"), C.shape()));
    EXPECT_TRUE(allClose(A.grad(), testing::fixtureValues(kFix, p + ".grad_a"), 1e-5, 1e-6, p + " grad a"));
    EXPECT_TRUE(allClose(B.grad(), testing::fixtureValues(kFix, p + ".grad_b"), 1e-5, 1e-6, p + " grad b"));
  }
}

TEST(Gemm, LargerOddSizesAgainstDouble) {
  const Shape sa{131, 257}, sb{257, 67};
  const auto a = randomValues(131 * 257, -1, 1, 23), b = randomValues(257 * 67, -1, 1, 24);
  std::vector<double> ar(a.size()), br(b.size());
  for (std::size_t i = 0; i < a.size(); ++i) ar[i] = static_cast<float>(a[i]);
  for (std::size_t i = 0; i < b.size(); ++i) br[i] = static_cast<float>(b[i]);
  const Tensor C =
      matmul(Tensor::fromHost({a.begin(), a.end()}, sa), Tensor::fromHost({b.begin(), b.end()}, sb));
  EXPECT_TRUE(testing::allClose(C.toHost(), testing::refMatmul(ar, sa, br, sb, false, false), 1e-4, 1e-5,
                                "131x257x67"));
}

}  // namespace
}  // namespace endodepth
