// Linear layer y = x W^T + b and LayerNorm.
// Tolerances: forward 1e-5 relative + 1e-6 absolute against double; gradients 1e-3 relative (gradcheck.h);
// PyTorch (double-precision references from gen_attention.py) 1e-5 relative + 1e-5 absolute.
#include <gtest/gtest.h>

#include <string>

#include <cmath>

#include "runtime/ops_layernorm.h"
#include "runtime/ops_linear.h"
#include "tests/kernels/attn_fixture.h"
#include "tests/support/compare.h"
#include "tests/support/gradcheck.h"

namespace endodepth {
namespace {

using attn_test::closeReport;
using attn_test::fixture;
using attn_test::fixtureTensor;
using testing::GradInput;
using testing::randomValues;

std::vector<double> refLinear(const std::vector<double>& x, const std::vector<double>& w,
                              const std::vector<double>* b, int rows, int in, int out) {
  std::vector<double> y(static_cast<std::size_t>(rows) * out);
  for (int r = 0; r < rows; ++r)
    for (int o = 0; o < out; ++o) {
      double acc = b ? (*b)[o] : 0.0;
      for (int i = 0; i < in; ++i) acc += x[r * in + i] * w[o * in + i];
      y[r * out + o] = acc;
    }
  return y;
}

TEST(Linear, GradCheckWithAndWithoutBias) {
  const int rows = 2 * 7, in = 11, out = 5;
  EXPECT_TRUE(testing::gradCheck(
      "linear", [](const std::vector<Tensor>& t) { return linear(t[0], t[1], t[2]); },
      [&](const auto& v) { return refLinear(v[0], v[1], &v[2], rows, in, out); },
      {GradInput{{2, 7, in}, randomValues(rows * in, -1, 1, 1)},
       GradInput{{out, in}, randomValues(out * in, -1, 1, 2)},
       GradInput{{out}, randomValues(out, -1, 1, 3)}}));
  EXPECT_TRUE(testing::gradCheck(
      "linear (no bias)", [](const std::vector<Tensor>& t) { return linear(t[0], t[1]); },
      [&](const auto& v) { return refLinear(v[0], v[1], nullptr, 13, 3, 4); },
      {GradInput{{13, 3}, randomValues(39, -1, 1, 4)}, GradInput{{4, 3}, randomValues(12, -1, 1, 5)}}));
}

TEST(Linear, RejectsBadShapes) {
  const Tensor x = Tensor::zeros({3, 4}), w = Tensor::zeros({5, 3});
  try {
    linear(x, w);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("linear:"), std::string::npos) << e.what();
  }
  EXPECT_THROW(linear(x, Tensor::zeros({5, 4}), Tensor::zeros({4})), Error);
}

TEST(LinearReference, MatchesPyTorch) {
  const Tensor x = fixtureTensor("linear.x", true), w = fixtureTensor("linear.w", true),
               b = fixtureTensor("linear.b", true);
  const Tensor y = linear(x, w, b);
  EXPECT_EQ(y.shape(), (Shape{2, 13, 5}));
  EXPECT_TRUE(closeReport(y, fixture("linear.out"), 1e-5, 1e-5, "linear forward"));
  y.backward(fixtureTensor("linear.g"));
  EXPECT_TRUE(closeReport(x.grad(), fixture("linear.grad_x"), 1e-5, 1e-5, "linear grad x"));
  EXPECT_TRUE(closeReport(w.grad(), fixture("linear.grad_w"), 1e-5, 1e-5, "linear grad w"));
  EXPECT_TRUE(closeReport(b.grad(), fixture("linear.grad_b"), 1e-5, 1e-5, "linear grad b"));
}

std::vector<double> refLayerNorm(const std::vector<double>& x, const std::vector<double>& g,
                                 const std::vector<double>& b, int cols, double eps) {
  std::vector<double> y(x.size());
  const std::size_t rows = x.size() / cols;
  for (std::size_t r = 0; r < rows; ++r) {
    double m = 0, v = 0;
    for (int c = 0; c < cols; ++c) m += x[r * cols + c];
    m /= cols;
    for (int c = 0; c < cols; ++c) v += (x[r * cols + c] - m) * (x[r * cols + c] - m);
    v /= cols;
    for (int c = 0; c < cols; ++c) y[r * cols + c] = (x[r * cols + c] - m) / std::sqrt(v + eps) * g[c] + b[c];
  }
  return y;
}

TEST(LayerNorm, GradCheck) {
  const int cols = 17;
  EXPECT_TRUE(testing::gradCheck(
      "layerNorm", [](const std::vector<Tensor>& t) { return layerNorm(t[0], t[1], t[2]); },
      [&](const auto& v) { return refLayerNorm(v[0], v[1], v[2], cols, 1e-5); },
      {GradInput{{3, 5, cols}, randomValues(15 * cols, -2, 3, 6)},
       GradInput{{cols}, randomValues(cols, 0.5, 1.5, 7)}, GradInput{{cols}, randomValues(cols, -1, 1, 8)}},
      testing::GradCheckOptions{.fwd_rtol = 1e-5, .fwd_atol = 1e-5}));
}

// 32 and 48 features: the parameter gradients' column sums run 16 columns per work-item (colsum_partial16,
// layernorm_bwd_params_partial16); 70 rows, more than the 64 partial sums, so partials wrap. x is checked at 32
// only (the finite differences over 70 x 48 inputs would take long), the parameters at both.
TEST(LayerNorm, GradCheckVectorColumnSums) {
  for (const int cols : {32, 48}) {
    const int rows = 70;
    EXPECT_TRUE(testing::gradCheck(
        "layerNorm cols " + std::to_string(cols),
        [](const std::vector<Tensor>& t) { return layerNorm(t[0], t[1], t[2]); },
        [&](const auto& v) { return refLayerNorm(v[0], v[1], v[2], cols, 1e-5); },
        {GradInput{{rows, cols}, randomValues(static_cast<std::size_t>(rows) * cols, -2, 3, 9), cols == 32},
         GradInput{{cols}, randomValues(cols, 0.5, 1.5, 10)},
         GradInput{{cols}, randomValues(cols, -1, 1, 11)}},
        testing::GradCheckOptions{.fwd_rtol = 1e-5, .fwd_atol = 1e-5}));
  }
  const int rows = 70, in = 3, out = 32;  // linear's bias gradient through colsum_partial16
  EXPECT_TRUE(testing::gradCheck(
      "linear out 32", [](const std::vector<Tensor>& t) { return linear(t[0], t[1], t[2]); },
      [&](const auto& v) { return refLinear(v[0], v[1], &v[2], rows, in, out); },
      {GradInput{{rows, in}, randomValues(rows * in, -1, 1, 12)},
       GradInput{{out, in}, randomValues(out * in, -1, 1, 13)},
       GradInput{{out}, randomValues(out, -1, 1, 14)}}));
}

TEST(LayerNormReference, MatchesPyTorch) {
  const Tensor x = fixtureTensor("layernorm.x", true), g = fixtureTensor("layernorm.gamma", true),
               b = fixtureTensor("layernorm.beta", true);
  const Tensor y = layerNorm(x, g, b);
  EXPECT_TRUE(closeReport(y, fixture("layernorm.out"), 1e-5, 1e-5, "layerNorm forward"));
  y.backward(fixtureTensor("layernorm.g"));
  EXPECT_TRUE(closeReport(x.grad(), fixture("layernorm.grad_x"), 1e-4, 1e-5, "layerNorm grad x"));
  EXPECT_TRUE(closeReport(g.grad(), fixture("layernorm.grad_gamma"), 1e-5, 1e-5, "layerNorm grad gamma"));
  EXPECT_TRUE(closeReport(b.grad(), fixture("layernorm.grad_beta"), 1e-5, 1e-5, "layerNorm grad beta"));
  EXPECT_THROW(layerNorm(x, Tensor::zeros({19}), b), Error);
}

}  // namespace
}  // namespace endodepth
