// The linear layer y = x W^T + b (torch.nn.functional.linear, PyTorch's [out, in] weight layout), as one gemm
// (runtime/gemm.h) onto the broadcast bias; backward to x, W and b (bias gradient: a deterministic column
// sum). Kernels: kernels/linear.cl.
#pragma once

#include "runtime/cl.h"
#include "runtime/tensor.h"

namespace endodepth {

// x [..., in] (at least 1-D), weight [out, in], bias [out] or undefined -> [..., out].
Tensor linear(const Tensor& x, const Tensor& weight, const Tensor& bias = {});

namespace detail {
// out[ooff + c] = beta * out[ooff + c] + sum_r x[xoff + r * ldx + c] for c < cols (deterministic, two passes;
// beta = 0 overwrites).
void columnSumInto(const cl::Buffer& x, int xoff, int rows, int cols, int ldx, float beta,
                   const cl::Buffer& out, int ooff);
// y[yoff + i] = b[boff + i % cols] for i < n (a contiguous [n / cols, cols] matrix gets the bias in every row).
void biasFillRows(const cl::Buffer& b, int boff, const cl::Buffer& y, int cols, int n, int yoff = 0);
// Number of first-pass partials the column sums use for `rows` rows.
int columnSumParts(int rows);
}  // namespace detail

}  // namespace endodepth
