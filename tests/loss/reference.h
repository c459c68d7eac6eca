// Double-precision host references of the geometry and the OP loss (docs/design.md, "Losses"), written from the
// specification independently of the kernels; used by the gradient checks (finite differences in double).
#pragma once

#include <array>
#include <cmath>
#include <cstdint>
#include <vector>

namespace endodepth::testing::ref {

struct K {
  double fx, fy, cx, cy;
};

inline bool valid(double d) {
  return std::isfinite(d) && d > 0.0;
}

using V3 = std::array<double, 3>;

inline V3 cross(const V3& a, const V3& b) {
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
inline double dot(const V3& a, const V3& b) {
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}
inline V3 normalise(const V3& c) {
  const double l = std::max(std::sqrt(dot(c, c)), 1e-12);
  return {c[0] / l, c[1] / l, c[2] / l};
}

// Back-projection of depth [B, H, W] -> [B, 3, H, W].
inline std::vector<double> backproject(const std::vector<double>& d, int B, int H, int W, const K& k) {
  std::vector<double> P(static_cast<std::size_t>(B) * 3 * H * W);
  const std::size_t HW = static_cast<std::size_t>(H) * W;
  for (int b = 0; b < B; ++b)
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x) {
        const double v = d[b * HW + y * W + x];
        P[(b * 3 + 0) * HW + y * W + x] = v * (x - k.cx) / k.fx;
        P[(b * 3 + 1) * HW + y * W + x] = v * (y - k.cy) / k.fy;
        P[(b * 3 + 2) * HW + y * W + x] = v;
      }
  return P;
}

inline double sx(int a, int b) {
  return b * (2 - std::abs(a)) / 8.0;
}
inline double sy(int a, int b) {
  return a * (2 - std::abs(b)) / 8.0;
}

// Sobel of planes [P, H, W]: returns gx then gy concatenated (each P*H*W), 0 on the border.
inline std::vector<double> sobel(const std::vector<double>& X, int P, int H, int W) {
  const std::size_t HW = static_cast<std::size_t>(H) * W, n = P * HW;
  std::vector<double> g(2 * n, 0.0);
  for (int p = 0; p < P; ++p)
    for (int y = 1; y < H - 1; ++y)
      for (int x = 1; x < W - 1; ++x) {
        double a1 = 0, a2 = 0;
        for (int a = -1; a <= 1; ++a)
          for (int b = -1; b <= 1; ++b) {
            const double v = X[p * HW + (y + a) * W + (x + b)];
            a1 += sx(a, b) * v;
            a2 += sy(a, b) * v;
          }
        g[p * HW + y * W + x] = a1;
        g[n + p * HW + y * W + x] = a2;
      }
  return g;
}

struct OPRef {
  double op = 0, p2p = 0, n2n = 0, align = 0, smooth = 0;
  std::int64_t valid = 0, normals = 0, pairs = 0;
};

inline OPRef opLoss(const std::vector<double>& pred, const std::vector<double>& gt, int B, int H, int W,
                    const K& k, double alpha1, double alpha2, double beta) {
  OPRef r;
  const std::size_t HW = static_cast<std::size_t>(H) * W;
  std::vector<double> g(gt.size());
  for (std::size_t i = 0; i < gt.size(); ++i) g[i] = valid(gt[i]) ? gt[i] : 0.0;
  const auto Pp = backproject(pred, B, H, W, k), Pg = backproject(g, B, H, W, k);
  double sp = 0;
  for (int b = 0; b < B; ++b)
    for (std::size_t q = 0; q < HW; ++q) {
      if (!valid(gt[b * HW + q])) continue;
      ++r.valid;
      for (int c = 0; c < 3; ++c) sp += std::fabs(Pp[(b * 3 + c) * HW + q] - Pg[(b * 3 + c) * HW + q]);
    }
  const auto Gp = sobel(Pp, B * 3, H, W), Gg = sobel(Pg, B * 3, H, W);
  const std::size_t n3 = static_cast<std::size_t>(B) * 3 * HW;
  std::vector<V3> np(B * HW), ng(B * HW);
  std::vector<char> nv(B * HW, 0);
  double sa = 0;
  for (int b = 0; b < B; ++b)
    for (int y = 1; y < H - 1; ++y)
      for (int x = 1; x < W - 1; ++x) {
        bool ok = true;
        for (int a = -1; a <= 1; ++a)
          for (int c = -1; c <= 1; ++c) ok = ok && valid(gt[b * HW + (y + a) * W + x + c]);
        if (!ok) continue;
        const std::size_t q = y * W + x, i = b * HW + q;
        V3 gxp, gyp, gxg, gyg;
        for (int c = 0; c < 3; ++c) {
          gxp[c] = Gp[(b * 3 + c) * HW + q];
          gyp[c] = Gp[n3 + (b * 3 + c) * HW + q];
          gxg[c] = Gg[(b * 3 + c) * HW + q];
          gyg[c] = Gg[n3 + (b * 3 + c) * HW + q];
        }
        np[i] = normalise(cross(gxp, gyp));
        ng[i] = normalise(cross(gxg, gyg));
        nv[i] = 1;
        ++r.normals;
        sa += 1.0 - dot(np[i], ng[i]);
      }
  double ss = 0;
  for (int b = 0; b < B; ++b)
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x) {
        const std::size_t i = b * HW + y * W + x;
        if (!nv[i]) continue;
        if (x + 1 < W && nv[i + 1]) {
          ++r.pairs;
          ss += 1.0 - dot(np[i], np[i + 1]);
        }
        if (y + 1 < H && nv[i + W]) {
          ++r.pairs;
          ss += 1.0 - dot(np[i], np[i + W]);
        }
      }
  r.p2p = r.valid ? sp / r.valid : 0.0;
  r.align = r.normals ? sa / r.normals : 0.0;
  r.smooth = r.pairs ? ss / r.pairs : 0.0;
  r.n2n = r.align + beta * r.smooth;
  r.op = alpha1 * r.p2p + alpha2 * r.n2n;
  return r;
}

}  // namespace endodepth::testing::ref
