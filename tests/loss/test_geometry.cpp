// Geometry ops: back-projection, Sobel gradients, normals, disparity <-> depth.
// Tolerances: forward 1e-5 relative + 1e-6 absolute against double; gradients 1e-3 relative with the
// toolkit's 1e-4 scale-aware floor (gradcheck.h); analytic surfaces: normals within 1e-5 (planes, exact up to
// fp32 rounding) and 2e-4 (sphere, Sobel's O(h^2) error at the chosen radius) of the geometric normal.
#include <gtest/gtest.h>

#include <cmath>

#include "loss/depth.h"
#include "loss/geometry.h"
#include "runtime/error.h"
#include "runtime/ops.h"
#include "tests/loss/reference.h"
#include "tests/support/compare.h"
#include "tests/support/gradcheck.h"

namespace endodepth {
namespace {

using testing::GradInput;
using testing::randomValues;

const Intrinsics kK{23.5f, 21.0f, 4.3f, 2.6f};
const testing::ref::K kRK{23.5, 21.0, 4.3, 2.6};

TEST(Backproject, GradCheck) {
  const int B = 2, H = 5, W = 7;
  EXPECT_TRUE(testing::gradCheck(
      "backproject", [](const std::vector<Tensor>& t) { return backproject(t[0], kK); },
      [&](const auto& in) { return testing::ref::backproject(in[0], B, H, W, kRK); },
      {GradInput{{B, 1, H, W}, randomValues(B * H * W, 20, 150, 1)}}));
}

TEST(Sobel, GradCheckBothOutputs) {
  const int B = 2, C = 3, H = 6, W = 9;
  const std::size_t n = B * C * H * W;
  const auto x = randomValues(n, -2, 2, 2);
  for (int which = 0; which < 3; ++which) {
    EXPECT_TRUE(testing::gradCheck(
        "sobel",
        [which](const std::vector<Tensor>& t) {
          const SobelGradients g = sobel(t[0]);
          return which == 0 ? g.gx : which == 1 ? g.gy : add(g.gx, scale(g.gy, 0.5f));
        },
        [&](const auto& in) {
          const auto g = testing::ref::sobel(in[0], B * C, H, W);
          std::vector<double> o(n);
          for (std::size_t i = 0; i < n; ++i)
            o[i] = which == 0 ? g[i] : which == 1 ? g[n + i] : g[i] + 0.5 * g[n + i];
          return o;
        },
        {GradInput{{B, C, H, W}, x}}))
        << "output " << which;
  }
}

TEST(Sobel, IsTheExactDerivativeOfALinearFunctionAndZeroOnTheBorder) {
  const int H = 5, W = 6;
  std::vector<float> v(H * W);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) v[y * W + x] = 3.0f * x - 2.0f * y + 1.0f;
  const SobelGradients g = sobel(Tensor::fromHost(v, {1, H, W}));
  const auto gx = g.gx.toHost(), gy = g.gy.toHost();
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const bool interior = x > 0 && y > 0 && x < W - 1 && y < H - 1;
      EXPECT_FLOAT_EQ(gx[y * W + x], interior ? 3.0f : 0.0f) << x << "," << y;
      EXPECT_FLOAT_EQ(gy[y * W + x], interior ? -2.0f : 0.0f) << x << "," << y;
    }
}

TEST(Normals, GradCheckBothInputs) {
  const Shape s{2, 3, 3, 4};
  const std::size_t n = 72, hw = 12;
  auto ref = [&](const auto& in) {
    std::vector<double> o(n);
    for (int b = 0; b < 2; ++b)
      for (std::size_t q = 0; q < hw; ++q) {
        testing::ref::V3 a, c;
        for (int k = 0; k < 3; ++k) {
          a[k] = in[0][(b * 3 + k) * hw + q];
          c[k] = in[1][(b * 3 + k) * hw + q];
        }
        const auto nn = testing::ref::normalise(testing::ref::cross(a, c));
        for (int k = 0; k < 3; ++k) o[(b * 3 + k) * hw + q] = nn[k];
      }
    return o;
  };
  EXPECT_TRUE(testing::gradCheck(
      "normals", [](const std::vector<Tensor>& t) { return normalsFromGradients(t[0], t[1]); }, ref,
      {GradInput{s, randomValues(n, -1, 1, 3)}, GradInput{s, randomValues(n, -1, 1, 4)}}));
  // only one input differentiable
  EXPECT_TRUE(testing::gradCheck(
      "normals (gy constant)", [](const std::vector<Tensor>& t) { return normalsFromGradients(t[0], t[1]); },
      ref, {GradInput{s, randomValues(n, -1, 1, 5)}, GradInput{s, randomValues(n, -1, 1, 6), false}}));
}

