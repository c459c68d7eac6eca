// Resizing with PyTorch F.interpolate semantics: kernels/resize.cl. NCHW; recorded on the tape.
#pragma once

#include <cstdint>

#include "runtime/tensor.h"

namespace endodepth {

// F.interpolate(x, size = (h, w), mode = 'bilinear', align_corners = False), including the clamping of
// negative source coordinates to 0.
Tensor resizeBilinear(const Tensor& x, std::int64_t h, std::int64_t w);

// F.interpolate(x, size = (h, w), mode = 'nearest') (PyTorch's legacy nearest: floor(o * in / out)).
Tensor resizeNearest(const Tensor& x, std::int64_t h, std::int64_t w);

// Nearest upsampling by an integer factor (each pixel becomes a factor x factor block).
Tensor upsampleNearest(const Tensor& x, int factor);

}  // namespace endodepth
