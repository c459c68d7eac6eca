// Disparity <-> depth for a rectified stereo rig (kernels/geometry.cl), differentiable.
//
//   Z = fx * B / max(disp + doffs, disp_min)   predicted depth from predicted disparity (docs/design.md)
//   disp = fx * B / Z - doffs                  GT disparity from GT depth (invalid Z -> 0 = invalid)
// with fx in pixels, B the baseline in mm (so Z is in mm) and doffs the Middlebury 2014 principal-point
// offset x_right - x_left in pixels (0 for SCARED, Hamlyn, SceneFlow).
#pragma once

#include "runtime/tensor.h"

namespace endodepth {

struct StereoRig {
  float fx = 0;            // focal length, px
  float baseline = 0;      // mm
  float doffs = 0;         // Middlebury doffs, px
  float disp_min = 1e-2f;  // clamp of the disparity before the division, px
  // Throws Error unless fx, baseline are finite and > 0, doffs finite and disp_min finite and > 0.
  void validate(const char* what) const;
};

// Any shape; the gradient passes where disp + doffs >= disp_min (like torch.clamp).
Tensor dispToDepth(const Tensor& disp, const StereoRig& rig);
// Any shape; non-finite or non-positive depth gives disparity 0 and no gradient.
Tensor depthToDisp(const Tensor& depth, const StereoRig& rig);

}  // namespace endodepth