TEST(DepthNormals, GradCheckThroughTheChain) {
  const int H = 6, W = 7;
  std::vector<double> d(H * W);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x)
      d[y * W + x] = 60 + 4 * std::sin(0.7 * x) + 3 * std::cos(0.5 * y) + 0.3 * x * y;
  EXPECT_TRUE(testing::gradCheck(
      "depthNormals", [](const std::vector<Tensor>& t) { return depthNormals(t[0], kK); },
      [&](const auto& in) {
        const auto P = testing::ref::backproject(in[0], 1, H, W, kRK);
        const auto G = testing::ref::sobel(P, 3, H, W);
        const std::size_t hw = H * W;
        std::vector<double> o(3 * hw, 0.0);
        for (std::size_t q = 0; q < hw; ++q) {
          testing::ref::V3 a{G[q], G[hw + q], G[2 * hw + q]}, c{G[3 * hw + q], G[4 * hw + q], G[5 * hw + q]};
          const auto nn = testing::ref::normalise(testing::ref::cross(a, c));
          for (int k = 0; k < 3; ++k) o[k * hw + q] = nn[k];
        }
        return o;
      },
      {GradInput{{H, W}, d}}));
}

// Normals of an analytic depth map at interior pixels, as [H*W] vectors.
std::vector<std::array<float, 3>> normalsOf(const std::vector<float>& depth, int H, int W,
                                            const Intrinsics& K) {
  const auto n = depthNormals(Tensor::fromHost(depth, {H, W}), K).toHost();
  std::vector<std::array<float, 3>> o(H * W);
  for (int i = 0; i < H * W; ++i) o[i] = {n[i], n[H * W + i], n[2 * H * W + i]};
  return o;
}

TEST(DepthNormals, FrontoParallelPlaneGivesZAxis) {
  const int H = 9, W = 12;
  const Intrinsics K{30.0f, 28.0f, 5.5f, 4.0f};
  const auto n = normalsOf(std::vector<float>(H * W, 87.0f), H, W, K);
  for (int y = 1; y < H - 1; ++y)
    for (int x = 1; x < W - 1; ++x) {
      const auto& v = n[y * W + x];
      EXPECT_NEAR(v[0], 0.0f, 1e-5f);
      EXPECT_NEAR(v[1], 0.0f, 1e-5f);
      EXPECT_NEAR(std::fabs(v[2]), 1.0f, 1e-6f);
      EXPECT_GT(v[2], 0.0f) << "Gx x Gy of a fronto-parallel plane points along +z (away from the camera)";
    }
  EXPECT_EQ(n[0][2], 0.0f) << "border normals are 0";
}

TEST(DepthNormals, TiltedPlaneGivesItsNormal) {
  // Plane m . P = k with m = (0.3, -0.2, 1) / |.|: depth d(u) = k / (m . ray(u)).
  const int H = 11, W = 13;
  const Intrinsics K{25.0f, 27.0f, 6.2f, 5.1f};
  const double ml = std::sqrt(0.09 + 0.04 + 1.0), m[3] = {0.3 / ml, -0.2 / ml, 1.0 / ml};
  std::vector<float> d(H * W);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const double rx = (x - K.cx) / K.fx, ry = (y - K.cy) / K.fy;
      d[y * W + x] = static_cast<float>(80.0 / (m[0] * rx + m[1] * ry + m[2]));
    }
  const auto n = normalsOf(d, H, W, K);
  for (int y = 1; y < H - 1; ++y)
    for (int x = 1; x < W - 1; ++x) {
      const auto& v = n[y * W + x];
      const double c = v[0] * m[0] + v[1] * m[1] + v[2] * m[2];
      EXPECT_NEAR(std::fabs(c), 1.0, 1e-5) << x << "," << y;
    }
}

