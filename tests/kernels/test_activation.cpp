// LeakyReLU(0.2), sigmoid, tanh: forward against double, gradient checks, PyTorch references.
// Tolerances: forward 1e-6 relative + 1e-7 absolute (LeakyReLU exact; sigmoid / tanh within a few ulp);
// gradients 1e-3 relative (gradcheck.h); PyTorch (float64): 1e-5 relative + 1e-6 of the largest magnitude.
#include <gtest/gtest.h>

#include <cmath>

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
