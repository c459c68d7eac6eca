// Deterministic column sums of a row-major matrix (bias and affine-parameter gradients), in two passes:
//   colsum_partial: work-item (p, c) sums rows p, p + P, p + 2P, ... of column c (P = nparts partials);
//   colsum_final:   work-item c sums the P partials in order and writes out[c] with beta (see ACCUMULATE).
// The order depends only on the sizes, so results are the same bits on every run. 1-D launches, local size 64.
#ifndef ENDODEPTH_COLSUM_H
#define ENDODEPTH_COLSUM_H

#include "common.h"

__kernel void colsum_partial(__global const float* x, const int xoff, const int rows, const int cols, const int ldx,
                             __global float* partials, const int nparts) {
  const int id = get_global_id(0);
  if (id >= cols * nparts) return;
  const int c = id % cols;
  const int p = id / cols;
  __global const float* col = x + xoff + c;
  float acc = 0.0f;
  for (int r = p; r < rows; r += nparts) acc += col[r * ldx];
  partials[p * cols + c] = acc;
}

// colsum_partial for cols % 16 == 0: work-item (p, c16) does columns 16 c16 .. 16 c16 + 15 as one float16 (each
// lane sums its column's rows in the same order as colsum_partial: the same bits, with vector loads).
__kernel void colsum_partial16(__global const float* x, const int xoff, const int rows, const int cols,
                               const int ldx, __global float* partials, const int nparts) {
  const int id = get_global_id(0);
  const int c16s = cols / 16;
  if (id >= c16s * nparts) return;
  const int c = id % c16s * 16;
  const int p = id / c16s;
  __global const float* col = x + xoff + c;
  float16 acc = (float16)(0.0f);
  for (int r = p; r < rows; r += nparts) acc += vload16(0, col + (size_t)r * ldx);
  vstore16(acc, 0, partials + p * cols + c);
}

__kernel void colsum_final(__global const float* partials, const int cols, const int nparts, const float beta,
                           __global float* out, const int ooff) {
  const int c = get_global_id(0);
  if (c >= cols) return;
  float acc = 0.0f;
  for (int p = 0; p < nparts; ++p) acc += partials[p * cols + c];
  ACCUMULATE(out[ooff + c], beta, acc);
}

#endif
