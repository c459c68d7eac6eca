// Affine maps of a tensor by device scalars, differentiable in the tensor and both scalars: the context
// adjustment layer's normalisation of the upsampled disparity by its tensor-wide mean and standard deviation
// (official STTR-light RegressionHead._upsample) and the inverse map. Kernels: kernels/scalar_affine.cl.
#pragma once

#include "runtime/tensor.h"

namespace endodepth {

// (x - m) / s, with m and s one-element tensors (e.g. the scalars of mean() and stddev()).
Tensor scalarNormalize(const Tensor& x, const Tensor& m, const Tensor& s);
// x * s + m, with m and s one-element tensors.
Tensor scalarDenormalize(const Tensor& x, const Tensor& m, const Tensor& s);

}  // namespace endodepth
