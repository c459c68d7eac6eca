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
  cv::Mat disparity;            // px
  cv::Mat occlusion;            // probability
  cv::Mat depth;                // mm, 0 where the disparity is at or below the clamp (no meaningful depth)
  nets::SttrInferStats memory;  // the chunks and tiles nets::SttrLight::infer used
};

// Eval-mode forward of one rectified pair (CV_8UC3 RGB, same size, >= 128 x 128) without a tape, in the memory
// that `memory` allows (nets::SttrLight::infer: the same values as the unchunked forward). The caller sets
// model.eval() for the official inference rule.
SttrPrediction predictSttr(const nets::SttrLight& model, const cv::Mat& left, const cv::Mat& right,
                           const data::Camera& camera, const nets::SttrInferOptions& memory = {});

// The same at an input scale: both views resized by `scale` (cv::INTER_AREA below 1, bilinear above; at least
// 128 x 128 after it), predicted, and the disparity and occlusion resized back to the input size (bilinear), the
// disparity multiplied by input width / scaled width. The network then sees `scale` x the input's disparities
// and texture scale: a model trained at a quarter of SCARED's resolution runs on full frames at scale 0.25, for
// 1/16 of the memory and time. Depth uses `camera` (the input's). scale 1 is predictSttr above, bit for bit.
SttrPrediction predictSttr(const nets::SttrLight& model, const cv::Mat& left, const cv::Mat& right,
                           const data::Camera& camera, double scale,
                           const nets::SttrInferOptions& memory = {});

// Fills invalid disparities (`valid` CV_8UC1 0) of each row with the nearest valid value to the left; a row's
// leading invalid run takes the first valid value to its right; a row without a valid pixel becomes 0. Pixels
// occluded in the right view lie left of the foreground edge that hides them, so the value to their left is the
// background's: the rule `eval` applies to StereoSGBM's invalid pixels.
void fillDisparityFromLeft(cv::Mat& disparity, const cv::Mat& valid);
// The same for STTR-light's own occlusion: pixels with occlusion probability > 0.5 (at the left border: the pixels
// whose match falls outside the right view) take the fill above, the depth is recomputed with `camera`. Returns
// the mask of the pixels kept (255) as the model predicted them.
cv::Mat fillOccluded(SttrPrediction& p, const data::Camera& camera);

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
