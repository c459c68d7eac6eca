// Point-cloud rendering on the device (kernels/splat.cl): z-buffered square splats with integer atomics only.
//
//   SplatView view{R, t, fx, fy, cx, cy, width, height};
//   Tensor rgb = splatPoints(points, colours, view);   // [H, W] packed 0xRRGGBB values
//
// Not differentiable (a picture for people, not a loss).
#pragma once

#include <array>

#include "runtime/tensor.h"

namespace endodepth {

struct SplatView {
  std::array<float, 9> R{1, 0, 0, 0, 1, 0, 0, 0, 1};  // row-major; a point p is seen at q = R p + t
  std::array<float, 3> t{0, 0, 0};
  float fx = 1, fy = 1, cx = 0, cy = 0;  // pinhole of the picture
  int width = 0, height = 0;
  int size = 2;          // a point covers size x size pixels from (u, v) right and down (u, v rounded)
  float near = 1e-3f;    // points with q.z at or below are dropped
  float background = 0;  // packed 0xRRGGBB
};

// points [N, 3] (x, y, z), colours [N] (0xRRGGBB as exact floats, < 2^24). Returns [height, width]: at each
// pixel the colour of the nearest point covering it (the smallest q.z; equal depths: the lowest index), else
// the background. Throws naming the problem on bad shapes or an empty picture.
Tensor splatPoints(const Tensor& points, const Tensor& colours, const SplatView& view);

// 0xRRGGBB as a float and back.
inline float packRgb(unsigned r, unsigned g, unsigned b) {
  return static_cast<float>((r << 16) | (g << 8) | b);
}

}  // namespace endodepth
