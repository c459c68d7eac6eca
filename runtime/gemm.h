// The GEMM entry point every product-shaped op uses (matmul, linear, conv2d via im2col, attention).
//
//   C[b] = alpha * A[b] * B[b] + beta * C[b]       for b < batch,
//
// with strided operands: element (r, c) of A[b] is a.buf[a.offset + b * a.batch_stride + r * a.row_stride +
// c * a.col_stride], likewise B; C[b] is row-major with leading dimension ldc. beta == 0 overwrites C (which
// may hold garbage). A transposed operand is just a view with swapped strides.
#pragma once

#include "runtime/cl.h"
#include "runtime/tensor.h"

namespace endodepth {

struct GemmOperand {
  const cl::Buffer* buf = nullptr;
  int offset = 0;
  int batch_stride = 0;  // 0: the same matrix for every batch entry
  int row_stride = 0;
  int col_stride = 0;

  // A row-major [rows, cols] matrix at `offset` (batch_stride = rows * cols when batched), optionally
  // transposed.
  static GemmOperand rowMajor(const cl::Buffer& buf, int rows, int cols, bool transposed = false,
                              bool batched = false, int offset = 0);
  GemmOperand transposed() const;
};

struct GemmOutput {
  const cl::Buffer* buf = nullptr;
  int offset = 0;
  int batch_stride = 0;  // 0: every batch entry's product is summed into the same C (see below)
  int ldc = 0;
};

// Queues the product. With c.batch_stride == 0 and batch > 1 the batch entries' products are summed in order
// into C (the gradient of an operand shared across the batch); the sum is formed first and added to C in one
// rounding.
void gemm(int batch, int M, int N, int K, float alpha, const GemmOperand& a, const GemmOperand& b, float beta,
          const GemmOutput& c);

// C[b] = alpha * A[b] * B[b] + bias, bias[bias_offset + n] (n < N) added to every row, C overwritten
// (c.batch_stride != 0 or batch == 1): the same values as filling C with the bias and gemm() with beta 1, without
// the fill pass on the "packed" variant (the other variants fill first).
void gemmBias(int batch, int M, int N, int K, float alpha, const GemmOperand& a, const GemmOperand& b,
              const cl::Buffer& bias, int bias_offset, const GemmOutput& c);

}  // namespace endodepth
