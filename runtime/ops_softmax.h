// Softmax along the last axis with an optional additive mask, and logsumexp along an axis, with backward.
// Kernels: kernels/softmax.cl.
#pragma once

#include "runtime/tensor.h"

namespace endodepth {

// softmax(x + mask) along the last axis. The mask (not differentiated; -inf entries exclude) is undefined or
// has the shape of x's trailing dimensions (e.g. [W, W] for x [B, E, W, W]) and is broadcast over the leading
// ones. A row that is entirely -inf gives zeros and a zero gradient (PyTorch: NaN).
Tensor softmax(const Tensor& x, const Tensor& mask = {});

// torch.logsumexp(x, axis) (keepdim = false); negative axis counts from the end. An all -inf slice gives -inf
// and a zero gradient (PyTorch: NaN gradient).
Tensor logsumexp(const Tensor& x, int axis);

}  // namespace endodepth
