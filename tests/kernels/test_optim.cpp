// AdamW and gradient-norm clipping against torch.optim.AdamW and torch.nn.utils.clip_grad_norm_ over several
// steps. An optimizer step has no backward pass; it is checked against PyTorch step by step and against a
// double-precision host implementation. Tolerance: 1e-6 relative + 1e-7 absolute per step (single fp32
// roundings differ).
#include <gtest/gtest.h>

#include <cmath>

#include "runtime/error.h"
#include "runtime/ops.h"
#include "runtime/optim.h"
#include "tests/support/compare.h"
#include "tests/support/fixtures.h"

namespace endodepth {
namespace {

using testing::allClose;

constexpr const char* kFix = "basic.safetensors";

Tensor param(const std::string& name) {
  return Tensor::fromHost(testing::fixtureValues(kFix, name), testing::fixtureShape(kFix, name), true);
}

void setGrad(Tensor& p, const std::string& name) {
  // The gradient is set by a backward of sum(p * g): d/dp = g.
  p.zeroGrad();
  const Tensor g = Tensor::fromHost(testing::fixtureValues(kFix, name), p.shape());
  sum(mul(p, g)).backward();
}

TEST(AdamW, MatchesTorchOverSixSteps) {
  Tensor p0 = param("adamw.p0"), p1 = param("adamw.p1");
  AdamW opt({p0, p1},
            AdamWOptions{.lr = 1e-2f, .beta1 = 0.9f, .beta2 = 0.999f, .eps = 1e-8f, .weight_decay = 0.1f});
  for (int s = 0; s < 6; ++s) {
    const std::string k = "adamw.step" + std::to_string(s);
    setGrad(p0, k + ".g0");
    setGrad(p1, k + ".g1");
    opt.step();
    EXPECT_TRUE(allClose(p0, testing::fixtureValues(kFix, k + ".p0"), 1e-6, 1e-7, k + " p0"));
    EXPECT_TRUE(allClose(p1, testing::fixtureValues(kFix, k + ".p1"), 1e-6, 1e-7, k + " p1"));
  }
  EXPECT_EQ(opt.state()[0].step, 6);
}

TEST(AdamW, ClippingThenStepMatchesTorch) {
  Tensor p0 = param("adamw.p0"), p1 = param("adamw.p1");
  AdamW opt({p0, p1}, AdamWOptions{.lr = 1e-3f, .weight_decay = 1e-4f});
  for (int s = 0; s < 3; ++s) {
    const std::string k = "clip.step" + std::to_string(s);
    setGrad(p0, k + ".g0");
    setGrad(p1, k + ".g1");
    Tensor norm;
    const Tensor coef = clipGradNorm(opt.params(), 0.1f, &norm);
    EXPECT_TRUE(allClose(norm, testing::fixtureValues(kFix, k + ".norm"), 1e-6, 0, k + " norm"));
    opt.step(coef);
    EXPECT_TRUE(allClose(p0, testing::fixtureValues(kFix, k + ".p0"), 1e-6, 1e-7, k + " p0"));
    EXPECT_TRUE(allClose(p1, testing::fixtureValues(kFix, k + ".p1"), 1e-6, 1e-7, k + " p1"));
  }
}

TEST(AdamW, MatchesDoubleHostImplementation) {
  const std::vector<float> p_init{0.5f, -1.25f, 2.0f, 0.0f, 3.0f};
  Tensor p = Tensor::fromHost(p_init, {5}, true);
  const AdamWOptions o{.lr = 0.05f, .beta1 = 0.8f, .beta2 = 0.95f, .eps = 1e-6f, .weight_decay = 0.3f};
  AdamW opt({p}, o);
  std::vector<double> ref(p_init.begin(), p_init.end()), m(5, 0.0), v(5, 0.0);
  for (int t = 1; t <= 8; ++t) {
    std::vector<float> g(5);
    for (int i = 0; i < 5; ++i) g[i] = std::sin(static_cast<float>(t * 5 + i)) * (i + 1);
    p.zeroGrad();
    sum(mul(p, Tensor::fromHost(g, {5}))).backward();
    opt.step();
    for (int i = 0; i < 5; ++i) {
      ref[i] *= 1.0 - o.lr * static_cast<double>(o.weight_decay);
      m[i] = o.beta1 * m[i] + (1 - static_cast<double>(o.beta1)) * g[i];
      v[i] = o.beta2 * v[i] + (1 - static_cast<double>(o.beta2)) * g[i] * g[i];
      const double bc1 = 1 - std::pow(static_cast<double>(o.beta1), t);
      const double bc2 = 1 - std::pow(static_cast<double>(o.beta2), t);
      ref[i] -= o.lr / bc1 * m[i] / (std::sqrt(v[i]) / std::sqrt(bc2) + o.eps);
    }
    EXPECT_TRUE(allClose(p.toHost(), ref, 1e-5, 1e-6, "step " + std::to_string(t)));
  }
}

TEST(AdamW, ParametersWithoutGradientAreUntouched) {
  Tensor a = Tensor::full({3}, 1.0f, true), b = Tensor::full({3}, 2.0f, true);
  AdamW opt({a, b}, AdamWOptions{.lr = 0.1f});
  sum(a).backward();
  opt.step();
  EXPECT_TRUE(allClose(b, {2.0f, 2.0f, 2.0f}, 0, 0, "b has no grad"));
  EXPECT_EQ(opt.state()[1].step, 0);
  EXPECT_EQ(opt.state()[0].step, 1);
  EXPECT_LT(a.toHost()[0], 1.0f);
}

// Parameter groups: a parameter with factor f steps exactly as an optimizer with lr x f would step it (the
// factor multiplies the rate on the host, the kernel is the same); factor 0 leaves it (and its decay) untouched.
TEST(AdamW, LearningRateFactorsActAsParameterGroups) {
  Tensor a = param("adamw.p0"), b = param("adamw.p1"), c = param("adamw.p1"), ref = param("adamw.p0");
  const AdamWOptions o{.lr = 1e-2f, .weight_decay = 0.1f};
  AdamW opt({a, b, c}, o);
  opt.setLrScale({2.5f, 0.0f, 1.0f});
  AdamWOptions o2 = o;
  o2.lr = o.lr * 2.5f;
  AdamW opt_ref({ref}, o2);
  const std::vector<float> b0 = b.toHost();
  for (int s = 0; s < 3; ++s) {
    const std::string k = "adamw.step" + std::to_string(s);
    setGrad(a, k + ".g0");
    setGrad(ref, k + ".g0");
    setGrad(b, k + ".g1");
    setGrad(c, k + ".g1");
    opt.step();
    opt_ref.step();
  }
  EXPECT_EQ(a.toHost(), ref.toHost()) << "factor 2.5 = lr x 2.5, bit for bit";
  EXPECT_EQ(b.toHost(), b0) << "factor 0: unchanged";
  EXPECT_NE(c.toHost(), b0) << "factor 1: stepped";
  EXPECT_THROW(opt.setLrScale({1.0f}), Error);
  EXPECT_THROW(opt.setLrScale({1.0f, -1.0f, 1.0f}), Error);
  EXPECT_THROW(opt.setLrScale({1.0f, NAN, 1.0f}), Error);
}

TEST(AdamW, RejectsBadOptionsAndNonLeafParameters) {
  Tensor a = Tensor::full({3}, 1.0f, true);
  EXPECT_THROW(AdamW({a}, AdamWOptions{.lr = -1.0f}), Error);
  EXPECT_THROW(AdamW({a}, AdamWOptions{.beta1 = 1.0f}), Error);
  EXPECT_THROW(AdamW({a}, AdamWOptions{.eps = NAN}), Error);
  EXPECT_THROW(AdamW({scale(a, 2.0f)}, AdamWOptions{}), Error);
  EXPECT_THROW(clipGradNorm({a}, 0.0f), Error);
}

TEST(ClipGradNorm, LeavesSmallGradientsAlone) {
  Tensor a = Tensor::full({4}, 1.0f, true);
  sum(scale(a, 0.01f)).backward();  // norm 0.02
  Tensor norm;
  const Tensor coef = clipGradNorm({a}, 1.0f, &norm);
  EXPECT_FLOAT_EQ(norm.item(), 0.02f);
  EXPECT_FLOAT_EQ(coef.item(), 1.0f);
}

}  // namespace
}  // namespace endodepth
