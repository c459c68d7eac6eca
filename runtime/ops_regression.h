// Argmax-window disparity regression and occlusion (RegressionHead._compute_low_res_disp and
// _compute_low_res_occ of the official STTR), with backward as PyTorch's. Kernels: kernels/regression.cl.
// (Nearest upsampling to full resolution is a separate op.)
#pragma once

#include "runtime/tensor.h"

namespace endodepth {

struct DisparityRegression {
  Tensor disparity;  // [..., W]: scale * sum_k w_k / norm * max(i - k, 0) over the window around the argmax
  Tensor occlusion;  // [..., W]: 1 - norm
};

// plan [..., W + 1, W + 1] (the optimal transport output with dustbins; only the top-left W x W is read) or,
// with dustbins = false, [..., W, W]. For each left pixel i: a = argmax_j plan[i, j] (first maximum), the
// window a-1, a, a+1 (zero outside), norm = its mass. occ_mask [..., W] (non-zero = occluded) or undefined:
// where it is set (or, without a mask, where norm < 0.1) norm is replaced by 1, as the official in-place
// fill. The argmax is not differentiated; gradients flow into the three gathered probabilities.
DisparityRegression disparityRegression(const Tensor& plan, const Tensor& occ_mask = {}, float scale = 4.0f,
                                        bool dustbins = true);

}  // namespace endodepth
