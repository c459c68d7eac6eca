// Losses of the specularity networks (loss/bce.h): element-wise binary cross-entropy on probabilities
// (PyTorch's F.binary_cross_entropy with reduction='none': logs clamped at -100, optional per-element weight) and
// element-wise absolute difference (the terms of an L1 loss). 1-D over n elements, fixed local size 64, every
// kernel guards i < n. Backward kernels take beta (0 overwrites, 1 accumulates).
#include "common.h"

// y = -w (t max(log p, -100) + (1 - t) max(log(1 - p), -100)); w = 1 when has_w == 0 (w is then not read).
__kernel void bce_fwd(__global const float* p, __global const float* t, __global const float* w,
                      const int has_w, __global float* y, const int n) {
  const int i = get_global_id(0);
  if (i >= n) return;
  const float lp = fmax(log(p[i]), -100.0f);
  const float lq = fmax(log(1.0f - p[i]), -100.0f);
  const float v = -(t[i] * lp + (1.0f - t[i]) * lq);
  y[i] = has_w ? w[i] * v : v;
}

// PyTorch's backward: dp = g w (p - t) / max(p (1 - p), 1e-12).
__kernel void bce_bwd(__global const float* g, __global const float* p, __global const float* t,
                      __global const float* w, const int has_w, const float beta, __global float* dp,
                      const int n) {
  const int i = get_global_id(0);
  if (i >= n) return;
  float v = g[i] * (p[i] - t[i]) / fmax(p[i] * (1.0f - p[i]), 1e-12f);
  if (has_w) v *= w[i];
  ACCUMULATE(dp[i], beta, v);
}

__kernel void abs_diff_fwd(__global const float* a, __global const float* b, __global float* y, const int n) {
  const int i = get_global_id(0);
  if (i < n) y[i] = fabs(a[i] - b[i]);
}

// d|a - b|/da = sign(a - b) (0 where a == b, as torch.sign); sgn = +1 for a, -1 for b.
__kernel void abs_diff_bwd(__global const float* g, __global const float* a, __global const float* b,
                           const float sgn, const float beta, __global float* d, const int n) {
  const int i = get_global_id(0);
  if (i >= n) return;
  const float diff = a[i] - b[i];
  const float s = diff > 0.0f ? 1.0f : (diff < 0.0f ? -1.0f : 0.0f);
  ACCUMULATE(d[i], beta, sgn * s * g[i]);
}
