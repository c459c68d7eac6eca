// STTR-light inference on one rectified pair and the metrics of one frame, shared by `infer`, `eval`, the
// trainer's validation and the whole-step benchmarks:
//
//   SttrPrediction p = predictSttr(model, left, right, camera);   // eval-mode forward (no tape), host maps
//   FrameMetrics m = frameMetrics(p.disparity, p.depth, p.occlusion, sample, max_depth, max_disp);
#pragma once

#include <cstdint>
#include <opencv2/core.hpp>
#include <vector>

#include "data/calib.h"
#include "data/datasets.h"
#include "loss/metrics.h"
#include "nets/sttr.h"

namespace endodepth::eval {

// Host maps of one prediction (CV_32FC1, the image size).
struct SttrPrediction {
  cv::Mat disparity;  // px
  cv::Mat occlusion;  // probability
  cv::Mat depth;      // mm, 0 where the disparity is at or below the clamp (no meaningful depth)
};

// Eval-mode forward of one rectified pair (CV_8UC3 RGB, same size, >= 128 x 128) without a tape. The caller sets
// model.eval() for the official inference rule.
SttrPrediction predictSttr(const nets::SttrLight& model, const cv::Mat& left, const cv::Mat& right,
                           const data::Camera& camera);

// Host depth from disparity: fx * B / (d + doffs) where d + doffs > disp_min, else 0.
cv::Mat depthFromDisparity(const cv::Mat& disparity, const data::Camera& camera, float disp_min = 1e-2f);

struct FrameMetrics {
  DepthMetrics depth;     // mm, GT <= max_depth when max_depth > 0
  DisparityMetrics disp;  // EPE, 3-px error (non-occluded GT pixels), occlusion IoU when both maps exist
};
// Metrics of one frame against a sample with GT. `occlusion` may be empty (no IoU).
FrameMetrics frameMetrics(const cv::Mat& disparity, const cv::Mat& depth, const cv::Mat& occlusion,
                          const data::Sample& sample, float max_depth = 0.0f, float max_disp = 0.0f);

// The bytes of an image (a copy when it is not continuous), as nets::sttrNormalizeImages takes them.
std::vector<std::uint8_t> imageBytes(const cv::Mat& m);
// Appends the image's values as floats (any depth, one channel) to `dst`.
void appendFloats(std::vector<float>& dst, const cv::Mat& m);

}  // namespace endodepth::eval
