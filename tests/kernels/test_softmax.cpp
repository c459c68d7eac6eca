// Softmax with an additive mask, logsumexp, tensor-wide std and masked mean.
// Tolerances: forward 1e-5 relative + 1e-6 absolute against double; gradients 1e-3 relative (gradcheck.h);
// PyTorch (double-precision references from gen_attention.py) 1e-5 relative + 1e-6 absolute (gradients 1e-5
// abs).
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "runtime/ops_softmax.h"
#include "runtime/ops_stats.h"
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

constexpr double kInf = std::numeric_limits<double>::infinity();

std::vector<double> refSoftmax(const std::vector<double>& x, const std::vector<double>* mask, int n) {
  std::vector<double> y(x.size());
  const std::size_t rows = x.size() / n, mrows = mask ? mask->size() / n : 1;
  for (std::size_t r = 0; r < rows; ++r) {
    double m = -kInf, s = 0;
    auto v = [&](int j) { return x[r * n + j] + (mask ? (*mask)[(r % mrows) * n + j] : 0.0); };
    for (int j = 0; j < n; ++j) m = std::max(m, v(j));
    for (int j = 0; j < n; ++j) s += std::exp(v(j) - m);
    for (int j = 0; j < n; ++j) y[r * n + j] = std::exp(v(j) - m) / s;
  }
  return y;
}

TEST(Softmax, GradCheckWithCausalMask) {
  const int n = 7;
  std::vector<double> mask(n * n, 0.0);
  for (int i = 0; i < n; ++i)
    for (int j = i + 1; j < n; ++j) mask[i * n + j] = -kInf;
  const std::vector<float> maskf(mask.begin(), mask.end());
  EXPECT_TRUE(testing::gradCheck(
      "softmax(mask)",
      [&](const std::vector<Tensor>& t) {
        return softmax(t[0], Tensor::fromHost(maskf, {n, n}));
      },
      [&](const auto& v) { return refSoftmax(v[0], &mask, n); },
      {GradInput{{2, 3, n, n}, randomValues(6 * n * n, -3, 3, 9)}}));
  EXPECT_TRUE(testing::gradCheck(
      "softmax", [](const std::vector<Tensor>& t) { return softmax(t[0]); },
      [&](const auto& v) { return refSoftmax(v[0], nullptr, 13); },
      {GradInput{{5, 13}, randomValues(65, -4, 4, 10)}}));
}

TEST(Softmax, AllMaskedRowGivesZerosNotNaN) {
  const float ninf = -std::numeric_limits<float>::infinity();
  const Tensor x = Tensor::fromHost({1, 2, 3, 4, 5, 6}, {2, 3}, true);
  const Tensor m = Tensor::fromHost({ninf, ninf, ninf, 0, 0, ninf}, {2, 3});
  const Tensor y = softmax(x, m);
  const auto v = y.toHost();
  EXPECT_EQ(v[0], 0.0f);
  EXPECT_EQ(v[2], 0.0f);
  EXPECT_NEAR(v[3], 1.0 / (1.0 + std::exp(1.0)), 1e-6);
  y.backward(Tensor::full({2, 3}, 1.0f));
  for (float g : x.grad().toHost()) EXPECT_TRUE(std::isfinite(g));
  EXPECT_THROW(softmax(x, Tensor::zeros({2})), Error);
}

TEST(SoftmaxReference, MatchesPyTorch) {
  for (const std::string p : {"softmax_mask", "softmax"}) {
    const Tensor x = fixtureTensor(p + ".x", true);
    const Tensor y = p == "softmax" ? softmax(x) : softmax(x, fixtureTensor(p + ".mask"));
    EXPECT_TRUE(closeReport(y, fixture(p + ".out"), 1e-5, 1e-6, p + " forward"));
    y.backward(fixtureTensor(p + ".g"));
    EXPECT_TRUE(closeReport(x.grad(), fixture(p + ".grad_x"), 1e-5, 1e-5, p + " grad"));
  }
}

std::vector<double> refLogsumexp(const std::vector<double>& x, int outer, int n, int inner) {
  std::vector<double> y(static_cast<std::size_t>(outer) * inner);
  for (int o = 0; o < outer; ++o)
    for (int k = 0; k < inner; ++k) {
      double m = -kInf, s = 0;
      for (int j = 0; j < n; ++j) m = std::max(m, x[(o * n + j) * inner + k]);
      for (int j = 0; j < n; ++j) s += std::exp(x[(o * n + j) * inner + k] - m);
      y[o * inner + k] = m + std::log(s);
    }
  return y;
}

TEST(Logsumexp, GradCheckOverEveryAxis) {
  const Shape s{3, 5, 4};
  for (int axis : {0, 1, 2, -1}) {
    const int ax = axis < 0 ? axis + 3 : axis;
    int outer = 1, inner = 1;
    for (int i = 0; i < ax; ++i) outer *= static_cast<int>(s[i]);
    for (int i = ax + 1; i < 3; ++i) inner *= static_cast<int>(s[i]);
    const int n = static_cast<int>(s[ax]);
    EXPECT_TRUE(testing::gradCheck(
        "logsumexp", [axis](const std::vector<Tensor>& t) { return logsumexp(t[0], axis); },
        [&](const auto& v) { return refLogsumexp(v[0], outer, n, inner); },
        {GradInput{s, randomValues(60, -5, 5, 11 + static_cast<std::uint32_t>(ax))}}))
        << "axis " << axis;
  }
  EXPECT_THROW(logsumexp(Tensor::zeros({2, 3}), 2), Error);
}

