// Affine maps of a tensor by device scalars (the context adjustment layer's disparity normalisation by the
// tensor-wide mean and standard deviation), forward and backward.
// mode 0: y = (x - m) / s; mode 1: y = x s + m.
#include "common.h"

__kernel void scalar_affine_fwd(__global const float* x, __global const float* m, __global const float* s,
                                __global float* y, const int n, const int mode) {
  const int i = get_global_id(0);
  if (i >= n) return;
  const float mv = m[0], sv = s[0];
  y[i] = mode == 0 ? (x[i] - mv) / sv : fma(x[i], sv, mv);
}

// dx = g / s (mode 0) or g s (mode 1), written with beta.
__kernel void scalar_affine_bwd_x(__global const float* g, __global const float* s, const float beta,
                                  __global float* dx, const int n, const int mode) {
  const int i = get_global_id(0);
  if (i >= n) return;
  const float sv = s[0];
  const float v = mode == 0 ? g[i] / sv : g[i] * sv;
  ACCUMULATE(dx[i], beta, v);
}

// From sg = sum(g) and sq = sum(g q) (q = y in mode 0, x in mode 1): dm = -sg / s, ds = -sq / s (mode 0);
// dm = sg, ds = sq (mode 1). A negative beta skips that output.
__kernel void scalar_affine_bwd_scalars(__global const float* sg, __global const float* sq,
                                        __global const float* s, const float beta_m, __global float* dm,
                                        const float beta_s, __global float* ds, const int mode) {
  if (get_global_id(0) != 0) return;
  const float sv = s[0];
  const float vm = mode == 0 ? -sg[0] / sv : sg[0];
  const float vs = mode == 0 ? -sq[0] / sv : sq[0];
  if (beta_m >= 0.0f) ACCUMULATE(dm[0], beta_m, vm);
  if (beta_s >= 0.0f) ACCUMULATE(ds[0], beta_s, vs);
}
