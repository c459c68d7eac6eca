// Linear layer y = x W^T + b (PyTorch's [out, in] weight layout). The products go through gemm.cl
// (runtime/gemm.h); this file holds the bias broadcast and the bias gradient (a deterministic column sum).
#include "colsum.h"
#include "common.h"

// y[yoff + i] = b[boff + i % cols] for i < n: every row of a row-major [n / cols, cols] matrix gets the bias; the
// product is then accumulated onto it (gemm with beta = 1; the "packed" GEMM adds the bias itself, gemmBias).
__kernel void bias_fill_rows(__global const float* b, const int boff, __global float* y, const int yoff, const int cols,
                             const int n) {
  const int i = get_global_id(0);
  if (i < n) y[yoff + i] = b[boff + i % cols];
}
