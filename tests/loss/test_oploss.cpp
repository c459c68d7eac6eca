// The OP loss (docs/design.md, "Losses"): analytic surfaces, gradient checks of every term, PyTorch reference
// values, the empty-valid-set case, determinism. Tolerances: forward 1e-5 relative + 1e-6 absolute against
// the double host reference; gradients 1e-3 relative per element with the toolkit's scale-aware 1e-4 floor;
// against PyTorch (float64 on the same fp32 inputs): 1e-4 relative on every loss value and 1e-3 relative (max
// |error| / max |gradient|) on the gradient.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <utility>

#include "loss/oploss.h"
#include "runtime/autograd.h"
#include "runtime/error.h"
#include "runtime/ops.h"
#include "tests/loss/reference.h"
#include "tests/support/compare.h"
#include "tests/support/fixtures.h"
#include "tests/support/gradcheck.h"

namespace endodepth {
namespace {

using testing::GradInput;
constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();
constexpr const char* kFix = "oploss.safetensors";

// A smooth GT with holes and a prediction whose |pred - gt| stays away from 0 (the kink of |.|).
void makeCase(int B, int H, int W, std::uint32_t seed, std::vector<double>& pred, std::vector<double>& gt) {
  const auto noise = testing::randomValues(B * H * W, -1, 1, seed);
  const auto holes = testing::randomValues(B * H * W, 0, 1, seed + 1);
  pred.resize(B * H * W);
  gt.resize(B * H * W);
  for (int b = 0; b < B; ++b)
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x) {
        const int i = (b * H + y) * W + x;
        gt[i] = 70 + 9 * std::sin(0.31 * x + 0.2 * b) + 6 * std::cos(0.27 * y) + 0.4 * x;
        const double off = noise[i] >= 0 ? 0.2 + noise[i] : -0.2 + noise[i];
        pred[i] = gt[i] + 2.0 * std::sin(0.45 * x + 0.3 * y) + off;
        if (holes[i] < 0.05) gt[i] = std::numeric_limits<double>::quiet_NaN();
        if (holes[i] > 0.97) gt[i] = 0.0;
      }
}

const Intrinsics kK{19.0f, 21.5f, 14.2f, 10.6f};
const testing::ref::K kRK{19.0, 21.5, 14.2, 10.6};

// term: 0 op, 1 p2p, 2 n2n
void gradCheckTerm(int term, const OPLossOptions& o, int B, int H, int W, std::uint32_t seed) {
  std::vector<double> pred, gt;
  makeCase(B, H, W, seed, pred, gt);
  const Shape s{B, 1, H, W};
  EXPECT_TRUE(testing::gradCheck(
      "opLoss term " + std::to_string(term),
      [&](const std::vector<Tensor>& t) {
        const OPLoss l = opLoss(t[0], t[1], kK, o);
        return term == 0 ? l.op : term == 1 ? l.p2p : l.n2n;
      },
      [&](const auto& in) {
        const auto r = testing::ref::opLoss(in[0], in[1], B, H, W, kRK, o.alpha1, o.alpha2, o.beta);
        return std::vector<double>{term == 0 ? r.op : term == 1 ? r.p2p : r.n2n};
      },
      {GradInput{s, pred}, GradInput{s, gt, false}}));
}

TEST(OPLoss, GradCheckEveryTerm) {
  for (int term = 0; term < 3; ++term) gradCheckTerm(term, {}, 1, 23, 31, 10);
}

TEST(OPLoss, GradCheckSmoothnessTermAloneAndBatched) {
  gradCheckTerm(2, {0.0f, 1.0f, 3.0f}, 1, 13, 17, 20);  // beta large: the smoothness gradient dominates
  gradCheckTerm(0, {0.6f, 1.7f, 0.3f}, 2, 11, 14, 30);  // batch of two, other weights
}

// The fused kernel tiles an image into work-items of 12 columns x 64 rows computed on 16-lane vectors: a batch of
// two 70 x 41 images has partial strips and chunks, interior work-items (vector loads) and border ones. Term 0
// takes the backward's fast path (only op differentiated: g_op times the gradient written in the forward), terms 1
// and 2 the general one (the fused pass run again with the upstream weights). (Seed 60 puts a pixel 2e-5 from
// the kink of |pred - gt|, closer than the finite-difference step.)
TEST(OPLoss, GradCheckAcrossWorkItemBoundaries) {
  gradCheckTerm(0, {}, 2, 70, 41, 63);
  gradCheckTerm(1, {}, 1, 67, 26, 61);
  gradCheckTerm(2, {0.5f, 1.2f, 2.0f}, 1, 66, 37, 62);
}

// Images too small for any normal (or with a single row or column): only the p2p term.
TEST(OPLoss, GradCheckTinyImages) {
  for (const auto& [H, W] :
       {std::pair{1, 1}, std::pair{1, 7}, std::pair{6, 1}, std::pair{2, 2}, std::pair{3, 3}}) {
    gradCheckTerm(0, {}, 1, H, W, 70 + H * 10 + W);
  }
}

TEST(OPLoss, FrontoParallelPlaneAgainstItselfAndShifted) {
  const int H = 15, W = 21;
  const std::vector<float> plane(H * W, 64.0f);
  const Tensor gt = Tensor::fromHost(plane, {H, W});
  const OPLoss self = opLoss(gt, gt, kK);
  EXPECT_NEAR(self.n2n.item(), 0.0f, 1e-6f);
  EXPECT_EQ(self.p2p.item(), 0.0f);
  const OPLossStats st = opLossStats(self);
  EXPECT_EQ(st.valid_pixels, H * W);
  EXPECT_EQ(st.valid_normals, (H - 2) * (W - 2));
  EXPECT_EQ(st.pairs, (H - 2) * (W - 3) + (H - 3) * (W - 2));
  // A constant shift delta: p2p = delta * mean(|rx| + |ry| + 1); normals unchanged, so n2n stays 0.
  const float delta = 2.5f;
  std::vector<float> shifted(plane);
  for (auto& v : shifted) v += delta;
  const OPLoss l = opLoss(Tensor::fromHost(shifted, {H, W}), gt, kK);
  double s = 0;
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x)
      s += std::fabs((x - kRK.cx) / kRK.fx) + std::fabs((y - kRK.cy) / kRK.fy) + 1.0;
  EXPECT_NEAR(l.p2p.item(), delta * s / (H * W), 1e-5 * delta * s / (H * W));
  EXPECT_NEAR(l.n2n.item(), 0.0f, 1e-6f);
}

