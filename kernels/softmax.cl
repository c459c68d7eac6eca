// Softmax along the last axis with an optional additive mask, and logsumexp along any axis; forward and backward.
// One work-item per row (softmax) or per output element (logsumexp); 1-D launches with local size 64.
#include "common.h"
#include "softmax_rows.h"

// rows of n; the mask (if has_mask) is [mask_rows, n], broadcast over the leading rows: row r uses mask row
// r % mask_rows.
__kernel void softmax_fwd(__global const float* x, __global const float* mask, const int has_mask,
                          const int mask_rows, __global float* y, const int rows, const int n) {
  const int r = get_global_id(0);
  if (r >= rows) return;
  __global const float* mr = has_mask ? mask + (size_t)(r % mask_rows) * n : 0;
  softmax_row(x + (size_t)r * n, mr, y + (size_t)r * n, n);
}

// dx = y * (g - sum_j y g), written with beta.
__kernel void softmax_bwd(__global const float* y, __global const float* g, const float beta, __global float* dx,
                          const int rows, const int n) {
  const int r = get_global_id(0);
  if (r >= rows) return;
  __global const float* yr = y + (size_t)r * n;
  __global const float* gr = g + (size_t)r * n;
  __global float* dr = dx + (size_t)r * n;
  const float d = row_dot(yr, gr, n);
  for (int j = 0; j < n; ++j) ACCUMULATE(dr[j], beta, yr[j] * (gr[j] - d));
}

// x viewed as [outer, n, inner]; out[o, k] = log sum_j exp(x[o, j, k]) as torch.logsumexp (max-shifted; an
// all -inf slice gives -inf, a +inf entry gives +inf).
__kernel void logsumexp_fwd(__global const float* x, __global float* out, const int outer, const int n,
                            const int inner) {
  const int id = get_global_id(0);
  if (id >= outer * inner) return;
  const int o = id / inner;
  const int k = id % inner;
  __global const float* xs = x + (size_t)o * n * inner + k;
  float m = -INFINITY;
  for (int j = 0; j < n; ++j) m = fmax(m, xs[j * inner]);
  const float shift = isinf(m) ? 0.0f : m;
  float s = 0.0f;
  for (int j = 0; j < n; ++j) s += exp(xs[j * inner] - shift);
  out[id] = log(s) + shift;
}

// dx[o, j, k] = g[o, k] * exp(x[o, j, k] - out[o, k]), written with beta; an all -inf slice gets 0 (PyTorch: NaN).
__kernel void logsumexp_bwd(__global const float* x, __global const float* out, __global const float* g,
                            const float beta, __global float* dx, const int outer, const int n, const int inner) {
  const int id = get_global_id(0);
  if (id >= outer * n * inner) return;
  const int k = id % inner;
  const int o = id / (n * inner);
  const int ok = o * inner + k;
  const float lse = out[ok];
  const float v = lse == -INFINITY ? 0.0f : g[ok] * exp(x[id] - lse);
  ACCUMULATE(dx[id], beta, v);
}
