// STTR's losses (rr, l1_raw, l1, occ_be) against finite differences of a double host implementation and against a
// PyTorch implementation (float64 on the same fp32 inputs; the gradients are PyTorch's autograd of it), the
// skipped-sample and empty cases, and the metrics.
// Tolerances: losses 1e-5 relative; gradients 1e-4 of the largest |gradient| per element (fp32 logs and
// divisions against float64); counts exact; metrics 1e-5 relative against a double host computation.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "loss/metrics.h"
#include "loss/sttr_loss.h"
#include "runtime/error.h"
#include "tests/support/compare.h"
#include "tests/support/fixtures.h"
#include "tests/support/gradcheck.h"

namespace endodepth {
namespace {

constexpr const char* kFix = "oploss.safetensors";

Tensor fx(const std::string& c, const std::string& name, bool grad = false) {
  return Tensor::fromHost(testing::fixtureValues(kFix, c + "." + name),
                          testing::fixtureShape(kFix, c + "." + name), grad);
}

TEST(SttrLossReference, MatchesPyTorch) {
  const char* names[5] = {"rr", "l1_raw", "l1", "occ_be", "total"};
  for (const std::string c : {"sttr_a", "sttr_b"}) {
    for (int k = 0; k < 5; ++k) {
      SttrLossInputs in{fx(c, "attn", true), fx(c, "disp_low", true), fx(c, "disp", true), fx(c, "occ", true),
                        fx(c, "gt"),         fx(c, "occ_l"),          fx(c, "occ_r")};
      SttrLossOptions o;
      o.max_disp = testing::fixtureValues(kFix, c + ".max_disp")[0];
      const SttrLosses l = sttrLosses(in, o);
      const Tensor* outs[5] = {&l.rr, &l.l1_raw, &l.l1, &l.occ_be, &l.total};
      for (int j = 0; j < 5; ++j) {
        EXPECT_TRUE(testing::allClose(*outs[j], testing::fixtureValues(kFix, c + "." + names[j]), 1e-5, 0,
                                      c + " " + names[j]));
      }
      if (k == 0) {
        EXPECT_TRUE(
            testing::allClose(l.counts, testing::fixtureValues(kFix, c + ".counts"), 0, 0, c + " counts"));
      }
      outs[k]->backward();
      const std::string gname = std::string(".grad_") + names[k] + ".";
      const std::pair<const char*, const Tensor*> leaves[4] = {
          {"attn", &in.attn}, {"disp_low", &in.disp_low}, {"disp", &in.disp}, {"occ", &in.occ}};
      for (const auto& [leaf, t] : leaves) {
        const auto ref = testing::fixtureValues(kFix, c + gname + leaf);
        double mx = 0;
        for (float v : ref) mx = std::max(mx, static_cast<double>(std::fabs(v)));
        ASSERT_TRUE(t->grad().defined()) << c << " " << names[k] << " " << leaf;
        EXPECT_TRUE(testing::allClose(t->grad().toHost(), ref, 1e-4, 1e-4 * mx + 1e-12,
                                      c + " d" + names[k] + "/d" + leaf));
      }
    }
  }
}

// Finite differences of a double-precision host implementation of the same four losses (the rules of
// loss/sttr_loss.h), one term at a time and all together with unequal weights. Shapes: N 2, H 9, W 10, s 4 (so
// h = 3, w = 3), with invalid GT pixels, left- and right-occluded pixels, and GT disparities that sample inside and
// outside the low-res row. Tolerance: the project's 1e-3 per element (gradcheck.h).
struct SttrCase {
  static constexpr int N = 2, H = 9, W = 10, s = 4, h = 3, w = 3;
  std::vector<double> gt, occl, occr;
  SttrCase() : gt(N * H * W), occl(N * H * W), occr(N * H * W) {
    const auto u = testing::randomValues(gt.size(), 0.2, 11.0, 41);
    for (std::size_t i = 0; i < gt.size(); ++i) {
      gt[i] = (i % 7 == 3) ? 0.0 : (i % 11 == 5 ? std::numeric_limits<double>::infinity() : u[i]);
      occl[i] = (i % 5 == 1) ? 1.0 : 0.0;
      occr[i] = (i % 6 == 2) ? 1.0 : 0.0;
    }
  }
};

std::vector<double> refSttr(const std::vector<std::vector<double>>& in, const SttrCase& c,
                            const double wts[4]) {
  const auto &attn = in[0], &dlow = in[1], &disp = in[2], &occ = in[3];
  constexpr int N = SttrCase::N, H = SttrCase::H, W = SttrCase::W, s = SttrCase::s, h = SttrCase::h,
                w = SttrCase::w, W1 = w + 1;
  double sum[4] = {0, 0, 0, 0}, cnt[4] = {0, 0, 0, 0};
  for (int b = 0; b < N; ++b) {
    for (int y = 0; y < H; ++y) {
      for (int x = 0; x < W; ++x) {
        const int i = (b * H + y) * W + x;
        const double g = c.gt[i];
        const bool valid = std::isfinite(g) && g > 0;
        const bool ol = c.occl[i] != 0, orr = c.occr[i] != 0;
        if (valid) {
          const double d = disp[i] - g;
          sum[2] += std::fabs(d) < 1 ? 0.5 * d * d : std::fabs(d) - 0.5;
          cnt[2] += 1;
          sum[3] += -std::log(1 - occ[i] + 1e-6);
          cnt[3] += 1;
        }
        if (ol) {
          sum[3] += -std::log(occ[i] + 1e-6);
          cnt[3] += 1;
        }
        if (y % s == 0 && x % s == 0) {
          const int li = y / s, lj = x / s;
          const double* row = attn.data() + ((b * h + li) * W1 + lj) * W1;
          if (valid) {
            const double t = (static_cast<double>(
                static_cast<float>((static_cast<float>(x) - static_cast<float>(g)) / static_cast<float>(s))));
            const int il = std::clamp(static_cast<int>(std::floor(t)), 0, w - 1);
            const int ir = std::clamp(static_cast<int>(std::ceil(t)), 0, w - 1);
            const double wr = t - il, wl = 1 - wr;
            sum[0] += -std::log(row[il] * wl + row[ir] * wr + 1e-6);
            cnt[0] += 1;
            const double d = dlow[(b * h + li) * w + lj] - g;
            sum[1] += std::fabs(d) < 1 ? 0.5 * d * d : std::fabs(d) - 0.5;
            cnt[1] += 1;
          }
          if (ol) {
            sum[0] += -std::log(row[w] + 1e-6);
            cnt[0] += 1;
          }
          if (orr) {
            sum[0] += -std::log(attn[((b * h + li) * W1 + w) * W1 + lj] + 1e-6);
            cnt[0] += 1;
          }
        }
      }
    }
  }
  double total = 0;
  for (int k = 0; k < 4; ++k) total += wts[k] * (cnt[k] > 0 ? sum[k] / cnt[k] : 0.0);
  return {total};
}

TEST(SttrLoss, GradCheckEveryTermAgainstDoubleFiniteDifferences) {
  const SttrCase c;
  constexpr int N = SttrCase::N, H = SttrCase::H, W = SttrCase::W, h = SttrCase::h, w = SttrCase::w;
  auto f = [](const std::vector<double>& v) { return std::vector<float>(v.begin(), v.end()); };
  const Tensor gt = Tensor::fromHost(f(c.gt), {N, H, W});
  const Tensor ol = Tensor::fromHost(f(c.occl), {N, H, W});
  const Tensor orr = Tensor::fromHost(f(c.occr), {N, H, W});
  const double all[4] = {1.0, 0.7, 1.3, 0.9};
  for (int term = -1; term < 4; ++term) {
    double wts[4];
    for (int k = 0; k < 4; ++k) wts[k] = term < 0 ? all[k] : (k == term ? 1.0 : 0.0);
    SttrLossOptions o;
    o.w_rr = static_cast<float>(wts[0]);
    o.w_l1_raw = static_cast<float>(wts[1]);
    o.w_l1 = static_cast<float>(wts[2]);
    o.w_occ_be = static_cast<float>(wts[3]);
    EXPECT_TRUE(testing::gradCheck(
        "sttrLosses",
        [&](const std::vector<Tensor>& t) {
          return sttrLosses(SttrLossInputs{t[0], t[1], t[2], t[3], gt, ol, orr}, o).total;
        },
        [&](const auto& in) { return refSttr(in, c, wts); },
        {testing::GradInput{{N, h, w + 1, w + 1},
                            testing::randomValues(N * h * (w + 1) * (w + 1), 0.05, 1.0, 42)},
         testing::GradInput{{N, h, w}, testing::randomValues(N * h * w, 0.0, 12.0, 43)},
         testing::GradInput{{N, H, W}, testing::randomValues(N * H * W, 0.0, 12.0, 44)},
         testing::GradInput{{N, H, W}, testing::randomValues(N * H * W, 0.05, 0.95, 45)}},
        testing::GradCheckOptions{.fwd_rtol = 1e-5, .fwd_atol = 1e-6}))
        << "term " << term;
  }
}

TEST(SttrLoss, AllInvalidBatchGivesZerosNotNaN) {
  const int N = 2, H = 8, W = 9, h = 2, w = 3;
  SttrLossInputs in{Tensor::full({N, h, w + 1, w + 1}, 0.25f, true),
                    Tensor::full({N, h, w}, 3.0f, true),
                    Tensor::full({N, H, W}, 3.0f, true),
                    Tensor::full({N, H, W}, 0.5f, true),
                    Tensor::full({N, H, W}, 0.0f),
                    Tensor::full({N, H, W}, 1.0f),
                    Tensor::full({N, H, W}, 1.0f)};
  const SttrLosses l = sttrLosses(in);
  for (const Tensor* t : {&l.rr, &l.l1_raw, &l.l1, &l.occ_be, &l.total}) EXPECT_EQ(t->item(), 0.0f);
  l.total.backward();
  for (const Tensor* t : {&in.attn, &in.disp_low, &in.disp, &in.occ})
    for (float v : t->grad().toHost()) ASSERT_EQ(v, 0.0f);
}

TEST(SttrLoss, ShapesAreChecked) {
  SttrLossInputs in{Tensor::zeros({1, 2, 4, 4}),
                    Tensor::zeros({1, 2, 3}),
                    Tensor::zeros({1, 8, 9}),
                    Tensor::zeros({1, 8, 9}),
                    Tensor::zeros({1, 8, 9}),
                    {},
                    {}};
  try {
    sttrLosses(in);  // w = ceil(9 / 4) = 3 -> attn [1, 2, 4, 4]: fine
  } catch (const Error& e) {
    FAIL() << e.what();
  }
  in.attn = Tensor::zeros({1, 2, 5, 5});
  try {
    sttrLosses(in);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("attn must be [1,2,4,4]"), std::string::npos) << e.what();
  }
}

TEST(Metrics, DepthMaeRmseWithCap) {
  const auto p = testing::randomValues(257, 20, 320, 1), g = testing::randomValues(257, 20, 320, 2);
  std::vector<float> pf(p.begin(), p.end()), gf(g.begin(), g.end());
  gf[3] = 0.0f;
  gf[4] = std::numeric_limits<float>::quiet_NaN();
  pf[5] = std::numeric_limits<float>::infinity();
  for (float cap : {0.0f, 150.0f}) {
    double sa = 0, sq = 0;
    std::int64_t n = 0;
    for (std::size_t i = 0; i < pf.size(); ++i) {
      if (!(std::isfinite(gf[i]) && gf[i] > 0) || (cap > 0 && gf[i] > cap) || i == 5) continue;
      const double e = static_cast<double>(pf[i]) - gf[i];
      sa += std::fabs(e);
      sq += e * e;
      ++n;
    }
    const DepthMetrics m = depthMetrics(Tensor::fromHost(pf, {257}), Tensor::fromHost(gf, {257}), cap);
    EXPECT_EQ(m.count, n);
    EXPECT_EQ(m.invalid_predictions, (cap == 0.0f || gf[5] <= cap) ? 1 : 0);
    EXPECT_NEAR(m.mae(), sa / n, 1e-5 * sa / n);
    EXPECT_NEAR(m.rmse(), std::sqrt(sq / n), 1e-5 * std::sqrt(sq / n));
    DepthMetrics both = m;
    both.merge(m);
    EXPECT_NEAR(both.mae(), m.mae(), 1e-12);
  }
  const DepthMetrics empty = depthMetrics(Tensor::zeros({4}), Tensor::zeros({4}));
  EXPECT_EQ(empty.count, 0);
  EXPECT_EQ(empty.mae(), 0.0);
  EXPECT_EQ(empty.rmse(), 0.0);
}

TEST(Metrics, DisparityEpeBadPixelsAndOcclusionIoU) {
  const int n = 300;
  const auto p = testing::randomValues(n, 0, 40, 3), g = testing::randomValues(n, -2, 40, 4);
  const auto op = testing::randomValues(n, 0, 1, 5), om = testing::randomValues(n, 0, 1, 6);
  std::vector<float> pf(p.begin(), p.end()), gf(g.begin(), g.end()), opf(op.begin(), op.end()), omf(n);
  for (int i = 0; i < n; ++i) omf[i] = om[i] < 0.2 ? 1.0f : 0.0f;
  double sa = 0;
  std::int64_t cnt = 0, bad = 0, io = 0, uo = 0, in = 0, un = 0;
  for (int i = 0; i < n; ++i) {
    const bool occ = omf[i] != 0, valid = gf[i] > 0 && gf[i] < 35.0f && !occ, pm = opf[i] > 0.5f;
    if (valid) {
      const double e = std::fabs(static_cast<double>(pf[i]) - gf[i]);
      sa += e;
      ++cnt;
      bad += e > 3.0;
    }
    io += pm && occ;
    uo += (pm && valid) || occ;
    in += !pm && valid;
    un += (!pm && occ) || valid;
  }
  const DisparityMetrics m = disparityMetrics(Tensor::fromHost(pf, {n}), Tensor::fromHost(gf, {n}),
                                              Tensor::fromHost(opf, {n}), Tensor::fromHost(omf, {n}), 35.0f);
  EXPECT_EQ(m.count, cnt);
  EXPECT_EQ(m.bad_pixels, bad);
  EXPECT_NEAR(m.epe(), sa / cnt, 1e-5 * sa / cnt);
  EXPECT_NEAR(m.iou(), static_cast<double>(io + in) / static_cast<double>(uo + un), 1e-12);
  EXPECT_THROW(disparityMetrics(Tensor::zeros({3}), Tensor::zeros({4})), Error);
}

}  // namespace
}  // namespace endodepth
