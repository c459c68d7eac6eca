// Point-cloud pictures rendered on the device (eval/cloud_render.h).
#include "eval/cloud_render.h"

#include <cmath>
#include <vector>

#include "runtime/ops_splat.h"
#include "runtime/tensor.h"

namespace endodepth::eval {

cv::Mat splatCloud(const data::Cloud& cloud, const data::CloudPose& pose, const data::Camera& camera,
                   cv::Size size, int point_size, cv::Vec3b background) {
  SplatView v;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) v.R[3 * r + c] = static_cast<float>(pose.R(r, c));
    v.t[r] = static_cast<float>(pose.t[r]);
  }
  v.fx = static_cast<float>(camera.fx);
  v.fy = static_cast<float>(camera.fy);
  v.cx = static_cast<float>(camera.cx);
  v.cy = static_cast<float>(camera.cy);
  v.width = size.width;
  v.height = size.height;
  v.size = point_size;
  v.background = packRgb(background[0], background[1], background[2]);
  const std::int64_t n = static_cast<std::int64_t>(cloud.points.size());
  std::vector<float> pts, col;
  pts.reserve(3 * cloud.points.size());
  col.reserve(cloud.points.size());
  for (std::size_t i = 0; i < cloud.points.size(); ++i) {
    pts.insert(pts.end(), {cloud.points[i][0], cloud.points[i][1], cloud.points[i][2]});
    col.push_back(packRgb(cloud.colours[i][0], cloud.colours[i][1], cloud.colours[i][2]));
  }
  const std::vector<float> packed = splatPoints(n > 0 ? Tensor::fromHost(pts, {n, 3}) : Tensor::zeros({0, 3}),
                                                n > 0 ? Tensor::fromHost(col, {n}) : Tensor::zeros({0}), v)
                                        .toHost();
  cv::Mat out(size, CV_8UC3);
  for (int y = 0; y < size.height; ++y) {
    for (int x = 0; x < size.width; ++x) {
      const auto p = static_cast<unsigned>(packed[static_cast<std::size_t>(y) * size.width + x]);
      out.at<cv::Vec3b>(y, x) = cv::Vec3b((p >> 16) & 255u, (p >> 8) & 255u, p & 255u);
    }
  }
  return out;
}

double orbitYaw(int frame, double amplitude_deg, int period_frames) {
  if (period_frames <= 0) return 0.0;
  return amplitude_deg * std::sin(2.0 * CV_PI * frame / period_frames);
}

}  // namespace endodepth::eval
