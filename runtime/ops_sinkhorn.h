// Optimal transport with dustbins (RegressionHead._optimal_transport of the official STTR, sttr-light),
// forward and backward through the iterations. Kernels: kernels/sinkhorn.cl.
#pragma once

#include "runtime/tensor.h"

namespace endodepth {

// attn [..., W, W] (raw matching logits, -inf allowed where masked), phi the dustbin score (a tensor of one
// element, e.g. [] or [1]): appends phi as a last row and column, runs `iters` log-domain Sinkhorn iterations
// (columns, then rows) with marginals 1/(2W) per pixel and 1/2 for the dustbin, and returns
// exp(S + u + v + log 2W), [..., W + 1, W + 1]. Differentiable in attn and phi.
Tensor optimalTransport(const Tensor& attn, const Tensor& phi, int iters = 10);

}  // namespace endodepth
