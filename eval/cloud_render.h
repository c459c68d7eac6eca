// Pictures of a point cloud rendered on the device (runtime/ops_splat.h), the frames of `video
// --cloud-video`:
//
//   const data::Cloud cloud = data::cloudFromDepth(depth, occlusion, left, camera);
//   cv::Mat rgb = splatCloud(cloud, data::orbitPose(cloud, yaw, pitch), camera, left.size());
//
// The same points, pose and projection as data::renderPointCloud (which renders on the host in double
// precision).
#pragma once

#include <opencv2/core.hpp>

#include "data/calib.h"
#include "data/visualize.h"

namespace endodepth::eval {

// CV_8UC3 RGB of `size`: each point a point_size x point_size splat in its colour, the nearest wins (equal
// depths: the earlier point), `background` elsewhere.
cv::Mat splatCloud(const data::Cloud& cloud, const data::CloudPose& pose, const data::Camera& camera,
                   cv::Size size, int point_size = 2, cv::Vec3b background = {40, 40, 40});

// The orbit of `video --cloud-video`: frame k of a video is seen at yaw = amplitude sin(2 pi k / period), the
// pitch fixed.
double orbitYaw(int frame, double amplitude_deg, int period_frames);

}  // namespace endodepth::eval
