// data/visualize.h: depth colour maps, the depth error map and its colouring, and the PLY writer (header, vertex
// count, back-projection, occlusion filter).
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <string>

#include "data/visualize.h"
#include "runtime/error.h"

namespace endodepth::data {
namespace {

const float kNan = std::numeric_limits<float>::quiet_NaN();

std::string slurp(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>()};
}

TEST(Visualize, PlyHeaderCountAndBackProjection) {
  const fs::path dir = fs::temp_directory_path() / ("endodepth_visualize_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  cv::Mat depth(3, 4, CV_32FC1, cv::Scalar(50.0f));
  depth.at<float>(0, 0) = 0.0f;   // invalid
  depth.at<float>(0, 1) = kNan;   // invalid
  depth.at<float>(2, 3) = 80.0f;  // the last vertex
  cv::Mat occ(3, 4, CV_32FC1, cv::Scalar(0.0f));
  occ.at<float>(1, 1) = 0.9f;  // occluded
  cv::Mat rgb(3, 4, CV_8UC3, cv::Scalar(10, 20, 30));
  rgb.at<cv::Vec3b>(2, 3) = cv::Vec3b(200, 100, 50);
  Camera cam;
  cam.fx = 100;
  cam.fy = 110;
  cam.cx = 1.5;
  cam.cy = 1.0;
  cam.baseline_mm = 4;
  EXPECT_EQ(writePly(dir / "p.ply", depth, occ, rgb, cam, "test cloud"), 9u);
  const std::string s = slurp(dir / "p.ply");
  const std::string header =
      "ply\nformat binary_little_endian 1.0\ncomment test cloud\nelement vertex 9\nproperty float x\n"
      "property float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n"
      "end_header\n";
  ASSERT_EQ(s.substr(0, header.size()), header);
  ASSERT_EQ(s.size(), header.size() + 9 * 15);
  float xyz[3];
  std::memcpy(xyz, s.data() + header.size() + 8 * 15, 12);
  EXPECT_FLOAT_EQ(xyz[0], static_cast<float>((3 - 1.5) * 80.0 / 100.0));
  EXPECT_FLOAT_EQ(xyz[1], static_cast<float>((2 - 1.0) * 80.0 / 110.0));
  EXPECT_FLOAT_EQ(xyz[2], 80.0f);
  EXPECT_EQ(static_cast<unsigned char>(s[header.size() + 8 * 15 + 12]), 200);
  EXPECT_EQ(static_cast<unsigned char>(s[header.size() + 8 * 15 + 14]), 50);
  // Without an occlusion map the occluded pixel is kept; no temporary file is left behind.
  EXPECT_EQ(writePly(dir / "q.ply", depth, cv::Mat(), rgb, cam), 10u);
  EXPECT_NE(slurp(dir / "q.ply").find("element vertex 10\n"), std::string::npos);
  std::size_t files = 0;
  for (const auto& e : fs::directory_iterator(dir)) files += e.is_regular_file() ? 1 : 0;
  EXPECT_EQ(files, 2u);
  EXPECT_THROW(writePly(dir / "r.ply", depth, occ, cv::Mat(2, 2, CV_8UC3), cam), Error);
  fs::remove_all(dir);
}

TEST(Visualize, ConstantDepthIsOneColourAndInvalidIsBlack) {
  cv::Mat depth(8, 8, CV_32FC1, cv::Scalar(42.0f));
  depth.at<float>(3, 4) = 0.0f;
  depth.at<float>(5, 5) = kNan;
  const cv::Mat rgb = colourDepth(depth);
  ASSERT_EQ(rgb.type(), CV_8UC3);
  const cv::Vec3b c = rgb.at<cv::Vec3b>(0, 0);
  EXPECT_NE(c, cv::Vec3b(0, 0, 0));
  for (int y = 0; y < 8; ++y)
    for (int x = 0; x < 8; ++x) {
      const bool invalid = (y == 3 && x == 4) || (y == 5 && x == 5);
      EXPECT_EQ(rgb.at<cv::Vec3b>(y, x), invalid ? cv::Vec3b(0, 0, 0) : c) << y << "," << x;
    }
  // Near is red, far is blue, with an explicit range; outside the range clamps.
  cv::Mat ramp(1, 3, CV_32FC1);
  ramp.at<float>(0, 0) = 10.0f;
  ramp.at<float>(0, 1) = 100.0f;
  ramp.at<float>(0, 2) = 500.0f;
  const cv::Mat r = colourDepth(ramp, ValueRange{10.0f, 100.0f});
  EXPECT_GT(r.at<cv::Vec3b>(0, 0)[0], r.at<cv::Vec3b>(0, 0)[2]);
  EXPECT_GT(r.at<cv::Vec3b>(0, 1)[2], r.at<cv::Vec3b>(0, 1)[0]);
  EXPECT_EQ(r.at<cv::Vec3b>(0, 1), r.at<cv::Vec3b>(0, 2));
  const ValueRange pr = depthPercentileRange(depth);
  EXPECT_EQ(pr.lo, 42.0f);
  EXPECT_EQ(pr.hi, 42.0f);
}

TEST(Visualize, ErrorMapIsSignedAndNanWhereNotEvaluated) {
  cv::Mat gt(1, 5, CV_32FC1), pred(1, 5, CV_32FC1);
  const float g[5] = {50, 0, 200, 60, 70}, p[5] = {55, 40, 190, kNan, 64};
  for (int i = 0; i < 5; ++i) {
    gt.at<float>(0, i) = g[i];
    pred.at<float>(0, i) = p[i];
  }
  const cv::Mat e = depthErrorMap(pred, gt, 150.0f);
  EXPECT_FLOAT_EQ(e.at<float>(0, 0), 5.0f);
  EXPECT_TRUE(std::isnan(e.at<float>(0, 1)));  // no GT
  EXPECT_TRUE(std::isnan(e.at<float>(0, 2)));  // beyond max depth
  EXPECT_TRUE(std::isnan(e.at<float>(0, 3)));  // no prediction
  EXPECT_FLOAT_EQ(e.at<float>(0, 4), -6.0f);
  EXPECT_FLOAT_EQ(depthErrorMap(pred, gt).at<float>(0, 2), -10.0f);  // no cap

  float scale = 0;
  const cv::Mat c = colourError(e, 6.0f, &scale);
  EXPECT_EQ(scale, 6.0f);
  EXPECT_EQ(c.at<cv::Vec3b>(0, 1), cv::Vec3b(0, 0, 0));
  EXPECT_NE(c.at<cv::Vec3b>(0, 0), c.at<cv::Vec3b>(0, 4));  // |5| vs |6|
  cv::Mat big = e.clone();
  big.at<float>(0, 0) = -60.0f;  // saturates to the colour of |6|
  EXPECT_EQ(colourError(big, 6.0f).at<cv::Vec3b>(0, 0), c.at<cv::Vec3b>(0, 4));
  cv::Mat zero(1, 2, CV_32FC1, cv::Scalar(0.0f));
  zero.at<float>(0, 1) = 1.0f;
  const cv::Mat z = colourError(zero, 1.0f);
  EXPECT_NE(z.at<cv::Vec3b>(0, 0), cv::Vec3b(0, 0, 0));  // zero error is not "no data"
  EXPECT_NE(z.at<cv::Vec3b>(0, 0), z.at<cv::Vec3b>(0, 1));
  colourError(e, 0.0f, &scale);  // automatic: 98th percentile of |5|, |6|
  EXPECT_EQ(scale, 6.0f);
}

TEST(Visualize, ColourBarShowsTheRangeBesideTheMap) {
  cv::Mat depth(120, 160, CV_32FC1);
  for (int x = 0; x < depth.cols; ++x) depth.col(x).setTo(cv::Scalar(40.0f + x));  // 40 .. 199 mm
  const ValueRange range{40.0f, 199.0f};
  const cv::Mat out = colourDepthWithScale(depth, range, "depth mm");
  ASSERT_EQ(out.rows, depth.rows);
  ASSERT_GT(out.cols, depth.cols + 12);
  const cv::Mat map = colourDepth(depth, range);
  EXPECT_EQ(cv::norm(out(cv::Rect(0, 0, map.cols, map.rows)), map, cv::NORM_INF), 0.0)
      << "the map is unchanged";
  // the bar's top is the near end's colour, its bottom the far end's
  const int bx = depth.cols + 4 + 2;
  int top = 0;
  auto grey = [](cv::Vec3b c) { return c[0] == c[1] && c[1] == c[2]; };  // background and the black label
  while (top < out.rows && grey(out.at<cv::Vec3b>(top, bx))) ++top;
  ASSERT_LT(top, out.rows / 2);
  EXPECT_LE(cv::norm(cv::Vec3d(out.at<cv::Vec3b>(top, bx)) - cv::Vec3d(map.at<cv::Vec3b>(0, 0))), 40.0);
  int bottom = out.rows - 1;
  while (bottom > top && grey(out.at<cv::Vec3b>(bottom, bx))) --bottom;
  EXPECT_LE(
      cv::norm(cv::Vec3d(out.at<cv::Vec3b>(bottom, bx)) - cv::Vec3d(map.at<cv::Vec3b>(0, map.cols - 1))),
      40.0);
}

TEST(Visualize, PointCloudViewDrawsTheNearestPointAndLeavesOccludedOut) {
  Camera cam;
  cam.fx = cam.fy = 100;
  cam.cx = 40;
  cam.cy = 30;
  cam.baseline_mm = 5;
  cv::Mat depth(60, 80, CV_32FC1, cv::Scalar(100.0f));
  cv::Mat rgb(60, 80, CV_8UC3, cv::Scalar(0, 0, 255));
  cv::Mat occ(60, 80, CV_32FC1, cv::Scalar(0.0f));
  // straight on (no turn), the pull-back shrinks the plane about the centre; a near red square in front
  depth(cv::Rect(30, 20, 20, 20)).setTo(cv::Scalar(60.0f));
  rgb(cv::Rect(30, 20, 20, 20)).setTo(cv::Scalar(255, 0, 0));
  const cv::Mat flat = renderPointCloud(depth, occ, rgb, cam, 0.0, 0.0);
  ASSERT_EQ(flat.size(), depth.size());
  EXPECT_EQ(flat.at<cv::Vec3b>(30, 40), cv::Vec3b(255, 0, 0)) << "the near square hides the plane behind it";
  EXPECT_EQ(flat.at<cv::Vec3b>(0, 0), cv::Vec3b(40, 40, 40)) << "the shrunken plane leaves the corner empty";
  int blue = 0;
  for (int y = 0; y < flat.rows; ++y)
    for (int x = 0; x < flat.cols; ++x) blue += flat.at<cv::Vec3b>(y, x) == cv::Vec3b(0, 0, 255);
  EXPECT_GT(blue, 200);
  // occluded points are left out, as in writePly
  occ.setTo(cv::Scalar(1.0f));
  const cv::Mat none = renderPointCloud(depth, occ, rgb, cam);
  EXPECT_EQ(cv::countNonZero(none.reshape(1) != 40), 0);
  // a turned view still shows the cloud
  occ.setTo(cv::Scalar(0.0f));
  EXPECT_GT(cv::countNonZero(renderPointCloud(depth, occ, rgb, cam, 35.0, -20.0).reshape(1) != 40), 300);
}

}  // namespace
}  // namespace endodepth::data
