#include "data/sanity.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include "runtime/error.h"

namespace endodepth::data {

namespace {

cv::Mat toGray(const cv::Mat& img) {
  if (img.depth() != CV_8U) throw Error("calibration check: expected 8-bit images");
  cv::Mat g;
  switch (img.channels()) {
    case 1:
      g = img;
      break;
    case 3:
      cv::cvtColor(img, g, cv::COLOR_RGB2GRAY);
      break;
    case 4:
      cv::cvtColor(img, g, cv::COLOR_RGBA2GRAY);
      break;
    default:
      throw Error(fmt::format("calibration check: unsupported channel count {}", img.channels()));
  }
  return g;
}

double median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  double m = *mid;
  if (v.size() % 2 == 0) m = 0.5 * (m + *std::max_element(v.begin(), mid));
  return m;
}

}  // namespace

std::string VerticalOffsetReport::summary() const {
  if (!conclusive) {
    return fmt::format(
        "calibration check inconclusive: {} RANSAC-consistent ORB matches ({} keypoints left, {} "
        "right) are too few",
        inliers, keypoints_left, keypoints_right);
  }
  return fmt::format(
      "vertical offset of matched features: median {:+.2f} px, median |dy| {:.2f} px, {:.0f}% within "
      "1 px, {} matches ({}) -> {}",
      median_dy, median_abs_dy, 100.0 * frac_within_1px, inliers, matches,
      ok ? "OK"
         : fmt::format("FAILED (|median| > {:.1f} px: the calibration is likely wrong)", threshold_px));
}

VerticalOffsetReport checkVerticalOffset(const cv::Mat& left, const cv::Mat& right,
                                         const SanityOptions& opt) {
  if (left.empty() || right.empty()) throw Error("calibration check: empty image");
  if (left.size() != right.size()) {
    throw Error(fmt::format("calibration check: size mismatch between views: left {}x{}, right {}x{}",
                            left.cols, left.rows, right.cols, right.rows));
  }
  VerticalOffsetReport rep;
  rep.threshold_px = opt.threshold_px;
  const cv::Mat gl = toGray(left), gr = toGray(right);
  auto orb = cv::ORB::create(opt.max_features);
  std::vector<cv::KeyPoint> kl, kr;
  cv::Mat dl, dr;
  orb->detectAndCompute(gl, cv::noArray(), kl, dl);
  orb->detectAndCompute(gr, cv::noArray(), kr, dr);
  rep.keypoints_left = static_cast<int>(kl.size());
  rep.keypoints_right = static_cast<int>(kr.size());
  if (kl.size() < 2 || kr.size() < 2) return rep;

  cv::BFMatcher matcher(cv::NORM_HAMMING);
  std::vector<std::vector<cv::DMatch>> lr, rl;
  matcher.knnMatch(dl, dr, lr, 2);
  matcher.knnMatch(dr, dl, rl, 1);
  std::vector<cv::Point2f> pl, pr;
  for (const auto& m : lr) {
    if (m.size() < 2 || m[0].distance >= opt.ratio * m[1].distance) continue;
    const auto& back = rl[static_cast<std::size_t>(m[0].trainIdx)];
    if (back.empty() || back[0].trainIdx != m[0].queryIdx) continue;
    pl.push_back(kl[static_cast<std::size_t>(m[0].queryIdx)].pt);
    pr.push_back(kr[static_cast<std::size_t>(m[0].trainIdx)].pt);
  }
  rep.matches = static_cast<int>(pl.size());
  if (pl.size() < 8) return rep;
  std::vector<unsigned char> inlier;
  cv::findFundamentalMat(pl, pr, cv::FM_RANSAC, opt.ransac_px, 0.999, inlier);
  std::vector<double> dy, ady;
  for (std::size_t i = 0; i < pl.size(); ++i) {
    if (i < inlier.size() && inlier[i]) {
      dy.push_back(pl[i].y - pr[i].y);
      ady.push_back(std::abs(pl[i].y - pr[i].y));
    }
  }
  rep.inliers = static_cast<int>(dy.size());
  if (rep.inliers < opt.min_matches) return rep;
  rep.conclusive = true;
  rep.median_dy = median(dy);
  rep.median_abs_dy = median(ady);
  rep.frac_within_1px =
      static_cast<double>(std::count_if(ady.begin(), ady.end(), [](double a) { return a < 1.0; })) /
      ady.size();
  rep.ok = std::abs(rep.median_dy) <= opt.threshold_px;
  return rep;
}

}  // namespace endodepth::data
