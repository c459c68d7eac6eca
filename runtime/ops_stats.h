// Tensor-wide statistics with backward: the unbiased standard deviation (torch.std, used by the context
// adjustment layer's disparity normalisation) and the masked mean. Kernels: kernels/stats.cl.
// (The plain tensor-wide mean is mean() in runtime/ops.h.)
#pragma once

#include "runtime/tensor.h"

namespace endodepth {

// sqrt(sum (x - mean)^2 / (n - 1)) as a scalar []; needs n >= 2. The gradient is 0 where the std is 0
// (PyTorch: NaN).
Tensor stddev(const Tensor& x);

// Mean of x over the elements where mask != 0 (mask: same shape, not differentiated) as a scalar []; 0 with a
// zero gradient when the mask is empty.
Tensor maskedMean(const Tensor& x, const Tensor& mask);

}  // namespace endodepth
