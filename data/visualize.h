// Pictures and point clouds of depth predictions, shared by `endodepth infer` and `endodepth eval` (host only,
// OpenCV): a depth colour map, a per-pixel depth error map and its colouring, and a coloured point cloud (PLY).
//
//   cv::Mat rgb = colourDepth(depth);                          // turbo, 2nd..98th percentile, near = red
//   cv::Mat err = depthErrorMap(pred, gt, 150.0f);             // pred - gt in mm, NaN where not evaluated
//   cv::Mat vis = colourError(err, 0.0f, &scale);              // |err| over [0, scale], NaN black
//   writePly("points.ply", depth, occlusion, left, camera);    // binary little-endian, atomic
#pragma once

#include <cstddef>
#include <opencv2/core.hpp>
#include <string_view>
#include <vector>

#include "data/calib.h"
#include "data/fs.h"

namespace endodepth::data {

// The [lo_pct, hi_pct] percentiles of the finite, > 0 values of a CV_32FC1 depth map (both 0 when none).
struct ValueRange {
  float lo = 0.0f, hi = 0.0f;
};
ValueRange depthPercentileRange(const cv::Mat& depth, double lo_pct = 2.0, double hi_pct = 98.0);

// Depth colour map (CV_8UC3 RGB) of a CV_32FC1 map in mm: turbo over [range.lo, range.hi] with near = red and far =
// blue, values outside clamped, invalid pixels (non-finite or <= 0) black. The one-argument form uses the 2nd..98th
// percentile of the map's own valid depths; pass the GT's range to colour a prediction and its GT alike. A range with
// lo > hi reverses the scale (for a disparity map: large = near = red, the larger value at the top of the bar).
cv::Mat colourDepth(const cv::Mat& depth);
cv::Mat colourDepth(const cv::Mat& depth, ValueRange range);

// The colour map with its scale: colourDepth(depth, range) and, on the right, a vertical turbo bar labelled in mm
// (near at the top; `label` above the bar, e.g. "depth mm"). CV_8UC3 RGB, the image's height, wider by the bar.
cv::Mat colourDepthWithScale(const cv::Mat& depth, ValueRange range, std::string_view label = "mm");

// A picture of the point cloud that writePly writes, seen from a virtual camera turned by `yaw_deg` about the
// vertical and `pitch_deg` about the horizontal axis through the cloud's median point (same intrinsics, pulled
// back so that the turned cloud stays in view): each point a 2x2 splat in its colour, the nearest point wins,
// background dark grey. Points as writePly keeps them (finite depth > 0, not occluded). CV_8UC3 RGB, the
// depth's size.
cv::Mat renderPointCloud(const cv::Mat& depth, const cv::Mat& occlusion, const cv::Mat& rgb,
                         const Camera& camera, double yaw_deg = 35.0, double pitch_deg = -20.0);

// The pieces of renderPointCloud, for other renderers (the device splatting of `video --cloud-video`):
// the points it draws (left camera frame, mm) with their colours, in pixel order, and the turned virtual camera: a
// point p is seen at q = R p + t with the same intrinsics.
struct Cloud {
  std::vector<cv::Vec3f> points;
  std::vector<cv::Vec3b> colours;  // RGB
  float median_depth = 0;          // of the points (0 when none)
};
Cloud cloudFromDepth(const cv::Mat& depth, const cv::Mat& occlusion, const cv::Mat& rgb,
                     const Camera& camera);
struct CloudPose {
  cv::Matx33d R = cv::Matx33d::eye();
  cv::Vec3d t{0, 0, 0};
};
// Reads a PLY as writePly writes it (binary little-endian, one vertex element with float x, y, z and uchar red, green,
// blue, in that order; comments allowed) into a Cloud. Anything else is an error naming the file and what differs.
Cloud readPly(const fs::path& path);
// Turned by yaw about the vertical and pitch about the horizontal axis through (0, 0, median depth), pulled back by
// 0.6 x the median depth.
CloudPose orbitPose(const Cloud& cloud, double yaw_deg, double pitch_deg);

// Signed per-pixel depth error pred - gt (CV_32FC1, mm) at the pixels a depth metric evaluates: GT finite, > 0 and
// <= max_depth when max_depth > 0. NaN elsewhere (no GT, beyond max_depth) and where the prediction is not finite.
cv::Mat depthErrorMap(const cv::Mat& pred, const cv::Mat& gt, float max_depth = 0.0f);

// Colour map (CV_8UC3 RGB) of |error| over [0, max_abs] (turbo: 0 = dark blue, >= max_abs = dark red); NaN pixels
// black. max_abs <= 0 picks the 98th percentile of the finite |error| (at least 1e-6). `used_scale` (optional)
// receives the scale used.
cv::Mat colourError(const cv::Mat& error, float max_abs = 0.0f, float* used_scale = nullptr);

// Binary little-endian PLY (x, y, z float in mm in the left camera frame, red, green, blue uchar) of the pixels with
// a finite depth > 0 that are not occluded (occlusion CV_32FC1 probability > 0.5; may be empty = none), coloured
// by `rgb` (CV_8UC3 RGB, same size); back-projected with the camera's fx, fy, cx, cy. Written atomically; returns
// the number of vertices. `comment` goes into the header.
std::size_t writePly(const fs::path& path, const cv::Mat& depth, const cv::Mat& occlusion, const cv::Mat& rgb,
                     const Camera& camera, std::string_view comment = "endodepth, units mm");

}  // namespace endodepth::data
