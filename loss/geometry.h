// Geometry of depth maps as differentiable ops (kernels/geometry.cl): back-projection with the intrinsics,
// Sobel gradients of a point image, normals as the normalised cross product (docs/design.md, "Losses").
//
// A depth map is [H, W], [B, H, W] or [B, 1, H, W] (mm); pixel (x, y) is column x, row y, 0-based. Point
// images, gradients and normals are [B, 3, H, W]. Every op records its analytic backward on the autograd
// tape.
#pragma once

#include <string>

#include "runtime/tensor.h"

namespace endodepth {

// Pinhole intrinsics in pixels.
struct Intrinsics {
  float fx = 0, fy = 0, cx = 0, cy = 0;
  // Throws Error (naming `what`) unless fx, fy are finite and > 0 and cx, cy are finite.
  void validate(const std::string& what = "intrinsics") const;
};

// The batch, height and width of a depth map ([H,W], [B,H,W] or [B,1,H,W]); throws naming `op` otherwise.
struct DepthDims {
  int B = 0, H = 0, W = 0;
};
DepthDims depthDims(const Tensor& depth, const char* op);

// P(u) = d_u ((x - cx) / fx, (y - cy) / fy, 1): [B, 3, H, W].
Tensor backproject(const Tensor& depth, const Intrinsics& K);

// Sobel gradients of every plane of x [B, C, H, W] (or [C, H, W]) as correlation with
// Sx = 1/8 [[-1,0,1],[-2,0,2],[-1,0,1]] and Sy = Sx^T; 0 on the one-pixel border.
struct SobelGradients {
  Tensor gx, gy;
};
SobelGradients sobel(const Tensor& x);

// n = (gx x gy) / max(|gx x gy|, 1e-12) over the channel axis of two [B, 3, H, W] tensors.
Tensor normalsFromGradients(const Tensor& gx, const Tensor& gy);

// Convenience: normals of a depth map (back-projection, Sobel, cross product); 0 on the border.
Tensor depthNormals(const Tensor& depth, const Intrinsics& K);

}  // namespace endodepth
