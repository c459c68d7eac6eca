// Reductions: sum, mean and the sum of squares used by gradient clipping.
// Tolerances: forward 1e-5 relative against double (fp32 accumulation over ~1000 terms in 256 interleaved
// partials), gradients 1e-3 (gradcheck.h); PyTorch: 1e-5 relative (different summation order).
#include <gtest/gtest.h>

#include <cmath>

#include "runtime/ops.h"
#include "tests/support/compare.h"
#include "tests/support/fixtures.h"
#include "tests/support/gradcheck.h"

namespace endodepth {
namespace {

using testing::allClose;
using testing::GradInput;
using testing::randomValues;

constexpr const char* kFix = "basic.safetensors";

std::vector<double> refSum(const std::vector<double>& x, double s) {
  double acc = 0.0;
  for (double v : x) acc += v;
  return {s * acc};
}

TEST(Sum, GradCheckOverSizesAroundThePartialCount) {
  for (std::int64_t n : {1, 7, 255, 256, 257, 1000, 4099}) {
    EXPECT_TRUE(testing::gradCheck(
        "sum", [](const std::vector<Tensor>& t) { return sum(t[0]); },
        [](const auto& in) { return refSum(in[0], 1.0); },
        {GradInput{{n}, randomValues(static_cast<std::size_t>(n), -1, 1, static_cast<std::uint32_t>(n))}}))
        << "n = " << n;
  }
}

TEST(Mean, GradCheck) {
  for (const Shape& s : {Shape{3, 5, 7}, Shape{2, 1, 129, 3}}) {
    const auto n = static_cast<std::size_t>(shapeNumel(s));
    EXPECT_TRUE(testing::gradCheck(
        "mean", [](const std::vector<Tensor>& t) { return mean(t[0]); },
        [n](const auto& in) { return refSum(in[0], 1.0 / static_cast<double>(n)); },
        {GradInput{s, randomValues(n, -4, 4, 11)}}));
  }
}

TEST(Sum, LargeInputStaysAccurate) {
  const std::size_t n = 1 << 20;
  const auto v = randomValues(n, 0, 1, 12);
  const Tensor x = Tensor::fromHost(std::vector<float>(v.begin(), v.end()), {static_cast<std::int64_t>(n)});
  double ref = 0.0;
  for (double d : v) ref += static_cast<float>(d);
  EXPECT_NEAR(sum(x).item(), ref, 1e-5 * ref);
  EXPECT_NEAR(mean(x).item(), ref / static_cast<double>(n), 1e-5 * ref / static_cast<double>(n));
}

TEST(SumOfSquares, MatchesDoubleOverSeveralTensors) {
  const auto a = randomValues(1001, -1, 1, 13), b = randomValues(17, -3, 3, 14);
  const std::vector<Tensor> xs{Tensor::fromHost({a.begin(), a.end()}, {1001}),
                               Tensor::fromHost({b.begin(), b.end()}, {17})};
  double ref = 0.0;
  for (double v : a) ref += static_cast<double>(static_cast<float>(v)) * static_cast<float>(v);
  for (double v : b) ref += static_cast<double>(static_cast<float>(v)) * static_cast<float>(v);
  EXPECT_NEAR(sumOfSquares(xs).item(), ref, 1e-5 * ref);
  EXPECT_EQ(sumOfSquares({}).item(), 0.0f);
}

TEST(ReduceReference, MatchesPyTorch) {
  for (const char* name : {"sum", "mean"}) {
    const std::string p = name;
    const Shape s = testing::fixtureShape(kFix, p + ".x");
    const Tensor X = Tensor::fromHost(testing::fixtureValues(kFix, p + ".x"), s, true);
    const Tensor Y = p == "sum" ? sum(X) : mean(X);
    EXPECT_EQ(Y.ndim(), 0) << "a scalar, like PyTorch";
    EXPECT_TRUE(allClose(Y, testing::fixtureValues(kFix, p + ".out"), 1e-5, 0, p + " forward"));
    Y.backward(Tensor::fromHost(testing::fixtureValues(kFix, p + ".g"), {}));
    EXPECT_TRUE(allClose(X.grad(), testing::fixtureValues(kFix, p + ".grad_x"), 1e-6, 0, p + " grad"));
  }
}

}  // namespace
}  // namespace endodepth
