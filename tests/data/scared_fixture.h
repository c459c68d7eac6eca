// SCARED-layout fixtures from synthetic pairs (tests of data/scared_sequence.h and `eval --dataset
// scared-sequence`): a rectified synthetic rig taken as a raw one, and a pair's depth as a raw-left-frame point map.
#pragma once

#include <cstdint>
#include <limits>
#include <opencv2/core.hpp>

#include "data/calib.h"
#include "data/synth.h"

namespace endodepth::data::test {

// No distortion, no rotation, the right camera baseline_mm along +x: rectification is the identity.
inline StereoCalib identityCalib(const Camera& c) {
  StereoCalib s;
  s.M1 = (cv::Mat_<double>(3, 3) << c.fx, 0, c.cx, 0, c.fy, c.cy, 0, 0, 1);
  s.M2 = s.M1.clone();
  s.D1 = cv::Mat::zeros(1, 5, CV_64F);
  s.D2 = cv::Mat::zeros(1, 5, CV_64F);
  s.R = cv::Mat::eye(3, 3, CV_64F);
  s.T = (cv::Mat_<double>(3, 1) << -c.baseline_mm, 0, 0);
  return s;
}

// X, Y, Z (mm) of every pixel with GT in the pair's own camera; NaN where it has none.
inline cv::Mat pointsOf(const SynthPair& p) {
  const float nan = std::numeric_limits<float>::quiet_NaN();
  cv::Mat xyz(p.depth_mm.size(), CV_32FC3, cv::Scalar(nan, nan, nan));
  for (int y = 0; y < xyz.rows; ++y) {
    for (int x = 0; x < xyz.cols; ++x) {
      const float z = p.depth_mm.at<float>(y, x);
      if (p.valid.at<std::uint8_t>(y, x) == 0 || !(z > 0)) continue;
      xyz.at<cv::Vec3f>(y, x) = {static_cast<float>((x - p.camera.cx) * z / p.camera.fx),
                                 static_cast<float>((y - p.camera.cy) * z / p.camera.fy), z};
    }
  }
  return xyz;
}

}  // namespace endodepth::data::test
