// Element-wise ops: forward, finite-difference gradient checks (double host reference) and PyTorch
// references. Tolerances: forward 1e-6 relative (these ops are exact or one rounding in fp32), gradients 1e-3
// relative per element (see gradcheck.h); PyTorch references: exact up to 1 ulp (rtol 1e-6).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>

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

// Odd, non-power-of-two shapes: 2 x 3 x 37 x 5 and a ragged 1-D size that is not a multiple of the work-group
// size.
const Shape kShape{2, 3, 37, 5};
const Shape kRagged{65};

std::vector<double> binary(const std::vector<std::vector<double>>& in, double (*f)(double, double)) {
  std::vector<double> out(in[0].size());
  for (std::size_t i = 0; i < out.size(); ++i) out[i] = f(in[0][i], in[1][i]);
  return out;
}

TEST(Add, GradCheck) {
  for (const Shape& s : {kShape, kRagged}) {
    const auto n = static_cast<std::size_t>(shapeNumel(s));
    EXPECT_TRUE(testing::gradCheck(
        "add", [](const std::vector<Tensor>& t) { return add(t[0], t[1]); },
        [](const auto& in) { return binary(in, [](double a, double b) { return a + b; }); },
        {GradInput{s, randomValues(n, -2, 2, 1)}, GradInput{s, randomValues(n, -2, 2, 2)}}));
  }
}

TEST(Add, SameInputTwiceAccumulates) {
  EXPECT_TRUE(testing::gradCheck(
      "add(x, x)", [](const std::vector<Tensor>& t) { return add(t[0], t[0]); },
      [](const auto& in) {
        return binary({in[0], in[0]}, [](double a, double b) { return a + b; });
      },
      {GradInput{kRagged, randomValues(65, -2, 2, 3)}}));
}

TEST(Mul, GradCheck) {
  const auto n = static_cast<std::size_t>(shapeNumel(kShape));
  EXPECT_TRUE(testing::gradCheck(
      "mul", [](const std::vector<Tensor>& t) { return mul(t[0], t[1]); },
      [](const auto& in) { return binary(in, [](double a, double b) { return a * b; }); },
      {GradInput{kShape, randomValues(n, -2, 2, 4)}, GradInput{kShape, randomValues(n, -2, 2, 5)}}));
  // x * x: both gradient contributions land on the same input.
  EXPECT_TRUE(testing::gradCheck(
      "mul(x, x)", [](const std::vector<Tensor>& t) { return mul(t[0], t[0]); },
      [](const auto& in) {
        return binary({in[0], in[0]}, [](double a, double b) { return a * b; });
      },
      {GradInput{kRagged, randomValues(65, -2, 2, 6)}}));
  // Only one operand differentiable.
  EXPECT_TRUE(testing::gradCheck(
      "mul(x, const)", [](const std::vector<Tensor>& t) { return mul(t[0], t[1]); },
      [](const auto& in) { return binary(in, [](double a, double b) { return a * b; }); },
      {GradInput{kRagged, randomValues(65, -2, 2, 7)},
       GradInput{kRagged, randomValues(65, -2, 2, 8), false}}));
}

TEST(Scale, GradCheck) {
  EXPECT_TRUE(testing::gradCheck(
      "scale", [](const std::vector<Tensor>& t) { return scale(t[0], -0.375f); },
      [](const auto& in) {
        std::vector<double> o(in[0]);
        for (auto& v : o) v *= -0.375;
        return o;
      },
      {GradInput{kShape, randomValues(static_cast<std::size_t>(shapeNumel(kShape)), -3, 3, 9)}}));
}

TEST(Relu, GradCheck) {
  // Keep |x| >= 0.01 so that central differences (step 1e-6) never straddle the kink.
  EXPECT_TRUE(testing::gradCheck(
      "relu", [](const std::vector<Tensor>& t) { return relu(t[0]); },
      [](const auto& in) {
        std::vector<double> o(in[0]);
        for (auto& v : o) v = v > 0 ? v : 0.0;
        return o;
      },
      {GradInput{kShape, randomValues(static_cast<std::size_t>(shapeNumel(kShape)), -1, 1, 10, 0.01)}}));
}

