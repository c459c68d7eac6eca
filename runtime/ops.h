// Tensor ops. Each differentiable op queues its forward kernel and, when an input requires grad, records a
// tape node whose backward queues the backward kernels. Every op checks its operands and names itself in the
// error.
#pragma once

#include <vector>

#include "runtime/tensor.h"

namespace endodepth {

// --- In-place helpers (not recorded on the tape)
// -------------------------------------------------------------------
void fillInto(const Tensor& y, float value);
// y = alpha * x + beta * y (beta == 0 overwrites y, whatever it held).
void axpbyInto(float alpha, const Tensor& x, float beta, const Tensor& y);

// --- Element-wise (operands of equal shape)
// -------------------------------------------------------------------------
Tensor add(const Tensor& a, const Tensor& b);
Tensor mul(const Tensor& a, const Tensor& b);
Tensor scale(const Tensor& x, float s);
Tensor relu(const Tensor& x);
// relu(add(a, b)) as one op (same values and gradients bit for bit, one tensor and one pass fewer).
Tensor addRelu(const Tensor& a, const Tensor& b);

// --- Reductions to a scalar (shape [])
// -----------------------------------------------------------------------------
Tensor sum(const Tensor& x);
Tensor mean(const Tensor& x);

// --- Matrix products
// ----------------------------------------------------------------------------------------------- op(a) *
// op(b) with op = transpose when ta / tb. Operands are 2-D [rows, cols] or batched 3-D [B, rows, cols]; a 2-D
// operand next to a 3-D one is shared by every batch entry. Result: [M, N] or [B, M, N].
Tensor matmul(const Tensor& a, const Tensor& b, bool ta = false, bool tb = false);

// Sum over tensors of the sum of squares of each, as a device scalar [] (no host synchronisation).
Tensor sumOfSquares(const std::vector<Tensor>& xs);

namespace detail {
// Converts a size to the int the kernels take, naming the op when it does not fit.
int toInt(std::int64_t v, const char* op);
}  // namespace detail

}  // namespace endodepth
