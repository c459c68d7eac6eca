// Point-cloud splatting on the device (runtime/ops_splat.h, kernels/splat.cl) against a host reference that
// does the same float operations in the same order (this file is compiled with -ffp-contract=off, the kernel
// file has FP_CONTRACT OFF): the same picture, pixel for pixel, including equal-depth ties, points behind the
// camera, splats over the border and an empty cloud; and eval::splatCloud against data::renderPointCloud
// (double precision on the host, the picture `infer` writes) on a synthetic depth map.
#include <gtest/gtest.h>

#include <climits>
#include <cmath>
#include <cstring>
#include <random>
#include <vector>

#include "data/synth.h"
#include "data/visualize.h"
#include "eval/cloud_render.h"
#include "runtime/error.h"
#include "runtime/ops_splat.h"

namespace endodepth {
namespace {

int floatBits(float f) {
  int i = 0;
  std::memcpy(&i, &f, sizeof i);
  return i;
}

// The kernels' rule on the host: nearest q.z (as int bits), then lowest index.
std::vector<float> hostSplat(const std::vector<float>& pts, const std::vector<float>& col,
                             const SplatView& v) {
  const std::size_t npix = static_cast<std::size_t>(v.width) * v.height;
  std::vector<int> zb(npix, INT_MAX), ib(npix, INT_MAX);
  const std::size_t n = col.size();
  for (int pass = 0; pass < 2; ++pass) {
    for (std::size_t i = 0; i < n; ++i) {
      const float px = pts[3 * i], py = pts[3 * i + 1], pz = pts[3 * i + 2];
      const float qx = v.R[0] * px + v.R[1] * py + v.R[2] * pz + v.t[0];
      const float qy = v.R[3] * px + v.R[4] * py + v.R[5] * pz + v.t[1];
      const float qz = v.R[6] * px + v.R[7] * py + v.R[8] * pz + v.t[2];
      if (!(qz > v.near)) continue;
      const int u = static_cast<int>(std::round(v.fx * qx / qz + v.cx));
      const int w = static_cast<int>(std::round(v.fy * qy / qz + v.cy));
      for (int dv = 0; dv < v.size; ++dv) {
        for (int du = 0; du < v.size; ++du) {
          const int x = u + du, y = w + dv;
          if (x < 0 || y < 0 || x >= v.width || y >= v.height) continue;
          const std::size_t p = static_cast<std::size_t>(y) * v.width + x;
          if (pass == 0) zb[p] = std::min(zb[p], floatBits(qz));
          if (pass == 1 && zb[p] == floatBits(qz)) ib[p] = std::min(ib[p], static_cast<int>(i));
        }
      }
    }
  }
  std::vector<float> out(npix);
  for (std::size_t p = 0; p < npix; ++p)
    out[p] = ib[p] == INT_MAX ? v.background : col[static_cast<std::size_t>(ib[p])];
  return out;
}

TEST(Splat, MatchesTheHostReferencePixelForPixel) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> xy(-60.0f, 60.0f), z(-10.0f, 150.0f);
  std::uniform_int_distribution<int> c8(0, 255);
  const int n = 20000;
  std::vector<float> pts, col;
  for (int i = 0; i < n; ++i) {
    pts.insert(pts.end(), {xy(rng), xy(rng), z(rng)});
    col.push_back(packRgb(c8(rng), c8(rng), c8(rng)));
  }
  for (int i = 0; i < 300;
       ++i) {  // exact duplicates in other colours: equal depths, the lower index must win
    pts.insert(pts.end(), {pts[3 * i], pts[3 * i + 1], pts[3 * i + 2]});
    col.push_back(packRgb(255, 0, 255));
  }
  SplatView v;
  const double a = 0.4, b = -0.3;  // a turned camera with a translation
  const float ca = static_cast<float>(std::cos(a)), sa = static_cast<float>(std::sin(a));
  const float cb = static_cast<float>(std::cos(b)), sb = static_cast<float>(std::sin(b));
  v.R = {ca, 0, sa, -sb * -sa, cb, -sb * ca, -sa * cb, sb, cb * ca};
  v.t = {3.0f, -2.0f, 40.0f};
  v.fx = 180.0f;
  v.fy = 175.0f;
  v.cx = 95.5f;
  v.cy = 70.25f;
  v.width = 193;
  v.height = 141;
  v.background = packRgb(40, 40, 40);
  const std::int64_t N = static_cast<std::int64_t>(col.size());
  for (int size : {1, 2, 3}) {
    v.size = size;
    const std::vector<float> got =
        splatPoints(Tensor::fromHost(pts, {N, 3}), Tensor::fromHost(col, {N}), v).toHost();
    const std::vector<float> want = hostSplat(pts, col, v);
    ASSERT_EQ(got.size(), want.size());
    std::size_t differ = 0, covered = 0;
    for (std::size_t p = 0; p < got.size(); ++p) {
      differ += got[p] != want[p];
      covered += want[p] != v.background;
    }
    EXPECT_EQ(differ, 0u) << "point size " << size;
    EXPECT_GT(covered, got.size() / 4) << "the test cloud must cover the picture";
  }
  // No points: the background everywhere.
  const std::vector<float> empty = splatPoints(Tensor::zeros({0, 3}), Tensor::zeros({0}), v).toHost();
  for (float p : empty) ASSERT_EQ(p, v.background);
}

TEST(Splat, BadShapesAreErrors) {
  SplatView v;
  v.width = 8;
  v.height = 8;
  EXPECT_THROW(splatPoints(Tensor::zeros({4, 2}), Tensor::zeros({4}), v), Error);
  EXPECT_THROW(splatPoints(Tensor::zeros({4, 3}), Tensor::zeros({5}), v), Error);
  v.width = 0;
  EXPECT_THROW(splatPoints(Tensor::zeros({4, 3}), Tensor::zeros({4}), v), Error);
}

// The device picture of a synthetic scene's cloud against infer's host picture of it (double precision
// there): nearly every pixel the same; the few others sit where two points' depths or a rounding are a float
// apart.
TEST(Splat, DeviceCloudPictureMatchesRenderPointCloud) {
  data::SynthParams p;
  p.width = 200;
  p.height = 160;
  p.rig = "fixed";
  p.validate();
  const data::SynthPair s = data::renderSynthPair(p, 91, 0);
  const data::Camera cam = p.camera();
  for (const double yaw : {35.0, -20.0}) {
    const cv::Mat host = data::renderPointCloud(s.depth_mm, cv::Mat(), s.left, cam, yaw, -20.0);
    const data::Cloud cloud = data::cloudFromDepth(s.depth_mm, cv::Mat(), s.left, cam);
    const cv::Mat dev = eval::splatCloud(cloud, data::orbitPose(cloud, yaw, -20.0), cam, s.left.size());
    ASSERT_EQ(dev.size(), host.size());
    cv::Mat same;
    cv::compare(dev.reshape(1), host.reshape(1), same, cv::CMP_EQ);
    const double share = cv::countNonZero(same) / static_cast<double>(same.total());
    std::printf("yaw %.0f: %.4f%% of channel values equal\n", yaw, 100 * share);
    EXPECT_GE(share, 0.99) << "yaw " << yaw;
  }
  EXPECT_DOUBLE_EQ(eval::orbitYaw(0, 30, 40), 0.0);
  EXPECT_NEAR(eval::orbitYaw(10, 30, 40), 30.0, 1e-12);
  EXPECT_NEAR(eval::orbitYaw(30, 30, 40), -30.0, 1e-12);
}

}  // namespace
}  // namespace endodepth