TEST(Logsumexp, AllMinusInfSliceGivesMinusInfAndZeroGradient) {
  const float ninf = -std::numeric_limits<float>::infinity();
  const Tensor x = Tensor::fromHost({ninf, ninf, 0.0f, 1.0f}, {2, 2}, true);
  const Tensor y = logsumexp(x, 1);
  const auto v = y.toHost();
  EXPECT_EQ(v[0], ninf);
  EXPECT_NEAR(v[1], std::log(1.0 + std::exp(1.0)), 1e-6);
  y.backward(Tensor::full({2}, 1.0f));
  const auto g = x.grad().toHost();
  EXPECT_EQ(g[0], 0.0f);
  EXPECT_EQ(g[1], 0.0f);
}

TEST(LogsumexpReference, MatchesPyTorch) {
  for (int axis : {1, 2}) {
    const std::string p = "logsumexp_axis" + std::to_string(axis);
    const Tensor x = fixtureTensor(p + ".x", true);
    const Tensor y = logsumexp(x, axis);
    EXPECT_EQ(y.shape(), testing::fixtureShape(attn_test::kFix, p + ".out"));
    EXPECT_TRUE(closeReport(y, fixture(p + ".out"), 1e-5, 1e-6, p + " forward"));
    y.backward(fixtureTensor(p + ".g"));
    EXPECT_TRUE(closeReport(x.grad(), fixture(p + ".grad_x"), 1e-5, 1e-6, p + " grad"));
  }
}

std::vector<double> refStd(const std::vector<double>& x) {
  double m = 0, s = 0;
  for (double v : x) m += v;
  m /= static_cast<double>(x.size());
  for (double v : x) s += (v - m) * (v - m);
  return {std::sqrt(s / static_cast<double>(x.size() - 1))};
}

TEST(Stats, StdGradCheck) {
  for (std::int64_t n : {2, 7, 300, 1031}) {
    EXPECT_TRUE(testing::gradCheck(
        "stddev", [](const std::vector<Tensor>& t) { return stddev(t[0]); },
        [](const auto& v) { return refStd(v[0]); },
        {GradInput{{n},
                   randomValues(static_cast<std::size_t>(n), -2, 5, 12 + static_cast<std::uint32_t>(n))}}))
        << "n = " << n;
  }
  EXPECT_THROW(stddev(Tensor::zeros({1})), Error);
  const Tensor c = Tensor::full({5}, 3.0f, true);
  const Tensor s = stddev(c);
  EXPECT_EQ(s.item(), 0.0f);
  s.backward();
  for (float g : c.grad().toHost()) EXPECT_EQ(g, 0.0f) << "constant input: zero gradient, not NaN";
}

TEST(Stats, MaskedMeanGradCheckAndEmptyMask) {
  const auto mv = randomValues(300, 0, 1, 13);
  std::vector<float> mask(mv.size());
  for (std::size_t i = 0; i < mv.size(); ++i) mask[i] = mv[i] < 0.35 ? 1.0f : 0.0f;
  EXPECT_TRUE(testing::gradCheck(
      "maskedMean",
      [&](const std::vector<Tensor>& t) {
        return maskedMean(t[0], Tensor::fromHost(mask, {3, 100}));
      },
      [&](const auto& v) {
        double s = 0, c = 0;
        for (std::size_t i = 0; i < mask.size(); ++i)
          if (mask[i] != 0) s += v[0][i], c += 1;
        return std::vector<double>{s / c};
      },
      {GradInput{{3, 100}, randomValues(300, -3, 3, 14)}}));
  const Tensor x = Tensor::fromHost({1, 2, 3}, {3}, true);
  const Tensor y = maskedMean(x, Tensor::zeros({3}));
  EXPECT_EQ(y.item(), 0.0f);
  y.backward();
  for (float g : x.grad().toHost()) EXPECT_EQ(g, 0.0f);
  EXPECT_THROW(maskedMean(x, Tensor::zeros({4})), Error);
}

TEST(StatsReference, MatchesPyTorch) {
  const Tensor x = fixtureTensor("std.x", true);
  const Tensor s = stddev(x);
  EXPECT_TRUE(closeReport(s, fixture("std.out"), 1e-5, 0, "std forward"));
  s.backward(Tensor::fromHost(fixture("std.g"), {}));
  EXPECT_TRUE(closeReport(x.grad(), fixture("std.grad_x"), 1e-4, 1e-7, "std grad"));
  const Tensor x2 = fixtureTensor("masked_mean.x", true);
  const Tensor m = maskedMean(x2, fixtureTensor("masked_mean.mask"));
  EXPECT_TRUE(closeReport(m, fixture("masked_mean.out"), 1e-5, 0, "masked mean forward"));
  m.backward(Tensor::fromHost(fixture("masked_mean.g"), {}));
  EXPECT_TRUE(closeReport(x2.grad(), fixture("masked_mean.grad_x"), 1e-6, 0, "masked mean grad"));
}

}  // namespace
}  // namespace endodepth
