// Data movement ops: kernels/tensor.cl. Concatenation, narrow / channel slice, spatial crop. Recorded on the
// tape.
#pragma once

#include <cstdint>
#include <vector>

#include "runtime/tensor.h"

namespace endodepth {

// Concatenates along `dim` (negative counts from the end); every other dimension must agree. Default:
// channels of NCHW tensors.
Tensor concat(const std::vector<Tensor>& xs, int dim = 1);

// x restricted to [start, start + length) along `dim` (a copy, like torch.narrow(...).contiguous()).
Tensor narrow(const Tensor& x, int dim, std::int64_t start, std::int64_t length);

// Channels [start, start + count) of an NCHW tensor.
Tensor sliceChannels(const Tensor& x, std::int64_t start, std::int64_t count);

// The h x w window at (top, left) of every plane of an NCHW tensor.
Tensor crop2d(const Tensor& x, std::int64_t top, std::int64_t left, std::int64_t h, std::int64_t w);

// The centred h x w window, offsets ((H - h) / 2, (W - w) / 2) rounded down (STTR's tokenizer crop after its
// 2n+1 transposed convolutions).
Tensor centerCrop2d(const Tensor& x, std::int64_t h, std::int64_t w);

}  // namespace endodepth
