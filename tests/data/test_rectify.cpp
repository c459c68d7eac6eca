// Rectification (reproducing the STTR authors' SCARED rectification), GT point projection, and the
// calibration sanity check on the real fixtures.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "data/calib.h"
#include "data/datasets.h"
#include "data/image_io.h"
#include "data/rectify.h"
#include "data/sanity.h"
#include "runtime/error.h"
#include "tests/data/data_test_util.h"

namespace endodepth::data {
namespace {

StereoCalib idealRig(double f, double cx, double cy, double baseline) {
  StereoCalib c;
  c.M1 = (cv::Mat_<double>(3, 3) << f, 0, cx, 0, f, cy, 0, 0, 1);
  c.M2 = c.M1.clone();
  c.D1 = cv::Mat::zeros(1, 5, CV_64F);
  c.D2 = cv::Mat::zeros(1, 5, CV_64F);
  c.R = cv::Mat::eye(3, 3, CV_64F);
  c.T = (cv::Mat_<double>(3, 1) << -baseline, 0, 0);
  c.source = "ideal rig";
  return c;
}

TEST(DataRectify, PlaneProjectsToConstantDepthAndDisparity) {
  const StereoCalib c = idealRig(400, 159.5, 119.5, 5.0);
  const Rectifier rect(c, cv::Size(320, 240));
  cv::Mat xyz(240, 320, CV_32FC3);
  for (int y = 0; y < 240; ++y) {
    for (int x = 0; x < 320; ++x) {
      const float z = 80.0f;
      xyz.at<cv::Vec3f>(y, x) = cv::Vec3f((x - 159.5f) / 400.0f * z, (y - 119.5f) / 400.0f * z, z);
    }
  }
  xyz.at<cv::Vec3f>(0, 0) = cv::Vec3f(NAN, NAN, NAN);  // unknown points are skipped
  cv::Mat depth, disp;
  rect.projectPoints(xyz, depth, disp);
  const Camera& cam = rect.calib().camera;
  EXPECT_NEAR(cam.baseline_mm, 5.0, 1e-9);
  EXPECT_NEAR(cam.doffs, 0.0, 1e-9);
  int n = 0;
  for (int y = 0; y < 240; ++y) {
    for (int x = 0; x < 320; ++x) {
      if (depth.at<float>(y, x) == 0) continue;
      ++n;
      ASSERT_NEAR(depth.at<float>(y, x), 80.0f, 1e-3);
      ASSERT_NEAR(disp.at<float>(y, x), cam.fx * 5.0 / 80.0, 1e-3);
    }
  }
  EXPECT_GT(n, 0.9 * 320 * 240);
}

TEST(DataRectify, BadInput) {
  StereoCalib c = idealRig(400, 159.5, 119.5, 5.0);
  c.image_size = cv::Size(640, 480);
  ENDODEPTH_EXPECT_ERROR(Rectifier(c, cv::Size(320, 240)), "ideal rig", "640x480", "320x240");
  c.image_size = {};
  RectifyOptions o;
  o.alpha = 2.0;
  ENDODEPTH_EXPECT_ERROR(Rectifier(c, cv::Size(320, 240), o), "alpha");
  o = {};
  o.crop_x0 = 300;
  o.crop_x1 = 400;
  ENDODEPTH_EXPECT_ERROR(Rectifier(c, cv::Size(320, 240), o), "crop");
  const Rectifier r(c, cv::Size(320, 240));
  ENDODEPTH_EXPECT_ERROR(r.rectify(cv::Mat(240, 320, CV_8UC3), cv::Mat(240, 321, CV_8UC3)), "size mismatch",
                         "320x240", "321x240");
  StereoCalib flipped = idealRig(400, 159.5, 119.5, -5.0);  // right camera on the left
  ENDODEPTH_EXPECT_ERROR(Rectifier(flipped, cv::Size(320, 240)), "baseline");
}

// The STTR authors' rectified SCARED images: stereoRectify with default flags (CALIB_ZERO_DISPARITY) and
// alpha -1 at 1280x1024, CV_32FC1 maps, bilinear remap, then columns [100, 1180).
TEST(DataRectifyFixtures, ReproducesSttrRectifiedScared) {
  ENDODEPTH_REQUIRE_FIXTURE(d, "scared_ds1_kf1_raw_and_rectified");
  const StereoCalib calib = loadStereoCalib(d / "endoscope_calibration.yaml");
  const cv::Mat left = readRgb8(d / "raw" / "Left_Image.png"),
                right = readRgb8(d / "raw" / "Right_Image.png");
  RectifyOptions o;
  o.crop_x0 = 100;
  o.crop_x1 = 1180;
  const Rectifier rect(calib, left.size(), o);
  const auto [rl, rr] = rect.rectify(left, right);
  const cv::Mat el = readRgb8(d / "rectified_sttr" / "img_left" / "dataset_1_keyframe_1.png");
  const cv::Mat er = readRgb8(d / "rectified_sttr" / "img_right" / "dataset_1_keyframe_1.png");
  for (const auto& [ours, theirs, what] : {std::tuple{rl, el, "left"}, std::tuple{rr, er, "right"}}) {
    ASSERT_EQ(ours.size(), theirs.size()) << what;
    cv::Mat diff;
    cv::absdiff(ours, theirs, diff);
    diff = diff.reshape(1);
    const double within = 1.0 - static_cast<double>(cv::countNonZero(diff > 1)) / diff.total();
    EXPECT_GE(within, 0.999) << what << ": only " << 100 * within << "% of values within one grey level";
    RecordProperty(std::string("within_one_grey_level_") + what, std::to_string(within));
  }
  const Camera& c = rect.calib().camera;
  EXPECT_NEAR(c.fx, 1035.033325, 1e-3);  // rectified_calib.json
  EXPECT_NEAR(c.cx, 542.187461853, 1e-3);
  EXPECT_NEAR(c.cy, 520.7245674133, 1e-3);
  EXPECT_NEAR(c.baseline_mm, 4.143459, 1e-5);
  EXPECT_EQ(c.width, 1080);

  const VerticalOffsetReport rep = checkVerticalOffset(rl, rr);
  EXPECT_TRUE(rep.conclusive) << rep.summary();
  EXPECT_TRUE(rep.ok) << rep.summary();
  EXPECT_LE(std::abs(rep.median_dy), 1.0) << rep.summary();
}

TEST(DataRectifyFixtures, SanityCheckFlagsScaredDataset5) {
  ENDODEPTH_REQUIRE_FIXTURE(d, "scared_ds5_kf1_toolkit");
  ScaredFiles f{d / "left_51.png",
                d / "right_51.png",
                d / "endoscope_calibration.yaml",
                {},
                d / "left_depthmap_51.png",
                256.0};
  const Sample s = loadScaredKeyframe(f);
  const VerticalOffsetReport rep = checkVerticalOffset(s.left, s.right);
  EXPECT_TRUE(rep.conclusive) << rep.summary();
  EXPECT_FALSE(rep.ok) << rep.summary();
  EXPECT_GT(std::abs(rep.median_dy), 8.0) << rep.summary();  // README: ~16 px with SIFT; ORB gives ~13 px
  EXPECT_LT(rep.frac_within_1px, 0.05) << rep.summary();

  // The raw left depth map (55 % valid, median 64.8 mm) moved into the rectified frame.
  ASSERT_TRUE(s.hasGt());
  std::vector<float> z;
  for (int y = 0; y < s.depth_mm.rows; ++y) {
    for (int x = 0; x < s.depth_mm.cols; ++x) {
      if (s.valid.at<std::uint8_t>(y, x)) z.push_back(s.depth_mm.at<float>(y, x));
    }
  }
  const double frac = static_cast<double>(z.size()) / s.depth_mm.total();
  EXPECT_GT(frac, 0.45);
  EXPECT_LT(frac, 0.6);
  std::nth_element(z.begin(), z.begin() + z.size() / 2, z.end());
  EXPECT_NEAR(z[z.size() / 2], 64.8, 1.5);
  // Disparity and depth agree through the rectified camera.
  const int y = s.depth_mm.rows / 2;
  for (int x = 0; x < s.depth_mm.cols; ++x) {
    if (!s.valid.at<std::uint8_t>(y, x)) continue;
    EXPECT_NEAR(s.disparity_px.at<float>(y, x),
                s.camera.fx * s.camera.baseline_mm / s.depth_mm.at<float>(y, x), 1e-2);
    break;
  }
}

}  // namespace
}  // namespace endodepth::data