TEST(OPLoss, ShiftOfACurvedSurfaceGivesClosedFormP2P) {
  std::vector<double> pred, gt;
  makeCase(1, 19, 23, 40, pred, gt);
  std::vector<float> g(gt.begin(), gt.end()), p(g.size());
  const float delta = -1.75f;
  double s = 0;
  int n = 0;
  for (int i = 0; i < 19 * 23; ++i) {
    p[i] = std::isfinite(g[i]) ? g[i] + delta : 50.0f;
    if (!(std::isfinite(g[i]) && g[i] > 0)) continue;
    const int x = i % 23, y = i / 23;
    s += std::fabs((x - kRK.cx) / kRK.fx) + std::fabs((y - kRK.cy) / kRK.fy) + 1.0;
    ++n;
  }
  const OPLoss l = opLoss(Tensor::fromHost(p, {19, 23}), Tensor::fromHost(g, {19, 23}), kK);
  EXPECT_NEAR(l.p2p.item(), 1.75 * s / n, 1e-5 * 1.75 * s / n);
  EXPECT_EQ(opLossStats(l).valid_pixels, n);
}

TEST(OPLoss, EmptyValidSetGivesZeroLossAndZeroGradient) {
  const int H = 9, W = 10;
  for (float bad : {0.0f, -5.0f, kNaN, std::numeric_limits<float>::infinity()}) {
    const Tensor pred = Tensor::full({1, 1, H, W}, 40.0f, true);
    const Tensor gt = Tensor::full({1, 1, H, W}, bad);
    const OPLoss l = opLoss(pred, gt, kK);
    EXPECT_EQ(l.op.item(), 0.0f);
    EXPECT_EQ(l.p2p.item(), 0.0f);
    EXPECT_EQ(l.n2n.item(), 0.0f);
    l.op.backward();
    for (float v : pred.grad().toHost()) ASSERT_EQ(v, 0.0f) << "gt " << bad;
  }
  // Valid pixels but no normal-valid one (isolated valid pixels): n2n is 0, p2p is not.
  std::vector<float> g(H * W, 0.0f);
  for (int i = 0; i < H * W; i += 2) g[i] = 50.0f;
  const Tensor pred = Tensor::full({H, W}, 52.0f, true);
  const OPLoss l = opLoss(pred, Tensor::fromHost(g, {H, W}), kK);
  EXPECT_EQ(l.n2n.item(), 0.0f);
  EXPECT_GT(l.p2p.item(), 0.0f);
  l.n2n.backward();
  for (float v : pred.grad().toHost()) ASSERT_EQ(v, 0.0f);
}

