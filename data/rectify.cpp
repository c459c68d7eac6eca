#include "data/rectify.h"

#include <fmt/format.h>

#include <cmath>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "runtime/error.h"

namespace endodepth::data {

Rectifier::Rectifier(const StereoCalib& calib, cv::Size raw_size, const RectifyOptions& options)
    : raw_(calib), opt_(options), raw_size_(raw_size) {
  validateStereoCalib(raw_);
  const std::string src = raw_.source.empty() ? "stereo calibration" : raw_.source;
  if (raw_size.width <= 0 || raw_size.height <= 0) throw Error(fmt::format("{}: empty image size", src));
  if (raw_.image_size.area() > 0 && raw_.image_size != raw_size) {
    throw Error(fmt::format("{}: calibrated for {}x{} images but the images are {}x{}", src,
                            raw_.image_size.width, raw_.image_size.height, raw_size.width, raw_size.height));
  }
  if (!(opt_.alpha == -1.0 || (opt_.alpha >= 0.0 && opt_.alpha <= 1.0))) {
    throw Error(fmt::format("rectification alpha must be -1 or in [0, 1], got {}", opt_.alpha));
  }
  const cv::Size rect_size = opt_.new_size.area() > 0 ? opt_.new_size : raw_size;
  cv::Mat R1, R2, P1, P2, Q;
  cv::stereoRectify(raw_.M1, raw_.D1, raw_.M2, raw_.D2, raw_size, raw_.R, raw_.T, R1, R2, P1, P2, Q,
                    opt_.zero_disparity ? cv::CALIB_ZERO_DISPARITY : 0, opt_.alpha, rect_size, &roi1_,
                    &roi2_);
  cv::initUndistortRectifyMap(raw_.M1, raw_.D1, R1, P1, rect_size, CV_32FC1, map1x_, map1y_);
  cv::initUndistortRectifyMap(raw_.M2, raw_.D2, R2, P2, rect_size, CV_32FC1, map2x_, map2y_);

  int x0 = 0, x1 = rect_size.width;
  if (opt_.crop_x1 != 0 || opt_.crop_x0 != 0) {
    x0 = opt_.crop_x0;
    x1 = opt_.crop_x1 == 0 ? rect_size.width : opt_.crop_x1;
    if (x0 < 0 || x1 > rect_size.width || x0 >= x1) {
      throw Error(fmt::format("rectification crop [{}, {}) is outside the rectified width {}", x0, x1,
                              rect_size.width));
    }
    const cv::Rect keep(x0, 0, x1 - x0, rect_size.height);
    map1x_ = map1x_(keep).clone();
    map1y_ = map1y_(keep).clone();
    map2x_ = map2x_(keep).clone();
    map2y_ = map2y_(keep).clone();
    P1.at<double>(0, 2) -= x0;
    P2.at<double>(0, 2) -= x0;
    // Q maps (x, y, d, 1) to 3-D; shifting x by x0 shifts its cx entry.
    Q.at<double>(0, 3) += x0;
    roi1_ = (roi1_ - cv::Point(x0, 0)) & cv::Rect(0, 0, x1 - x0, rect_size.height);
    roi2_ = (roi2_ - cv::Point(x0, 0)) & cv::Rect(0, 0, x1 - x0, rect_size.height);
  }
  out_size_ = cv::Size(x1 - x0, rect_size.height);

  Camera& c = rectified_.camera;
  c.fx = P1.at<double>(0, 0);
  c.fy = P1.at<double>(1, 1);
  c.cx = P1.at<double>(0, 2);
  c.cy = P1.at<double>(1, 2);
  c.baseline_mm = -P2.at<double>(0, 3) / P2.at<double>(0, 0);
  c.doffs = P2.at<double>(0, 2) - P1.at<double>(0, 2);
  c.width = out_size_.width;
  c.height = out_size_.height;
  if (!(c.baseline_mm > 0)) {
    throw Error(
        fmt::format("{}: the rectified baseline is {:.4f} mm; expected the right camera on the right "
                    "(T[0] < 0 in the left->right convention)",
                    src, c.baseline_mm));
  }
  c.validate(src);
  rectified_.R1 = R1;
  rectified_.R2 = R2;
  rectified_.P1 = P1;
  rectified_.P2 = P2;
  rectified_.Q = Q;
  rectified_.note = fmt::format(
      "rectified from {} with cv::stereoRectify (flags={}, alpha={}), initUndistortRectifyMap CV_32FC1, "
      "remap "
      "bilinear, columns [{}, {}) of {}x{}",
      src, opt_.zero_disparity ? "CALIB_ZERO_DISPARITY" : "0", opt_.alpha, x0, x1, rect_size.width,
      rect_size.height);
}

cv::Mat Rectifier::rectifyLeft(const cv::Mat& raw) const {
  if (raw.size() != raw_size_) {
    throw Error(fmt::format("rectify: left image is {}x{} but the rig was set up for {}x{}", raw.cols,
                            raw.rows, raw_size_.width, raw_size_.height));
  }
  cv::Mat out;
  cv::remap(raw, out, map1x_, map1y_, opt_.interpolation, cv::BORDER_CONSTANT);
  return out;
}

cv::Mat Rectifier::rectifyRight(const cv::Mat& raw) const {
  if (raw.size() != raw_size_) {
    throw Error(fmt::format("rectify: right image is {}x{} but the rig was set up for {}x{}", raw.cols,
                            raw.rows, raw_size_.width, raw_size_.height));
  }
  cv::Mat out;
  cv::remap(raw, out, map2x_, map2y_, opt_.interpolation, cv::BORDER_CONSTANT);
  return out;
}

std::pair<cv::Mat, cv::Mat> Rectifier::rectify(const cv::Mat& left, const cv::Mat& right) const {
  if (left.size() != right.size()) {
    throw Error(fmt::format("rectify: size mismatch between views: left {}x{}, right {}x{}", left.cols,
                            left.rows, right.cols, right.rows));
  }
  return {rectifyLeft(left), rectifyRight(right)};
}

void Rectifier::projectPoints(const cv::Mat& xyz, cv::Mat& depth_mm, cv::Mat& disparity_px) const {
  if (xyz.type() != CV_32FC3) throw Error("projectPoints: expected a CV_32FC3 point map (X, Y, Z in mm)");
  const cv::Matx33d R1(rectified_.R1);
  const cv::Matx34d P1(rectified_.P1), P2(rectified_.P2);
  depth_mm = cv::Mat::zeros(out_size_, CV_32F);
  disparity_px = cv::Mat::zeros(out_size_, CV_32F);
  for (int r = 0; r < xyz.rows; ++r) {
    const auto* p = xyz.ptr<cv::Vec3f>(r);
    for (int c = 0; c < xyz.cols; ++c) {
      const cv::Vec3d P(p[c][0], p[c][1], p[c][2]);
      if (!std::isfinite(P[0]) || !std::isfinite(P[1]) || !std::isfinite(P[2]) || !(P[2] > 0)) continue;
      const cv::Vec3d Pr = R1 * P;
      if (!(Pr[2] > 0)) continue;
      const cv::Vec4d h(Pr[0], Pr[1], Pr[2], 1.0);
      const cv::Vec3d ul = P1 * h, ur = P2 * h;
      const double u = ul[0] / ul[2], v = ul[1] / ul[2], u_r = ur[0] / ur[2];
      const int x = static_cast<int>(std::lround(u)), y = static_cast<int>(std::lround(v));
      if (x < 0 || y < 0 || x >= out_size_.width || y >= out_size_.height) continue;
      float& z = depth_mm.at<float>(y, x);
      if (z == 0.0f || Pr[2] < z) {
        z = static_cast<float>(Pr[2]);
        disparity_px.at<float>(y, x) = static_cast<float>(u - u_r);
      }
    }
  }
}

cv::Mat Rectifier::depthToPoints(const cv::Mat& raw_depth_mm) const {
  if (raw_depth_mm.type() != CV_32FC1) throw Error("depthToPoints: expected a CV_32FC1 depth map in mm");
  if (raw_depth_mm.size() != raw_size_) {
    throw Error(fmt::format("depthToPoints: depth map is {}x{} but the rig was set up for {}x{}",
                            raw_depth_mm.cols, raw_depth_mm.rows, raw_size_.width, raw_size_.height));
  }
  std::vector<cv::Point2f> pix;
  std::vector<cv::Point> where;
  for (int r = 0; r < raw_depth_mm.rows; ++r) {
    const float* d = raw_depth_mm.ptr<float>(r);
    for (int c = 0; c < raw_depth_mm.cols; ++c) {
      if (std::isfinite(d[c]) && d[c] > 0) {
        pix.emplace_back(static_cast<float>(c), static_cast<float>(r));
        where.emplace_back(c, r);
      }
    }
  }
  const float nan = std::numeric_limits<float>::quiet_NaN();
  cv::Mat xyz(raw_depth_mm.size(), CV_32FC3, cv::Scalar(nan, nan, nan));
  if (pix.empty()) return xyz;
  std::vector<cv::Point2f> norm;
  cv::undistortPoints(pix, norm, raw_.M1, raw_.D1);
  for (std::size_t i = 0; i < norm.size(); ++i) {
    const float z = raw_depth_mm.at<float>(where[i]);
    xyz.at<cv::Vec3f>(where[i]) = cv::Vec3f(norm[i].x * z, norm[i].y * z, z);
  }
  return xyz;
}

}  // namespace endodepth::data
