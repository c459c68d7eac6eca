// The specularity losses (loss/bce.h): binary cross-entropy on probabilities (plain, weighted, mean) and
// the L1 terms. Gradient checks against double references (gradcheck.h: 1e-3 relative per element) and PyTorch
// references (tests/reference/gen_specular.py -> data/specular.safetensors, float64 expected values):
// |a - e| <= 1e-5 |e| + 1e-6 max|e|.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "loss/bce.h"
#include "runtime/error.h"
#include "tests/support/compare.h"
#include "tests/support/fixtures.h"
#include "tests/support/gradcheck.h"

namespace endodepth {
namespace {

using testing::GradInput;
using testing::randomValues;

constexpr const char* kFixture = "specular.safetensors";

double bceRef(double p, double t) {
  return -(t * std::max(std::log(p), -100.0) + (1 - t) * std::max(std::log(1 - p), -100.0));
}

std::vector<double> targets(std::size_t n, std::uint32_t seed) {
  auto v = randomValues(n, 0, 1, seed);
  for (std::size_t i = 0; i < n; ++i)
    v[i] = i % 7 == 3 ? 0.3 : (v[i] > 0.6 ? 1.0 : 0.0);  // some soft targets
  return v;
}

TEST(SpecularOps, BceGradCheck) {
  const Shape s{3, 1, 5, 7};
  EXPECT_TRUE(testing::gradCheck(
      "binaryCrossEntropyElementwise",
      [](const std::vector<Tensor>& t) { return binaryCrossEntropyElementwise(t[0], t[1]); },
      [](const auto& in) {
        std::vector<double> y(in[0].size());
        for (std::size_t i = 0; i < y.size(); ++i) y[i] = bceRef(in[0][i], in[1][i]);
        return y;
      },
      {GradInput{s, randomValues(105, 0.05, 0.95, 61)}, GradInput{s, targets(105, 62), false}}));
}

TEST(SpecularOps, WeightedBceMeanGradCheck) {
  const Shape s{2, 1, 6, 5};
  EXPECT_TRUE(testing::gradCheck(
      "binaryCrossEntropy(weighted)",
      [](const std::vector<Tensor>& t) { return binaryCrossEntropy(t[0], t[1], t[2]); },
      [](const auto& in) {
        double acc = 0;
        for (std::size_t i = 0; i < in[0].size(); ++i) acc += in[2][i] * bceRef(in[0][i], in[1][i]);
        return std::vector<double>{acc / static_cast<double>(in[0].size())};
      },
      {GradInput{s, randomValues(60, 0.05, 0.95, 63)}, GradInput{s, targets(60, 64), false},
       GradInput{s, randomValues(60, 0.5, 4, 65), false}}));
}

TEST(SpecularOps, AbsDiffAndL1GradCheck) {
  const Shape s{2, 3, 4, 9};
  EXPECT_TRUE(testing::gradCheck(
      "absDiff", [](const std::vector<Tensor>& t) { return absDiff(t[0], t[1]); },
      [](const auto& in) {
        std::vector<double> y(in[0].size());
        for (std::size_t i = 0; i < y.size(); ++i) y[i] = std::fabs(in[0][i] - in[1][i]);
        return y;
      },
      {GradInput{s, randomValues(216, -2, 2, 66)}, GradInput{s, randomValues(216, -2, 2, 67)}}));
  EXPECT_TRUE(testing::gradCheck(
      "l1Loss", [](const std::vector<Tensor>& t) { return l1Loss(t[0], t[1]); },
      [](const auto& in) {
        double acc = 0;
        for (std::size_t i = 0; i < in[0].size(); ++i) acc += std::fabs(in[0][i] - in[1][i]);
        return std::vector<double>{acc / static_cast<double>(in[0].size())};
      },
      {GradInput{s, randomValues(216, -2, 2, 68)}, GradInput{s, randomValues(216, -2, 2, 69)}}));
}

TEST(SpecularOps, RejectsBadOperands) {
  const Tensor p = Tensor::full({2, 3}, 0.5f, true), t = Tensor::zeros({2, 3}), u = Tensor::zeros({3, 2});
  EXPECT_THROW(binaryCrossEntropy(p, u), Error);
  EXPECT_THROW(binaryCrossEntropy(p, t, u), Error);
  EXPECT_THROW(binaryCrossEntropy(p, Tensor::zeros({2, 3}, true)), Error);
  EXPECT_THROW(l1Loss(p, u), Error);
  EXPECT_THROW(absDiff(Tensor(), t), Error);
}

Tensor input(const std::string& prefix, const std::string& name, bool grad) {
  const std::string key = prefix + "." + name;
  return Tensor::fromHost(testing::fixtureValues(kFixture, key), testing::fixtureShape(kFixture, key), grad);
}

double maxAbs(const std::vector<float>& v) {
  double m = 1e-30;
  for (float x : v) m = std::max(m, static_cast<double>(std::fabs(x)));
  return m;
}

// Runs op on the fixture's inputs, backpropagates its g, compares out and the listed gradients.
void checkPyTorch(const std::string& prefix, const std::vector<std::string>& names,
                  const std::vector<std::string>& grads,
                  const std::function<Tensor(const std::vector<Tensor>&)>& op) {
  std::vector<Tensor> in;
  for (const auto& n : names)
    in.push_back(input(prefix, n, std::find(grads.begin(), grads.end(), n) != grads.end()));
  const Tensor y = op(in);
  const auto e = testing::fixtureValues(kFixture, prefix + ".out");
  const auto got = y.toHost();
  EXPECT_TRUE(testing::allClose(got, e, 1e-5, 1e-6 * maxAbs(e), prefix + " forward"));
  double worst = testing::maxRelativeError(got, testing::toDouble(e));
  y.backward(Tensor::fromHost(testing::fixtureValues(kFixture, prefix + ".g"), y.shape()));
  for (std::size_t i = 0; i < names.size(); ++i) {
    if (!in[i].requiresGrad()) continue;
    const auto ge = testing::fixtureValues(kFixture, prefix + ".grad_" + names[i]);
    ASSERT_TRUE(in[i].grad().defined()) << prefix << " " << names[i];
    const auto ga = in[i].grad().toHost();
    EXPECT_TRUE(testing::allClose(ga, ge, 1e-5, 1e-6 * maxAbs(ge), prefix + " grad " + names[i]));
    worst = std::max(worst, testing::maxRelativeError(ga, testing::toDouble(ge)));
  }
  std::printf("[pytorch] %-14s max error / max|ref| over output and gradients: %.2e\n", prefix.c_str(),
              worst);
}

TEST(SpecularOpsReference, MatchesPyTorch) {
  checkPyTorch("bce", {"p", "t"}, {"p"},
               [](const auto& t) { return binaryCrossEntropyElementwise(t[0], t[1]); });
  checkPyTorch("bce_weighted", {"p", "t", "w"}, {"p"},
               [](const auto& t) { return binaryCrossEntropyElementwise(t[0], t[1], t[2]); });
  checkPyTorch("bce_mean", {"p", "t", "w"}, {"p"},
               [](const auto& t) { return binaryCrossEntropy(t[0], t[1], t[2]); });
  checkPyTorch("abs_diff", {"a", "b"}, {"a", "b"}, [](const auto& t) { return absDiff(t[0], t[1]); });
  checkPyTorch("l1", {"a", "b"}, {"a", "b"}, [](const auto& t) { return l1Loss(t[0], t[1]); });
  // Saturated probabilities stay finite (logs clamped at -100, as PyTorch).
  const Tensor y =
      binaryCrossEntropyElementwise(input("bce_saturated", "p", false), input("bce_saturated", "t", false));
  const auto e = testing::fixtureValues(kFixture, "bce_saturated.out");
  EXPECT_TRUE(testing::allClose(y.toHost(), e, 1e-5, 1e-5, "bce saturated"));
}

}  // namespace
}  // namespace endodepth