TEST(OPLoss, DeterministicBitForBit) {
  std::vector<double> pred, gt;
  makeCase(1, 23, 31, 50, pred, gt);
  std::vector<float> first_grad;
  float first = 0;
  for (int run = 0; run < 2; ++run) {
    const Tensor p = Tensor::fromHost({pred.begin(), pred.end()}, {23, 31}, true);
    const OPLoss l = opLoss(p, Tensor::fromHost({gt.begin(), gt.end()}, {23, 31}), kK);
    l.op.backward();
    if (run == 0) {
      first = l.op.item();
      first_grad = p.grad().toHost();
    } else {
      EXPECT_EQ(l.op.item(), first);
      EXPECT_TRUE(testing::bitwiseEqual(p.grad().toHost(), first_grad));
    }
  }
}

TEST(OPLoss, BadInputsAreClearErrors) {
  const Tensor a = Tensor::zeros({4, 5}), b = Tensor::zeros({4, 6});
  try {
    opLoss(a, b, kK);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("differ in shape"), std::string::npos) << e.what();
  }
  EXPECT_THROW(opLoss(a, a, Intrinsics{-1.0f, 1.0f, 0.0f, 0.0f}), Error);
  EXPECT_THROW(opLoss(a, a, Intrinsics{1.0f, INFINITY, 0.0f, 0.0f}), Error);
}

double relErr(float a, float e) {
  return std::fabs(a - e) / std::max(std::fabs(e), 1e-30f);
}

TEST(OPLossReference, MatchesPyTorch) {
  double worst_loss = 0, worst_grad = 0;
  for (const std::string c : {"op_a", "op_b", "op_c"}) {
    const Shape s = testing::fixtureShape(kFix, c + ".pred");  // [B, H, W]
    const auto k = testing::fixtureValues(kFix, c + ".K");
    const auto opt = testing::fixtureValues(kFix, c + ".opts");
    const Intrinsics K{k[0], k[1], k[2], k[3]};
    const OPLossOptions o{opt[0], opt[1], opt[2]};
    const Tensor gt = Tensor::fromHost(testing::fixtureValues(kFix, c + ".gt"), s);
    for (const std::string term : {"op", "p2p", "n2n"}) {
      const Tensor pred = Tensor::fromHost(testing::fixtureValues(kFix, c + ".pred"), s, true);
      const OPLoss l = opLoss(pred, gt, K, o);
      const float expect = testing::fixtureValues(kFix, c + "." + term)[0];
      const Tensor& v = term == "op" ? l.op : term == "p2p" ? l.p2p : l.n2n;
      const double e = relErr(v.item(), expect);
      worst_loss = std::max(worst_loss, e);
      EXPECT_LT(e, 1e-4) << c << " " << term << ": " << v.item() << " vs " << expect;
      v.backward();
      const auto ref = testing::toDouble(testing::fixtureValues(kFix, c + ".grad_" + term));
      const double ge = testing::maxRelativeError(pred.grad().toHost(), ref);
      worst_grad = std::max(worst_grad, ge);
      EXPECT_LT(ge, 1e-3) << c << " gradient of " << term;
      if (term == "op") {
        const OPLossStats st = opLossStats(l);
        const auto cnt = testing::fixtureValues(kFix, c + ".counts");
        EXPECT_EQ(st.valid_pixels, static_cast<std::int64_t>(cnt[0]));
        EXPECT_EQ(st.valid_normals, static_cast<std::int64_t>(cnt[1]));
        EXPECT_EQ(st.pairs, static_cast<std::int64_t>(cnt[2]));
        EXPECT_LT(relErr(static_cast<float>(st.alignment), testing::fixtureValues(kFix, c + ".align")[0]),
                  1e-4);
        EXPECT_LT(relErr(static_cast<float>(st.smoothness), testing::fixtureValues(kFix, c + ".smooth")[0]),
                  1e-4);
      }
    }
  }
  std::printf("OP loss vs PyTorch: max relative error %.3g on the losses, %.3g on the gradients\n",
              worst_loss, worst_grad);
}

}  // namespace
}  // namespace endodepth
