// LayerNorm over the last dimension (torch.nn.LayerNorm(C, eps), affine), forward and exact backward to x,
// gamma and beta. Kernels: kernels/layernorm.cl.
#pragma once

#include "runtime/tensor.h"

namespace endodepth {

// x [..., C], gamma [C], beta [C] -> [..., C].
Tensor layerNorm(const Tensor& x, const Tensor& gamma, const Tensor& beta, float eps = 1e-5f);

}  // namespace endodepth
