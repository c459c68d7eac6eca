// Layout ops: permute (up to 4-D, as a copy) and gather along the last axis, forward and backward.
#include "common.h"

// out[o0, o1, o2, o3] = x[...] with x's element at sum_i o_i * xs[i], xs = x's strides permuted to the output's
// dimension order. One work-item per output element (1-D, fixed local size 64). Backward is the same kernel with
// the inverse permutation and beta (0 overwrite, 1 accumulate).
__kernel void permute4(__global const float* x, __global float* out, const int n, const int d1, const int d2,
                       const int d3, const int xs0, const int xs1, const int xs2, const int xs3, const float beta) {
  const int i = get_global_id(0);
  if (i >= n) return;
  int r = i;
  const int o3 = r % d3;
  r /= d3;
  const int o2 = r % d2;
  r /= d2;
  const int o1 = r % d1;
  const int o0 = r / d1;
  ACCUMULATE(out[i], beta, x[o0 * xs0 + o1 * xs1 + o2 * xs2 + o3 * xs3]);
}

// out[r, m] = x[r, idx[r, m]] (0 outside [0, N)). Global size R * M.
__kernel void gather_last_fwd(__global const float* x, __global const float* idx, __global float* out, const int R,
                              const int N, const int M) {
  const int i = get_global_id(0);
  if (i >= R * M) return;
  const int r = i / M;
  const int j = (int)idx[i];
  out[i] = (j >= 0 && j < N) ? x[r * N + j] : 0.0f;
}

// dx[r, n] = beta * dx[r, n] + sum over m (in order) with idx[r, m] == n of g[r, m]. Global size R * N.
__kernel void gather_last_bwd(__global const float* g, __global const float* idx, __global float* dx, const int R,
                              const int N, const int M, const float beta) {
  const int i = get_global_id(0);
  if (i >= R * N) return;
  const int r = i / N;
  const int n = i % N;
  __global const float* ir = idx + r * M;
  __global const float* gr = g + r * M;
  float acc = 0.0f;
  for (int m = 0; m < M; ++m) acc += ((int)ir[m] == n) ? gr[m] : 0.0f;
  ACCUMULATE(dx[i], beta, acc);
}
