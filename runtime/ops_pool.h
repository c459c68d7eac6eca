// Average pooling: kernels/pool.cl. Recorded on the tape.
#pragma once

#include "runtime/tensor.h"

namespace endodepth {

// PyTorch AvgPool2d(k, stride = k) with no padding and ceil_mode False: x [N, C, H, W] ->
// [N, C, H / k, W / k] (rows / columns past the last full window are dropped). STTR's SPP uses k = 16, 8,
// 4, 2.
Tensor avgPool2d(const Tensor& x, int k);

}  // namespace endodepth