TEST(DepthNormals, SphereGivesRadialNormals) {
  // Sphere of radius R centred on the optical axis at depth Zc; front surface only.
  const int H = 31, W = 31;
  const Intrinsics K{200.0f, 200.0f, 15.0f, 15.0f};
  const double R = 40.0, Zc = 120.0;
  std::vector<float> d(H * W);
  std::vector<std::array<double, 3>> P(H * W);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const double r[3] = {(x - K.cx) / K.fx, (y - K.cy) / K.fy, 1.0};
      // |t r - C|^2 = R^2 with C = (0, 0, Zc): nearest root
      const double a = r[0] * r[0] + r[1] * r[1] + 1.0, b = -2.0 * Zc, c = Zc * Zc - R * R;
      const double disc = b * b - 4 * a * c;
      ASSERT_GT(disc, 0.0) << "the sphere must cover the image";
      const double t = (-b - std::sqrt(disc)) / (2 * a);
      d[y * W + x] = static_cast<float>(t);
      P[y * W + x] = {t * r[0], t * r[1], t * r[2]};
    }
  const auto n = normalsOf(d, H, W, K);
  double worst = 0.0;
  for (int y = 1; y < H - 1; ++y)
    for (int x = 1; x < W - 1; ++x) {
      const auto& p = P[y * W + x];
      const double g[3] = {p[0] / R, p[1] / R, (p[2] - Zc) / R};  // outward (towards the camera on the front)
      const auto& v = n[y * W + x];
      const double c = v[0] * g[0] + v[1] * g[1] + v[2] * g[2];
      EXPECT_LT(c, 0.0)
          << "Gx x Gy points away from the camera, against the outward normal of the front surface";
      worst = std::max(worst, 1.0 - std::fabs(c));
    }
  EXPECT_LT(worst, 2e-4) << "largest 1 - |cos| between computed and geometric normals";
}

TEST(DispDepth, ConversionsAndGradients) {
  const StereoRig rig{1035.0f, 4.14f, 0.0f, 1e-2f};
  const double fB = 1035.0 * 4.14;
  EXPECT_TRUE(testing::gradCheck(
      "dispToDepth", [&](const std::vector<Tensor>& t) { return dispToDepth(t[0], rig); },
      [&](const auto& in) {
        std::vector<double> o(in[0].size());
        for (std::size_t i = 0; i < o.size(); ++i) o[i] = fB / std::max(in[0][i], 1e-2);
        return o;
      },
      {GradInput{{3, 7}, randomValues(21, 5, 90, 7)}}));
  const StereoRig mb{3997.684f, 193.001f, 131.111f, 1e-2f};  // Middlebury 2014 calib.txt (Adirondack)
  const double fBm = 3997.684 * 193.001;
  EXPECT_TRUE(testing::gradCheck(
      "depthToDisp", [&](const std::vector<Tensor>& t) { return depthToDisp(t[0], mb); },
      [&](const auto& in) {
        std::vector<double> o(in[0].size());
        for (std::size_t i = 0; i < o.size(); ++i) o[i] = fBm / in[0][i] - 131.111;
        return o;
      },
      {GradInput{{13}, randomValues(13, 2000, 9000, 8)}}, {1e-6, 1e-3, 1e-4, 1e-5, 1e-4}));
  // Middlebury: Z = f B / (d + doffs); round trip; clamp; invalid depth -> 0.
  const Tensor disp = Tensor::fromHost({100.0f, 250.5f, -200.0f}, {3});
  const auto z = dispToDepth(disp, mb).toHost();
  EXPECT_NEAR(z[0], fBm / 231.111, 1e-5 * fBm / 231.111);
  EXPECT_NEAR(z[2], fBm / 1e-2, 1e-5 * fBm / 1e-2) << "clamped at disp_min";
  const auto back = depthToDisp(Tensor::fromHost({z[0], z[1]}, {2}), mb).toHost();
  EXPECT_NEAR(back[0], 100.0f, 1e-3f);
  EXPECT_NEAR(back[1], 250.5f, 1e-3f);
  const auto inv = depthToDisp(Tensor::fromHost({0.0f, -3.0f, NAN, INFINITY}, {4}), rig).toHost();
  for (float v : inv) EXPECT_EQ(v, 0.0f);
  EXPECT_THROW(dispToDepth(disp, StereoRig{NAN, 1.0f}), Error);
  EXPECT_THROW(dispToDepth(disp, StereoRig{100.0f, 0.0f}), Error);
}

TEST(Geometry, BadInputsAreClearErrors) {
  const Tensor d = Tensor::zeros({4, 5});
  EXPECT_THROW(backproject(d, Intrinsics{0.0f, 1.0f, 0.0f, 0.0f}), Error);
  EXPECT_THROW(backproject(d, Intrinsics{NAN, 1.0f, 0.0f, 0.0f}), Error);
  EXPECT_THROW(backproject(Tensor::zeros({2, 3, 4, 5}), kK), Error);
  try {
    normalsFromGradients(Tensor::zeros({1, 3, 4, 5}), Tensor::zeros({1, 3, 4, 6}));
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("normalsFromGradients"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace endodepth
