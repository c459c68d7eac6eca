// Stereo rectification of a raw SCARED-style rig with OpenCV, and moving ground-truth points into the
// rectified frame.
//
// The rectification is cv::stereoRectify(M1, D1, M2, D2, size, R, T, flags, alpha, new_size) followed by
// cv::initUndistortRectifyMap (CV_32FC1 maps) and cv::remap (bilinear). The defaults (CALIB_ZERO_DISPARITY,
// alpha = -1, output size = input size) are the ones the STTR authors used for their SCARED data; with a crop
// of columns [100, 1180) they reproduce STTR's 1080x1024 rectified images.
#pragma once

#include <opencv2/core.hpp>
#include <utility>

#include "data/calib.h"

namespace endodepth::data {

struct RectifyOptions {
  double alpha = -1.0;  // stereoRectify free-scaling parameter: -1 = OpenCV default, 0 = crop, 1 = all pixels
  bool zero_disparity = true;  // CALIB_ZERO_DISPARITY: same cx in both rectified views (doffs = 0)
  cv::Size new_size{};         // rectified size before cropping; 0x0 = the raw size
  int crop_x0 = 0,
      crop_x1 = 0;        // keep columns [crop_x0, crop_x1) of the rectified images; crop_x1 = 0: no crop
  int interpolation = 1;  // cv::INTER_LINEAR
};

class Rectifier {
 public:
  // `raw_size` is the size of the raw images; throws when the calibration's own image size disagrees.
  Rectifier(const StereoCalib& calib, cv::Size raw_size, const RectifyOptions& options = {});

  // Rectifies one view (any 8-bit or float image with 1..4 channels of the raw size).
  cv::Mat rectifyLeft(const cv::Mat& raw) const;
  cv::Mat rectifyRight(const cv::Mat& raw) const;
  // Both views; throws when their sizes differ from the raw size.
  std::pair<cv::Mat, cv::Mat> rectify(const cv::Mat& left, const cv::Mat& right) const;

  // Moves a raw-left-frame point map (H x W CV_32FC3, mm, NaN/0-depth = unknown; e.g. SCARED
  // left_depth_map.tiff) into the rectified left frame and splats it to rectified pixels (nearest pixel,
  // nearest point wins). Outputs CV_32FC1 depth (mm, rectified-frame Z) and disparity (px, u_left - u_right
  // from P1/P2); 0 where unknown.
  void projectPoints(const cv::Mat& xyz, cv::Mat& depth_mm, cv::Mat& disparity_px) const;

  // Raw left depth map (Z in mm per raw, distorted left pixel; 0/NaN unknown) -> left-frame point map, by
  // undistorting each pixel with M1/D1.
  cv::Mat depthToPoints(const cv::Mat& raw_depth_mm) const;

  // The rectified rig (after the crop) and the stereoRectify matrices (P1/P2 shifted by the crop).
  const RectifiedCalib& calib() const { return rectified_; }
  cv::Size rawSize() const { return raw_size_; }
  cv::Size outputSize() const { return out_size_; }
  cv::Rect validRoiLeft() const { return roi1_; }
  cv::Rect validRoiRight() const { return roi2_; }

 private:
  StereoCalib raw_;
  RectifyOptions opt_;
  cv::Size raw_size_, out_size_;
  cv::Mat map1x_, map1y_, map2x_, map2y_;
  cv::Rect roi1_, roi2_;
  RectifiedCalib rectified_;
};

}  // namespace endodepth::data
