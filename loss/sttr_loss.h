// STTR's training losses (kernels/loss.cl), following the official code (mli0603/stereo-transformer, branch
// sttr-light, module/loss.py) with weights 1 by default:
//   rr      mean of -log(p + 1e-6) over: each valid low-res pixel's matching probability at the GT disparity
//   (1-D
//           linear sampling of attn[b, i, j, 0..w-1] at j - gt/s, edge value outside), each left-occluded
//           low-res pixel's right dustbin attn[b, i, j, w], each right-occluded low-res pixel's left dustbin
//           attn[b, i, w, j]
//   l1_raw  SmoothL1 (beta 1) of the low-res disparity against gt[::s, ::s] over valid low-res pixels
//   l1      SmoothL1 of the full-res disparity over valid pixels
//   occ_be  mean of -log(occ + 1e-6) over occluded pixels and -log(1 - occ + 1e-6) over valid pixels
// A pixel is valid when its GT disparity is finite, > 0 and (if max_disp > 0) < max_disp. Means pool the
// batch; samples whose GT has no valid pixel are skipped entirely, and an empty set gives 0 (never NaN) and
// no gradient.
#pragma once

#include "runtime/tensor.h"

namespace endodepth {

struct SttrLossInputs {
  Tensor attn;            // [N, h, w+1, w+1] optimal-transport probabilities with dustbins (differentiable)
  Tensor disp_low;        // [N, h, w] low-res disparity in full-res pixels (differentiable)
  Tensor disp;            // [N, H, W] full-res disparity (differentiable)
  Tensor occ;             // [N, H, W] occlusion probability (differentiable)
  Tensor gt_disp;         // [N, H, W]
  Tensor occ_mask;        // [N, H, W], != 0 = left pixel occluded; undefined = none
  Tensor occ_mask_right;  // [N, H, W], != 0 = right pixel occluded; undefined = none
};

struct SttrLossOptions {
  int downsample = 4;      // s: h = ceil(H / s), w = ceil(W / s)
  float max_disp = -1.0f;  // validation_max_disp; <= 0: no limit
  float w_rr = 1.0f, w_l1_raw = 1.0f, w_l1 = 1.0f, w_occ_be = 1.0f;
};

struct SttrLosses {
  Tensor rr, l1_raw, l1, occ_be, total;  // scalars [], one tape node
  Tensor counts;  // [4] on the device: the number of terms of rr, l1_raw, l1, occ_be (0: skipped)
};

SttrLosses sttrLosses(const SttrLossInputs& in, const SttrLossOptions& options = {});

}  // namespace endodepth
