// Deterministic full reductions in two passes, no atomics:
//   pass 1: REDUCE_PARTIALS work-items; work-item p sums x[p], x[p + P], x[p + 2P], ... in order
//   pass 2: one work-item sums the partials in order and scales the result
// The summation order depends only on n and REDUCE_PARTIALS, so results are the same bits on every run.
#include "common.h"

#ifndef REDUCE_PARTIALS
#define REDUCE_PARTIALS 256  // tuning parameter: number of first-pass partial sums (host passes the same value)
#endif

// partials[offset + p] for p < REDUCE_PARTIALS; `offset` lets several tensors share one partials buffer.
__kernel void sum_partial(__global const float* x, const int n, __global float* partials, const int offset) {
  const int p = get_global_id(0);
  if (p >= REDUCE_PARTIALS) return;
  float acc = 0.0f;
  for (int i = p; i < n; i += REDUCE_PARTIALS) acc += x[i];
  partials[offset + p] = acc;
}

// Sum of squares, the first pass of an L2 norm.
__kernel void sumsq_partial(__global const float* x, const int n, __global float* partials, const int offset) {
  const int p = get_global_id(0);
  if (p >= REDUCE_PARTIALS) return;
  float acc = 0.0f;
  for (int i = p; i < n; i += REDUCE_PARTIALS) acc = fma(x[i], x[i], acc);
  partials[offset + p] = acc;
}

// out[0] = scale * sum(partials[0..count)); launched with one work-item.
__kernel void sum_final(__global const float* partials, const int count, const float scale, __global float* out) {
  if (get_global_id(0) != 0) return;
  float acc = 0.0f;
  for (int i = 0; i < count; ++i) acc += partials[i];
  out[0] = scale * acc;
}

// Backward of y = scale * sum(x): dx = beta * dx + scale * g[0].
__kernel void sum_bwd(__global const float* g, const float scale, const float beta, __global float* dx, const int n) {
  const int i = get_global_id(0);
  if (i < n) ACCUMULATE(dx[i], beta, scale * g[0]);
}
