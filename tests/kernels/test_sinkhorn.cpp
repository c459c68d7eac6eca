// Optimal transport with dustbins (10 log-domain Sinkhorn iterations) and the argmax-window disparity
// regression. Tolerances: forward 1e-5 relative + 1e-6 absolute against double; gradients 1e-3 relative
// (gradcheck.h); PyTorch (double references from gen_attention.py): transport plan 1e-5 relative + 1e-6
// absolute, its gradients 1e-4 relative + 1e-5 absolute; regression 1e-5 relative + 1e-6 absolute, gradients
// 1e-5. With logits of +-40 the plan is checked at 1e-4 relative against double (exp amplifies the fp32
// rounding of the logits).
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <string>

#include "runtime/autograd.h"
#include "runtime/context.h"
#include "runtime/ops.h"
#include "runtime/ops_regression.h"
#include "runtime/ops_sinkhorn.h"
#include "tests/kernels/attn_fixture.h"
#include "tests/support/compare.h"
#include "tests/support/gradcheck.h"
#include "tests/support/scoped_env.h"

namespace endodepth {
namespace {

using attn_test::closeReport;
using attn_test::fixture;
using attn_test::fixtureTensor;
using testing::GradInput;
using testing::randomValues;
using Vec = std::vector<double>;

// The official _optimal_transport in double.
Vec refOT(const Vec& a, double phi, int S, int W, int iters) {
  const int n = W + 1;
  Vec out(static_cast<std::size_t>(S) * n * n);
  auto lm = [&](int i) { return i < W ? std::log(1.0 / (2.0 * W)) : std::log(0.5); };
  for (int s = 0; s < S; ++s) {
    auto sim = [&](int i, int j) { return (i < W && j < W) ? a[(s * W + i) * W + j] : phi; };
    Vec u(n, 0.0), v(n, 0.0);
    for (int t = 0; t < iters; ++t) {
      for (int j = 0; j < n; ++j) {
        double m = -INFINITY, acc = 0;
        for (int i = 0; i < n; ++i) m = std::max(m, sim(i, j) + u[i]);
        for (int i = 0; i < n; ++i) acc += std::exp(sim(i, j) + u[i] - m);
        v[j] = lm(j) - (m + std::log(acc));
      }
      for (int i = 0; i < n; ++i) {
        double m = -INFINITY, acc = 0;
        for (int j = 0; j < n; ++j) m = std::max(m, sim(i, j) + v[j]);
        for (int j = 0; j < n; ++j) acc += std::exp(sim(i, j) + v[j] - m);
        u[i] = lm(i) - (m + std::log(acc));
      }
    }
    for (int i = 0; i < n; ++i)
      for (int j = 0; j < n; ++j)
        out[(s * n + i) * n + j] = std::exp(sim(i, j) + u[i] + v[j] + std::log(2.0 * W));
  }
  return out;
}

TEST(OptimalTransport, GradCheck) {
  // W = 20: one whole 16-column vector block of the "rows" variant plus a scalar tail.
  for (int W : {4, 9, 20}) {
    const int S = 2;
    EXPECT_TRUE(testing::gradCheck(
        "optimalTransport", [](const std::vector<Tensor>& t) { return optimalTransport(t[0], t[1], 10); },
        [&](const auto& v) { return refOT(v[0], v[1][0], S, W, 10); },
        {GradInput{{1, S, W, W}, randomValues(S * W * W, -2, 2, 41 + static_cast<std::uint32_t>(W))},
         GradInput{{}, {0.3}}}))
        << "W = " << W;
  }
}

TEST(OptimalTransport, GradCheckWithLargeLogits) {
  // Raw logits summed over 4 heads reach tens in a trained model: the log-domain iterations must stay
  // accurate.
  const int S = 2, W = 6;
  EXPECT_TRUE(testing::gradCheck(
      "optimalTransport (large logits)",
      [](const std::vector<Tensor>& t) { return optimalTransport(t[0], t[1], 10); },
      [&](const auto& v) { return refOT(v[0], v[1][0], S, W, 10); },
      {GradInput{{S, W, W}, randomValues(S * W * W, -40, 40, 44)}, GradInput{{}, {-1.5}}},
      testing::GradCheckOptions{.fwd_rtol = 1e-4, .fwd_atol = 1e-6}));
}

TEST(OptimalTransport, MarginalsAndMaskedEntries) {
  // Rows of the plan sum to 1 (pixels) / W (dustbin) after the final row update; masked entries are exactly
  // 0.
  const int W = 13;
  std::vector<float> a(W * W);
  const auto r = randomValues(W * W, -2, 2, 43);
  for (int i = 0; i < W; ++i)
    for (int j = 0; j < W; ++j)
      a[i * W + j] = j > i ? -std::numeric_limits<float>::infinity() : static_cast<float>(r[i * W + j]);
  const Tensor A = Tensor::fromHost(a, {W, W}, true);
  const Tensor phi = Tensor::fromHost({0.0f}, {1}, true);
  const Tensor P = optimalTransport(A, phi);
  EXPECT_EQ(P.shape(), (Shape{W + 1, W + 1}));
  const auto p = P.toHost();
  for (int i = 0; i <= W; ++i) {
    double s = 0;
    for (int j = 0; j <= W; ++j) s += p[i * (W + 1) + j];
    EXPECT_NEAR(s, i < W ? 1.0 : W, 1e-4 * (i < W ? 1 : W)) << "row " << i;
    for (int j = i + 1; j < W; ++j) EXPECT_EQ(p[i * (W + 1) + j], 0.0f);
  }
  P.backward(Tensor::full({W + 1, W + 1}, 1.0f));
  for (float g : A.grad().toHost()) EXPECT_TRUE(std::isfinite(g));
  EXPECT_THROW(optimalTransport(Tensor::zeros({3, 4}), phi), Error);
  EXPECT_THROW(optimalTransport(A, Tensor::zeros({2})), Error);
}

// The two variants (runtime/ops_sinkhorn.cpp) at STTR-light's width with masked entries, forward and backward:
// the same recursion, with sums and exponent arguments formed in different orders (vector partial sums). 1e-5 relative + 1e-7 absolute on the plan (entries
// up to ~1), 1e-4 relative + 1e-6 absolute on the gradients.
TEST(OptimalTransport, RowsAndGroupVariantsAgree) {
  const int S = 3, W = 128, n = W + 1;
  std::vector<float> a(static_cast<std::size_t>(S) * W * W);
  const auto r = randomValues(a.size(), -6, 6, 45);
  for (std::size_t k = 0; k < a.size(); ++k) {
    const int i = static_cast<int>(k / W % W), j = static_cast<int>(k % W);
    a[k] = j > i + 40 ? -std::numeric_limits<float>::infinity() : static_cast<float>(r[k]);
  }
  const auto g = randomValues(static_cast<std::size_t>(S) * n * n, -1, 1, 46);
  const Tensor G = Tensor::fromHost(std::vector<float>(g.begin(), g.end()), {S, n, n});
  std::vector<float> plan[2], grad[2], dphi[2];
  // Restored afterwards: SinkhornVariant.group runs this binary with ENDODEPTH_SINKHORN=group for the tests after.
  for (int v = 0; v < 2; ++v) {
    const testing::ScopedEnv scoped("ENDODEPTH_SINKHORN", v == 0 ? "rows" : "group");
    const Tensor A = Tensor::fromHost(a, {S, W, W}, true), phi = Tensor::fromHost({0.4f}, {1}, true);
    const Tensor P = optimalTransport(A, phi);
    P.backward(G);
    plan[v] = P.toHost();
    grad[v] = A.grad().toHost();
    dphi[v] = phi.grad().toHost();
  }
  EXPECT_TRUE(testing::allClose(plan[0], std::vector<double>(plan[1].begin(), plan[1].end()), 1e-5, 1e-7,
                                "plan rows vs group"));
  EXPECT_TRUE(testing::allClose(grad[0], std::vector<double>(grad[1].begin(), grad[1].end()), 1e-4, 1e-6,
                                "grad attn rows vs group"));
  EXPECT_TRUE(testing::allClose(dphi[0], std::vector<double>(dphi[1].begin(), dphi[1].end()), 1e-4, 1e-6,
                                "grad phi rows vs group"));
}

TEST(OptimalTransportReference, MatchesPyTorch) {
  for (const std::string p : {"ot_masked", "ot"}) {
    const Tensor a = fixtureTensor(p + ".attn", true), phi = fixtureTensor(p + ".phi", true);
    const Tensor y = optimalTransport(a, phi, 10);
    EXPECT_EQ(y.shape(), testing::fixtureShape(attn_test::kFix, p + ".out"));
    EXPECT_TRUE(closeReport(y, fixture(p + ".out"), 1e-5, 1e-6, p + " forward"));
    y.backward(fixtureTensor(p + ".g"));
    EXPECT_TRUE(closeReport(a.grad(), fixture(p + ".grad_attn"), 1e-4, 1e-5, p + " grad attn"));
    EXPECT_TRUE(closeReport(phi.grad(), fixture(p + ".grad_phi"), 1e-4, 1e-5, p + " grad phi"));
  }
}

// The official _compute_low_res_disp / _compute_low_res_occ in double; returns disp (x scale) then occ.
Vec refRegression(const Vec& p, const Vec* mask, int S, int W, double scale) {
  const int n = W + 1;
  Vec out(2 * static_cast<std::size_t>(S) * W);
  for (int s = 0; s < S; ++s)
    for (int i = 0; i < W; ++i) {
      const double* row = &p[(static_cast<std::size_t>(s) * n + i) * n];
      int a = 0;
      for (int j = 1; j < W; ++j)
        if (row[j] > row[a]) a = j;
      double w[3], pos[3], norm = 0;
      for (int k = 0; k < 3; ++k) {
        const int j = a - 1 + k;
        const bool in = j >= 0 && j < W;
        w[k] = in ? row[j] : 0.0;
        pos[k] = in ? std::max(i - j, 0) : 0.0;
        norm += w[k];
      }
      const bool replaced = mask ? (*mask)[s * W + i] != 0 : norm < 0.1;
      if (replaced) norm = 1.0;
      double d = 0;
      for (int k = 0; k < 3; ++k) d += w[k] / norm * pos[k];
      out[s * W + i] = d * scale;
      out[S * W + s * W + i] = 1.0 - norm;
    }
  return out;
}

TEST(DisparityRegression, GradCheckWithAndWithoutMask) {
  const int S = 3, W = 6, n = W + 1;
  auto plan = randomValues(S * n * n, 0.0, 1.0, 51);
  for (auto& v : plan) v = v * v * v;
  for (int j = 0; j < n; ++j) plan[(1 * n + 2) * n + j] *= 0.02;  // a low-mass row: norm < 0.1 (replaced)
  plan[0] = 2.0;                                                  // argmax at the left border
  plan[(2 * n + 4) * n + W - 1] = 2.0;                            // ... and at the right border
  std::vector<float> maskf(S * W);
  for (int i = 0; i < S * W; ++i) maskf[i] = (i % 4 == 1) ? 1.0f : 0.0f;
  const Vec maskd(maskf.begin(), maskf.end());
  for (bool with_mask : {false, true}) {
    // disparity
    EXPECT_TRUE(testing::gradCheck(
        "disparityRegression disparity",
        [&](const std::vector<Tensor>& t) {
          return disparityRegression(t[0], with_mask ? Tensor::fromHost(maskf, {S, W}) : Tensor(), 4.0f)
              .disparity;
        },
        [&](const auto& v) {
          Vec r = refRegression(v[0], with_mask ? &maskd : nullptr, S, W, 4.0);
          r.resize(S * W);
          return r;
        },
        {GradInput{{S, n, n}, plan}}))
        << "mask " << with_mask;
    EXPECT_TRUE(testing::gradCheck(
        "disparityRegression occlusion",
        [&](const std::vector<Tensor>& t) {
          return disparityRegression(t[0], with_mask ? Tensor::fromHost(maskf, {S, W}) : Tensor(), 4.0f)
              .occlusion;
        },
        [&](const auto& v) {
          Vec r = refRegression(v[0], with_mask ? &maskd : nullptr, S, W, 4.0);
          return Vec(r.begin() + S * W, r.end());
        },
        {GradInput{{S, n, n}, plan}}))
        << "mask " << with_mask;
  }
  EXPECT_THROW(disparityRegression(Tensor::zeros({2, 3, 4})), Error);
  EXPECT_THROW(disparityRegression(Tensor::zeros({2, 4, 4}), Tensor::zeros({2, 4})),
               Error);  // mask needs [2, 3]
}

TEST(DisparityRegressionReference, MatchesPyTorch) {
  for (const std::string p : {"disp", "disp_mask"}) {
    const Tensor plan = fixtureTensor(p + ".plan", true);
    const auto r = disparityRegression(plan, p == "disp" ? Tensor() : fixtureTensor(p + ".mask"), 4.0f);
    EXPECT_TRUE(closeReport(r.disparity, fixture(p + ".disp"), 1e-5, 1e-6, p + " disparity"));
    EXPECT_TRUE(closeReport(r.occlusion, fixture(p + ".occ"), 1e-5, 1e-6, p + " occlusion"));
    // both outputs carry a gradient: L = sum(g_disp * disp) + sum(g_occ * occ)
    const Tensor gd = fixtureTensor(p + ".g_disp"), go = fixtureTensor(p + ".g_occ");
    {
      GradSlot s = gradSlot(r.occlusion);
      axpbyInto(1.0f, go, 0.0f, s.grad);
    }
    r.disparity.backward(gd);
    EXPECT_TRUE(closeReport(plan.grad(), fixture(p + ".grad_plan"), 1e-5, 1e-5, p + " grad plan"));
  }
}

}  // namespace
}  // namespace endodepth
