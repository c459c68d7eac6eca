// Calibration sanity check for a rectified pair: in a correctly rectified pair, corresponding points lie on
// the same row. We detect ORB features in both views, match them (Hamming distance, Lowe ratio test, mutual
// best match), reject outliers with a RANSAC fundamental matrix (which does not assume rectification, so it
// does not bias the vertical offsets), and report the distribution of dy = y_left - y_right over the inliers.
// The check fails when |median dy| exceeds the threshold (1 px by default).
#pragma once

#include <opencv2/core.hpp>
#include <string>

namespace endodepth::data {

struct SanityOptions {
  int max_features = 4000;    // ORB features per view
  double ratio = 0.8;         // Lowe ratio test
  double ransac_px = 3.0;     // RANSAC threshold for the fundamental matrix (px)
  double threshold_px = 1.0;  // fail when |median dy| > threshold_px
  int min_matches = 20;       // fewer inliers: the check is inconclusive (reported, not failed)
};

struct VerticalOffsetReport {
  int keypoints_left = 0, keypoints_right = 0;
  int matches = 0;             // after ratio test and mutual check
  int inliers = 0;             // after RANSAC
  double median_dy = 0;        // px, y_left - y_right
  double median_abs_dy = 0;    // px
  double frac_within_1px = 0;  // share of inliers with |dy| < 1 px
  bool conclusive = false;     // enough inliers to judge
  bool ok = true;              // conclusive && |median_dy| <= threshold, or inconclusive
  double threshold_px = 1.0;

  std::string summary() const;  // one line with the figures
};

// `left`, `right`: rectified 8-bit images (1, 3 or 4 channels) of the same size.
VerticalOffsetReport checkVerticalOffset(const cv::Mat& left, const cv::Mat& right,
                                         const SanityOptions& opt = {});

}  // namespace endodepth::data
