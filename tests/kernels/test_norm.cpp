// BatchNorm2d with batch statistics: forward against double, finite-difference gradient checks through the
// statistics (input, weight, bias), PyTorch references (F.batch_norm training=True, no running stats).
// Tolerances: forward 1e-4 relative + 1e-5 absolute (normalised values of order 1, fp32 statistics);
// gradients 1e-3 relative per element (gradcheck.h); PyTorch (float64): 1e-4 relative + 1e-5 of the largest
// magnitude.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "runtime/ops.h"
#include "runtime/ops_norm.h"
#include "tests/kernels/cnn_fixture.h"
#include "tests/support/gradcheck.h"

namespace endodepth {
namespace {

using testing::GradInput;
using testing::randomValues;

std::vector<double> refBatchNorm(const Shape& s, const std::vector<double>& x, const std::vector<double>* w,
                                 const std::vector<double>* b) {
  const std::int64_t N = s[0], C = s[1], HW = shapeNumel(s) / (N * C);
  std::vector<double> y(x.size());
  for (std::int64_t c = 0; c < C; ++c) {
    double mean = 0.0, var = 0.0;
    for (std::int64_t n = 0; n < N; ++n)
      for (std::int64_t i = 0; i < HW; ++i) mean += x[static_cast<std::size_t>((n * C + c) * HW + i)];
    mean /= static_cast<double>(N * HW);
    for (std::int64_t n = 0; n < N; ++n)
      for (std::int64_t i = 0; i < HW; ++i) {
        const double d = x[static_cast<std::size_t>((n * C + c) * HW + i)] - mean;
        var += d * d;
      }
    var /= static_cast<double>(N * HW);
    const double is = 1.0 / std::sqrt(var + 1e-5);
    for (std::int64_t n = 0; n < N; ++n)
      for (std::int64_t i = 0; i < HW; ++i) {
        const auto k = static_cast<std::size_t>((n * C + c) * HW + i);
        const double xh = (x[k] - mean) * is;
        y[k] = w ? (*w)[static_cast<std::size_t>(c)] * xh + (*b)[static_cast<std::size_t>(c)] : xh;
      }
  }
  return y;
}

const testing::GradCheckOptions kBnOpts{.fwd_rtol = 1e-4, .fwd_atol = 1e-5};

TEST(BatchNorm2d, GradCheckAffine) {
  for (const Shape& s : {Shape{2, 3, 9, 11}, Shape{1, 2, 5, 3}, Shape{3, 2, 1, 1}, Shape{2, 2, 1, 131}}) {
    const auto n = static_cast<std::size_t>(shapeNumel(s));
    const auto C = static_cast<std::size_t>(s[1]);
    EXPECT_TRUE(testing::gradCheck(
        "batchNorm2d " + shapeString(s),
        [](const std::vector<Tensor>& t) { return batchNorm2d(t[0], t[1], t[2]); },
        [&](const auto& in) { return refBatchNorm(s, in[0], &in[1], &in[2]); },
        {GradInput{s, randomValues(n, -2, 3, 91)}, GradInput{{s[1]}, randomValues(C, 0.5, 1.5, 92)},
         GradInput{{s[1]}, randomValues(C, -1, 1, 93)}},
        kBnOpts));
  }
}

TEST(BatchNorm2d, GradCheckNoAffineAndLargeChannel) {
  // 200 values per channel (> the 64-wide work-group, not a multiple of it), no affine parameters.
  const Shape s{2, 3, 10, 10};
  EXPECT_TRUE(testing::gradCheck(
      "batchNorm2d (no affine)", [](const std::vector<Tensor>& t) { return batchNorm2d(t[0], {}, {}); },
      [&](const auto& in) { return refBatchNorm(s, in[0], nullptr, nullptr); },
      {GradInput{s, randomValues(600, -1, 2, 94)}}, kBnOpts));
  // Only the affine parameters differentiable.
  EXPECT_TRUE(testing::gradCheck(
      "batchNorm2d (x constant)", [](const std::vector<Tensor>& t) { return batchNorm2d(t[0], t[1], t[2]); },
      [&](const auto& in) { return refBatchNorm(s, in[0], &in[1], &in[2]); },
      {GradInput{s, randomValues(600, -1, 2, 95), false}, GradInput{{3}, randomValues(3, 0.5, 1.5, 96)},
       GradInput{{3}, randomValues(3, -1, 1, 97)}},
      kBnOpts));
}

TEST(BatchNorm2d, LargeOffsetIsStable) {
  // Two-pass statistics: a mean of 1000 with unit spread still normalises to ~unit variance.
  const Shape s{2, 2, 17, 13};
  auto v = randomValues(static_cast<std::size_t>(shapeNumel(s)), -1, 1, 98);
  for (auto& x : v) x = static_cast<double>(static_cast<float>(x + 1000.0));
  const Tensor y = batchNorm2d(Tensor::fromHost({v.begin(), v.end()}, s), {}, {});
  EXPECT_TRUE(testing::allClose(y.toHost(), refBatchNorm(s, v, nullptr, nullptr), 2e-3, 2e-3, "offset 1000"));
}

TEST(BatchNorm2d, ShapeErrorsNameTheOp) {
  try {
    batchNorm2d(Tensor::zeros({2, 3, 4, 4}), Tensor::zeros({4}), Tensor::zeros({4}));
    FAIL() << "no error";
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("batchNorm2d"), std::string::npos) << e.what();
  }
  EXPECT_THROW(batchNorm2d(Tensor::zeros({2, 3, 4, 4}), Tensor::zeros({3}), {}), std::exception);
  EXPECT_THROW(batchNorm2d(Tensor::zeros({1, 3, 1, 1}), {}, {}), std::exception);  // one value per channel
}

// The fused BatchNorm + ReLU is relu(batchNorm2d) bit for bit, forward and all three gradients (the backward
// recomputes the ReLU's mask), with and without affine parameters and accumulating into existing gradients; and
// by finite differences against the double reference with a ReLU.
TEST(BatchNorm2dRelu, EqualsBatchNormThenReluBitForBit) {
  const Shape s{2, 3, 9, 11};
  const auto n = static_cast<std::size_t>(shapeNumel(s));
  const auto xv = randomValues(n, -2, 3, 101), wv = randomValues(3, -1.5, 1.5, 102),
             bv = randomValues(3, -1, 1, 103);
  const auto gv = randomValues(n, -1, 1, 104);
  const Tensor G = Tensor::fromHost({gv.begin(), gv.end()}, s);
  for (const bool affine : {true, false}) {
    std::vector<float> out[2], gx[2], gw[2], gb[2];
    for (int fused = 0; fused < 2; ++fused) {
      const Tensor x = Tensor::fromHost({xv.begin(), xv.end()}, s, true);
      const Tensor w = affine ? Tensor::fromHost({wv.begin(), wv.end()}, {3}, true) : Tensor();
      const Tensor b = affine ? Tensor::fromHost({bv.begin(), bv.end()}, {3}, true) : Tensor();
      const Tensor y = fused ? batchNorm2dRelu(x, w, b) : relu(batchNorm2d(x, w, b));
      y.backward(G);
      y.backward(G);  // accumulate: twice the gradient
      out[fused] = y.toHost();
      gx[fused] = x.grad().toHost();
      if (affine) {
        gw[fused] = w.grad().toHost();
        gb[fused] = b.grad().toHost();
      }
    }
    EXPECT_EQ(out[0], out[1]) << "forward, affine " << affine;
    EXPECT_EQ(gx[0], gx[1]) << "grad x, affine " << affine;
    EXPECT_EQ(gw[0], gw[1]) << "grad weight";
    EXPECT_EQ(gb[0], gb[1]) << "grad bias";
  }
  const Shape s2{2, 2, 5, 7};
  const auto n2 = static_cast<std::size_t>(shapeNumel(s2));
  EXPECT_TRUE(testing::gradCheck(
      "batchNorm2dRelu", [](const std::vector<Tensor>& t) { return batchNorm2dRelu(t[0], t[1], t[2]); },
      [&](const auto& in) {
        std::vector<double> y = refBatchNorm(s2, in[0], &in[1], &in[2]);
        for (double& v : y) v = std::max(v, 0.0);
        return y;
      },
      {GradInput{s2, randomValues(n2, -2, 3, 105)}, GradInput{{2}, randomValues(2, 0.5, 1.5, 106)},
       GradInput{{2}, randomValues(2, -0.3, 0.3, 107)}},
      kBnOpts));
}

TEST(BatchNormReference, MatchesPyTorch) {
  for (const char* p : {"batchnorm", "batchnorm_b1"}) {
    testing::checkAgainstPyTorch(
        p, {"x", "weight", "bias"}, [](const auto& t) { return batchNorm2d(t[0], t[1], t[2]); }, 1e-4, 1e-5);
  }
}

}  // namespace
}  // namespace endodepth
