// Evaluation metrics of docs/design.md, "Evaluation" (kernels/loss.cl; fp32 sums in a fixed order, read back as
// double).
//
// Depth: MAE and RMSE in mm over valid GT pixels (finite, > 0, and <= max_depth when max_depth > 0: 150 mm
// for SCARED, 300 mm for Hamlyn). A non-finite prediction at such a pixel is left out and counted in
// `invalid_predictions` rather than turning the result into NaN.
// Disparity: EPE (mean |pred - gt|) and the 3-px error (share of pixels with |pred - gt| > 3) over pixels
// whose GT is finite, > 0, < max_disp (when > 0) and not occluded; occlusion IoU as the official STTR code
// computes it. Each result carries its sums and counts so that per-frame results merge into per-sequence and
// overall figures (pixel-weighted).
#pragma once

#include <cstdint>

#include "runtime/tensor.h"

namespace endodepth {

struct DepthMetrics {
  std::int64_t count = 0, invalid_predictions = 0;
  double sum_abs = 0, sum_sq = 0;
  double mae() const { return count > 0 ? sum_abs / static_cast<double>(count) : 0.0; }
  double rmse() const;
  void merge(const DepthMetrics& o);
};

// pred, gt: depth maps of one shape (mm).
DepthMetrics depthMetrics(const Tensor& pred, const Tensor& gt, float max_depth = 0.0f);

struct DisparityMetrics {
  std::int64_t count = 0, invalid_predictions = 0, bad_pixels = 0;
  double sum_abs = 0;
  std::int64_t inter_occ = 0, union_occ = 0, inter_noc = 0, union_noc = 0;
  bool has_occlusion = false;
  double epe() const { return count > 0 ? sum_abs / static_cast<double>(count) : 0.0; }
  double badRate() const {
    return count > 0 ? static_cast<double>(bad_pixels) / static_cast<double>(count) : 0.0;
  }
  // (inter_occ + inter_noc) / (union_occ + union_noc); 0 without an occlusion mask or with an empty union.
  double iou() const;
  void merge(const DisparityMetrics& o);
};

// pred, gt disparity of one shape; occ_pred (occlusion probability, > 0.5 = occluded) and occ_mask (!= 0 =
// occluded) both given or both undefined.
DisparityMetrics disparityMetrics(const Tensor& pred, const Tensor& gt, const Tensor& occ_pred = {},
                                  const Tensor& occ_mask = {}, float max_disp = 0.0f, float threshold = 3.0f);

}  // namespace endodepth