// The fused residual end relu(a + b): bit for bit relu(add(a, b)), forward and both gradients (accumulated twice,
// and with the same tensor as both operands), zeros and NaN included; and by finite differences.
TEST(AddRelu, EqualsAddThenReluBitForBit) {
  const auto av = randomValues(static_cast<std::size_t>(shapeNumel(kShape)), -1, 1, 11);
  const auto bv = randomValues(av.size(), -1, 1, 12), gv = randomValues(av.size(), -1, 1, 13);
  std::vector<float> a(av.begin(), av.end()), b(bv.begin(), bv.end());
  a[0] = 0.0f;
  b[0] = -0.0f;
  a[1] = std::nanf("");
  a[2] = 0.25f;
  b[2] = -0.25f;
  const Tensor G = Tensor::fromHost({gv.begin(), gv.end()}, kShape);
  for (const bool same : {false, true}) {
    std::vector<float> out[2], ga[2], gb[2];
    for (int fused = 0; fused < 2; ++fused) {
      const Tensor A = Tensor::fromHost(a, kShape, true), B = Tensor::fromHost(b, kShape, true);
      const Tensor& rhs = same ? A : B;
      const Tensor Y = fused ? addRelu(A, rhs) : relu(add(A, rhs));
      Y.backward(G);
      Y.backward(G);
      out[fused] = Y.toHost();
      ga[fused] = A.grad().toHost();
      if (!same) gb[fused] = B.grad().toHost();
    }
    ASSERT_EQ(out[0].size(), out[1].size());
    for (std::size_t i = 0; i < out[0].size(); ++i) {
      EXPECT_EQ(std::memcmp(&out[0][i], &out[1][i], sizeof(float)), 0) << "forward " << i;
      EXPECT_EQ(std::memcmp(&ga[0][i], &ga[1][i], sizeof(float)), 0) << "grad a " << i;
    }
    EXPECT_EQ(gb[0], gb[1]);
  }
  EXPECT_TRUE(testing::gradCheck(
      "addRelu", [](const std::vector<Tensor>& t) { return addRelu(t[0], t[1]); },
      [](const auto& in) {
        std::vector<double> o(in[0]);
        for (std::size_t i = 0; i < o.size(); ++i) o[i] = std::max(in[0][i] + in[1][i], 0.0);
        return o;
      },
      {GradInput{kShape, randomValues(static_cast<std::size_t>(shapeNumel(kShape)), -1, 1, 14, 0.01)},
       GradInput{kShape, std::vector<double>(static_cast<std::size_t>(shapeNumel(kShape)), 0.0)}}));
}

// --- PyTorch references
// --------------------------------------------------------------------------------------------

struct Binary {
  const char* name;
  Tensor (*op)(const Tensor&, const Tensor&);
};

TEST(ElementwiseReference, MatchesPyTorch) {
  for (const Binary& b : {Binary{"add", add}, Binary{"mul", mul}}) {
    const std::string p = b.name;
    const Shape s = testing::fixtureShape(kFix, p + ".a");
    const Tensor A = Tensor::fromHost(testing::fixtureValues(kFix, p + ".a"), s, true);
    const Tensor B = Tensor::fromHost(testing::fixtureValues(kFix, p + ".b"), s, true);
    const Tensor Y = b.op(A, B);
    EXPECT_TRUE(allClose(Y, testing::fixtureValues(kFix, p + ".out"), 1e-6, 0, p + " forward"));
    Y.backward(Tensor::fromHost(testing::fixtureValues(kFix, p + ".g"), s));
    EXPECT_TRUE(allClose(A.grad(), testing::fixtureValues(kFix, p + ".grad_a"), 1e-6, 0, p + " grad a"));
    EXPECT_TRUE(allClose(B.grad(), testing::fixtureValues(kFix, p + ".grad_b"), 1e-6, 0, p + " grad b"));
  }
  {
    const Shape s = testing::fixtureShape(kFix, "scale.x");
    const Tensor X = Tensor::fromHost(testing::fixtureValues(kFix, "scale.x"), s, true);
    const float k = testing::fixtureValues(kFix, "scale.s")[0];
    const Tensor Y = scale(X, k);
    EXPECT_TRUE(allClose(Y, testing::fixtureValues(kFix, "scale.out"), 1e-6, 0, "scale forward"));
    Y.backward(Tensor::fromHost(testing::fixtureValues(kFix, "scale.g"), s));
    EXPECT_TRUE(allClose(X.grad(), testing::fixtureValues(kFix, "scale.grad_x"), 1e-6, 0, "scale grad"));
  }
  {
    const Shape s = testing::fixtureShape(kFix, "relu.x");
    const Tensor X = Tensor::fromHost(testing::fixtureValues(kFix, "relu.x"), s, true);
    const Tensor Y = relu(X);
    EXPECT_TRUE(allClose(Y, testing::fixtureValues(kFix, "relu.out"), 0, 0, "relu forward"));
    Y.backward(Tensor::fromHost(testing::fixtureValues(kFix, "relu.g"), s));
    EXPECT_TRUE(
        allClose(X.grad(), testing::fixtureValues(kFix, "relu.grad_x"), 0, 0, "relu grad (0 at the kink)"));
  }
}

}  // namespace
}  // namespace endodepth
