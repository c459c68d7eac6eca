// LeakyReLU(0.2), sigmoid, tanh: forward against double, gradient checks, PyTorch references. ReLU / LeakyReLU
// backward from the output: the same gradient bits as the input's mask, at signed zeros, NaN, inf and
// subnormals too, and the input's contents are not read after the forward.
// Tolerances: forward 1e-6 relative + 1e-7 absolute (LeakyReLU exact; sigmoid / tanh within a few ulp);
// gradients 1e-3 relative (gradcheck.h); PyTorch (float64): 1e-5 relative + 1e-6 of the largest magnitude.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>

#include "runtime/ops.h"
#include "runtime/ops_activation.h"
#include "tests/kernels/cnn_fixture.h"
#include "tests/support/gradcheck.h"

namespace endodepth {
namespace {

using testing::GradInput;
using testing::randomValues;

const Shape kShape{2, 3, 9, 11};

std::vector<double> mapValues(const std::vector<double>& x, double (*f)(double)) {
  std::vector<double> y(x.size());
  for (std::size_t i = 0; i < x.size(); ++i) y[i] = f(x[i]);
  return y;
}

TEST(Activation, LeakyReluGradCheck) {
  EXPECT_TRUE(testing::gradCheck(
      "leakyRelu", [](const std::vector<Tensor>& t) { return leakyRelu(t[0], 0.2f); },
      [](const auto& in) { return mapValues(in[0], [](double v) { return v > 0 ? v : 0.2 * v; }); },
      {GradInput{kShape, randomValues(594, -3, 3, 101, 1e-3)}},
      testing::GradCheckOptions{.fwd_rtol = 1e-6, .fwd_atol = 1e-7}));
}

TEST(Activation, SigmoidGradCheck) {
  EXPECT_TRUE(testing::gradCheck(
      "sigmoid", [](const std::vector<Tensor>& t) { return sigmoid(t[0]); },
      [](const auto& in) { return mapValues(in[0], [](double v) { return 1.0 / (1.0 + std::exp(-v)); }); },
      {GradInput{kShape, randomValues(594, -8, 8, 102)}},
      testing::GradCheckOptions{.fwd_rtol = 1e-6, .fwd_atol = 1e-7}));
}

TEST(Activation, TanhGradCheck) {
  EXPECT_TRUE(testing::gradCheck(
      "tanh", [](const std::vector<Tensor>& t) { return endodepth::tanh(t[0]); },
      [](const auto& in) { return mapValues(in[0], [](double v) { return std::tanh(v); }); },
      {GradInput{kShape, randomValues(594, -4, 4, 103)}},
      testing::GradCheckOptions{.fwd_rtol = 1e-6, .fwd_atol = 1e-7}));
}

TEST(Activation, SaturatesWithoutNaN) {
  const Tensor x = Tensor::fromHost({-200.0f, -90.0f, 0.0f, 90.0f, 200.0f}, {5});
  const auto s = sigmoid(x).toHost(), t = endodepth::tanh(x).toHost();
  for (int i = 0; i < 5; ++i) {
    EXPECT_TRUE(std::isfinite(s[static_cast<std::size_t>(i)]));
    EXPECT_TRUE(std::isfinite(t[static_cast<std::size_t>(i)]));
  }
  EXPECT_EQ(s[0], 0.0f);
  EXPECT_EQ(s[4], 1.0f);
  EXPECT_NEAR(t[4], 1.0f, 1e-7);  // OpenCL's tanh is within a few ulp (PoCL gives 1 - 2^-24)
}

// Edge values where the output's sign could differ from the input's: signed zeros, subnormals, infinities,
// NaN.
std::vector<float> edgeValues() {
  const float inf = std::numeric_limits<float>::infinity();
  const float sub = std::numeric_limits<float>::denorm_min();
  return {0.0f,
          -0.0f,
          sub,
          -sub,
          1e-38f,
          -1e-38f,
          1.0f,
          -1.0f,
          inf,
          -inf,
          std::numeric_limits<float>::quiet_NaN(),
          3.5f,
          -2.25f,
          7e30f,
          -7e30f};
}

std::uint32_t bitsOf(float v) {
  std::uint32_t b = 0;
  std::memcpy(&b, &v, sizeof b);
  return b;
}

// dx of f at x for upstream g (accumulated once onto a leaf), with x's contents overwritten by `clobber`
// after the forward: a backward that read the input would see the clobbered values.
std::vector<float> backwardAfterClobber(Tensor (*f)(const Tensor&), const std::vector<float>& x,
                                        const std::vector<float>& g, const std::vector<float>& clobber) {
  const Shape shape{static_cast<std::int64_t>(x.size())};
  Tensor leaf = Tensor::fromHost(x, shape, true);
  Tensor pre = scale(leaf, 1.0f);  // a non-leaf input, as in a network
  Tensor y = f(pre);
  pre.copyFromHost(clobber);
  y.backward(Tensor::fromHost(g, shape));
  return leaf.grad().toHost();
}

std::vector<float> expectedMask(const std::vector<float>& x, const std::vector<float>& g, float slope) {
  std::vector<float> dx(x.size());
  for (std::size_t i = 0; i < x.size(); ++i) dx[i] = x[i] > 0.0f ? g[i] : slope * g[i];
  return dx;
}

void expectSameBits(const std::vector<float>& got, const std::vector<float>& want) {
  ASSERT_EQ(got.size(), want.size());
  for (std::size_t i = 0; i < got.size(); ++i) EXPECT_EQ(bitsOf(got[i]), bitsOf(want[i])) << "element " << i;
}

Tensor relu02(const Tensor& x) {
  return leakyRelu(x, 0.2f);
}
Tensor reluNeg(const Tensor& x) {
  return leakyRelu(x, -0.5f);
}

TEST(Relu, BackwardFromOutputMatchesInputMaskBitForBit) {
  const std::vector<float> x = edgeValues();
  std::vector<float> g(x.size()), clobber(x.size());
  for (std::size_t i = 0; i < x.size(); ++i) {
    g[i] = 0.1f + 0.37f * static_cast<float>(i);
    clobber[i] = x[i] > 0.0f ? -1.0f : 1.0f;  // every element's sign flipped
  }
  expectSameBits(backwardAfterClobber(relu, x, g, clobber), expectedMask(x, g, 0.0f));
}

TEST(Activation, LeakyReluBackwardFromOutputMatchesInputMaskBitForBit) {
  const std::vector<float> x = edgeValues();
  std::vector<float> g(x.size()), clobber(x.size());
  for (std::size_t i = 0; i < x.size(); ++i) {
    g[i] = -0.3f + 0.41f * static_cast<float>(i);
    clobber[i] = x[i] > 0.0f ? -1.0f : 1.0f;
  }
  expectSameBits(backwardAfterClobber(relu02, x, g, clobber), expectedMask(x, g, 0.2f));
}

TEST(Activation, LeakyReluNegativeSlopeStillUsesTheInputsSign) {
  // y = -0.5 x > 0 for x < 0: the output's sign is not the input's, so the backward must keep the input.
  const std::vector<float> x{-2.0f, -0.5f, 0.0f, 0.5f, 2.0f};
  const std::vector<float> g{1.0f, 2.0f, 3.0f, 4.0f, 5.0f};
  expectSameBits(backwardAfterClobber(reluNeg, x, g, x), expectedMask(x, g, -0.5f));
}

TEST(Relu, BackwardAccumulatesOntoAnExistingGradient) {
  // x feeds relu twice: the second contribution accumulates (beta = 1) with the same mask.
  const std::vector<float> xv{-1.0f, 0.0f, 2.0f, -0.0f, 3.0f};
  Tensor x = Tensor::fromHost(xv, {5}, true);
  Tensor y = add(relu(x), relu(x));
  y.backward(Tensor::fromHost({1.0f, 1.0f, 1.0f, 1.0f, 1.0f}, {5}));
  expectSameBits(x.grad().toHost(), {0.0f, 0.0f, 2.0f, 0.0f, 2.0f});
}

TEST(ActivationReference, MatchesPyTorch) {
  testing::checkAgainstPyTorch(
      "leaky_relu", {"x"}, [](const auto& t) { return leakyRelu(t[0], 0.2f); }, 1e-6, 1e-7);
  testing::checkAgainstPyTorch(
      "sigmoid", {"x"}, [](const auto& t) { return sigmoid(t[0]); }, 1e-5, 1e-6);
  testing::checkAgainstPyTorch(
      "tanh", {"x"}, [](const auto& t) { return endodepth::tanh(t[0]); }, 1e-5, 1e-6);
}

}  // namespace
}  // namespace endodepth
