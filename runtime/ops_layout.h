// Layout ops: reshape (a view), permute (a copy) and gather along the last axis; kernels/layout.cl. Recorded on
// the tape.
#pragma once

#include <vector>

#include "runtime/tensor.h"

namespace endodepth {

// The same storage with another shape of the same element count (torch.reshape on a contiguous tensor). One
// dimension may be -1 (inferred). The gradient flows back unchanged.
Tensor reshape(const Tensor& x, const Shape& shape);

// Dimensions reordered (torch.permute(...).contiguous()), up to 4-D: out.shape[i] = x.shape[dims[i]].
// E.g. NCHW -> N H W C is permute(x, {0, 2, 3, 1}).
Tensor permute(const Tensor& x, const std::vector<int>& dims);

// out[r, m] = x[r, index[r, m]] along the last axis (torch.gather(x, -1, index)). `index` holds integral values
// as floats (exact below 2^24) and has x's leading dimensions; an index outside [0, N) reads 0 and passes no
// gradient. The backward sums, for every x[r, n], the gradients of the outputs that read it, in order (no atomics).
Tensor gatherLastAxis(const Tensor& x, const Tensor& index);

}  // namespace endodepth
