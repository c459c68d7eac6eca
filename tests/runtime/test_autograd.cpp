// The autograd tape: recording, reverse traversal, accumulation, no-grad mode, determinism.
#include <gtest/gtest.h>

#include "runtime/autograd.h"
#include "runtime/context.h"
#include "runtime/error.h"
#include "runtime/ops.h"
#include "runtime/optim.h"
#include "tests/support/compare.h"
#include "tests/support/gradcheck.h"

namespace endodepth {
namespace {

using testing::allClose;
using testing::bitwiseEqual;

TEST(Autograd, RecordsOnlyWhenAnInputRequiresGrad) {
  clearTape();
  const Tensor a = Tensor::full({3}, 2.0f), b = Tensor::full({3}, 3.0f);
  const Tensor c = mul(a, b);
  EXPECT_EQ(tapeSize(), 0u);
  EXPECT_FALSE(c.requiresGrad());
  const Tensor x = Tensor::full({3}, 1.0f, true);
  const Tensor y = mul(x, b);
  EXPECT_EQ(tapeSize(), 1u);
  EXPECT_TRUE(y.requiresGrad());
  EXPECT_FALSE(y.isLeaf());
  {
    NoGradGuard guard;
    const Tensor z = mul(x, b);
    EXPECT_FALSE(z.requiresGrad());
    EXPECT_EQ(tapeSize(), 1u);
  }
  EXPECT_TRUE(gradEnabled());
  clearTape();
}

TEST(Autograd, ChainRuleWithSharedInputsAndDiamonds) {
  // f(x, w) = sum(relu(x * w) * x + x): x feeds three paths.
  const std::vector<float> xv{1.5f, -2.0f, 0.5f, 3.0f}, wv{2.0f, 1.0f, -1.0f, 0.25f};
  const Tensor x = Tensor::fromHost(xv, {4}, true), w = Tensor::fromHost(wv, {4}, true);
  const Tensor f = sum(add(mul(relu(mul(x, w)), x), x));
  f.backward();
  EXPECT_EQ(tapeSize(), 0u) << "backward consumes the tape";
  std::vector<float> gx(4), gw(4);
  for (int i = 0; i < 4; ++i) {
    const float u = xv[i] * wv[i];
    const bool on = u > 0;
    // d/dx [relu(x w) x + x] = relu'(u) w x + relu(u) + 1 ; d/dw = relu'(u) x x
    gx[i] = (on ? wv[i] * xv[i] : 0.0f) + (on ? u : 0.0f) + 1.0f;
    gw[i] = on ? xv[i] * xv[i] : 0.0f;
  }
  EXPECT_TRUE(allClose(x.grad(), gx, 1e-6, 1e-6, "dx"));
  EXPECT_TRUE(allClose(w.grad(), gw, 1e-6, 1e-6, "dw"));
}

TEST(Autograd, GradientsAccumulateUntilZeroed) {
  const Tensor x = Tensor::fromHost({1.0f, 2.0f}, {2}, true);
  sum(scale(x, 3.0f)).backward();
  sum(scale(x, 3.0f)).backward();
  EXPECT_TRUE(allClose(x.grad(), {6.0f, 6.0f}, 0, 0, "accumulated"));
  x.zeroGrad();
  EXPECT_FALSE(x.grad().defined());
  sum(x).backward();
  EXPECT_TRUE(allClose(x.grad(), {1.0f, 1.0f}, 0, 0, "after zeroGrad"));
}

TEST(Autograd, IntermediateGradientsAreFreedUnlessRetained) {
  const Tensor x = Tensor::fromHost({1.0f, -1.0f}, {2}, true);
  Tensor h = scale(x, 2.0f);
  Tensor k = scale(x, 2.0f);
  k.retainGrad();
  sum(add(relu(h), relu(k))).backward();
  EXPECT_FALSE(h.grad().defined());
  ASSERT_TRUE(k.grad().defined());
  EXPECT_TRUE(allClose(k.grad(), {1.0f, 0.0f}, 0, 0, "retained"));
  EXPECT_TRUE(allClose(x.grad(), {4.0f, 0.0f}, 0, 0, "dx"));
}

TEST(Autograd, ExplicitUpstreamGradientAndErrors) {
  const Tensor x = Tensor::fromHost({1.0f, 2.0f, 3.0f}, {3}, true);
  const Tensor y = scale(x, -2.0f);
  EXPECT_THROW(y.backward(), Error) << "a non-scalar needs an explicit gradient";
  EXPECT_THROW(y.backward(Tensor::zeros({2})), Error) << "gradient shape must match";
  y.backward(Tensor::fromHost({1.0f, 0.5f, -1.0f}, {3}));
  EXPECT_TRUE(allClose(x.grad(), {-2.0f, -1.0f, 2.0f}, 0, 0, "dx"));
  EXPECT_THROW(Tensor::zeros({1}).backward(), Error) << "nothing requires grad";
}

TEST(Autograd, UnrelatedBranchesGetNoGradient) {
  const Tensor x = Tensor::full({2}, 1.0f, true), z = Tensor::full({2}, 1.0f, true);
  const Tensor unused = scale(z, 5.0f);
  sum(x).backward();
  EXPECT_TRUE(x.grad().defined());
  EXPECT_FALSE(z.grad().defined());
}

TEST(Autograd, AGradientHandleSharesTheGradientButNotTheData) {
  const Tensor x = Tensor::fromHost({1.0f, 2.0f}, {2}, true);
  const Tensor h = x.gradHandle();
  EXPECT_FALSE(h.hasStorage());
  EXPECT_TRUE(x.hasStorage());
  EXPECT_EQ(h.shape(), x.shape());
  EXPECT_TRUE(h.requiresGrad());
  EXPECT_THROW(static_cast<void>(h.buffer()), Error) << "a handle has no data";
  GradSlot s = gradSlot(h);
  EXPECT_EQ(s.beta, 0.0f);
  s.grad.copyFromHost({5.0f, 6.0f});
  ASSERT_TRUE(x.grad().defined());
  EXPECT_TRUE(allClose(x.grad(), {5.0f, 6.0f}, 0, 0, "the gradient written through the handle"));
  EXPECT_EQ(gradSlot(x).beta, 1.0f) << "the second contribution accumulates, through either";
  x.zeroGrad();
  EXPECT_FALSE(h.grad().defined());
}

// The tape keeps no tensor's data that no backward function reads: an intermediate whose only consumer is add
// (whose backward needs no values) goes back to the pool once the caller drops it, and the gradient is still
// right.
TEST(Autograd, TheTapeFreesWhatNoBackwardReads) {
  clearTape();
  const auto in_use = [] { return Context::global().pool()->stats().bytes_in_use; };
  const std::int64_t n = 1 << 16;  // 256 KiB per tensor
  const Tensor x = Tensor::full({n}, 1.0f, true);
  const std::size_t before = in_use();
  Tensor y;
  {
    const Tensor t = scale(x, 2.0f);  // read by nobody's backward: scale's and add's read no values
    y = add(x, t);
    EXPECT_GE(in_use(), before + 2 * n * sizeof(float));
  }
  EXPECT_LT(in_use(), before + 2 * n * sizeof(float)) << "t is freed: only y is left";
  EXPECT_GE(in_use(), before + n * sizeof(float));
  sum(y).backward();
  const std::vector<float> g = x.grad().toHost();
  EXPECT_EQ(g.front(), 3.0f);
  EXPECT_EQ(g.back(), 3.0f);
}

// A few optimizer steps of a small network, returned as the bits of its weights.
std::vector<float> trainBits() {
  std::vector<double> xv = testing::randomValues(64 * 8, -1, 1, 7),
                      w1v = testing::randomValues(8 * 16, -0.5, 0.5, 8),
                      w2v = testing::randomValues(16 * 3, -0.5, 0.5, 9),
                      tv = testing::randomValues(64 * 3, -1, 1, 10);
  auto f = [](const std::vector<double>& v) { return std::vector<float>(v.begin(), v.end()); };
  const Tensor X = Tensor::fromHost(f(xv), {64, 8}), T = Tensor::fromHost(f(tv), {64, 3});
  Tensor W1 = Tensor::fromHost(f(w1v), {8, 16}, true), W2 = Tensor::fromHost(f(w2v), {16, 3}, true);
  AdamW opt({W1, W2}, AdamWOptions{.lr = 1e-2f});
  const Tensor negT = scale(T, -1.0f);
  for (int s = 0; s < 10; ++s) {
    const Tensor d = add(matmul(relu(matmul(X, W1)), W2), negT);
    opt.zeroGrad();
    mean(mul(d, d)).backward();
    opt.step(clipGradNorm(opt.params(), 0.1f));
  }
  std::vector<float> out = W1.toHost();
  const auto w2 = W2.toHost();
  out.insert(out.end(), w2.begin(), w2.end());
  return out;
}

TEST(Autograd, TrainingIsReproducibleBitForBit) {
  const auto a = trainBits();
  const auto b = trainBits();
  EXPECT_TRUE(bitwiseEqual(a, b, "weights after two identical runs"));
}

}  // namespace
}  // namespace endodepth
