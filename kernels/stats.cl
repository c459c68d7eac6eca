// Tensor-wide statistics: unbiased standard deviation (torch.std) and the masked mean, forward and backward.
// Deterministic two-pass reductions (no atomics): STATS_PARTIALS work-items each sum a fixed interleaved subset,
// then one work-item sums the partials in order.
#include "common.h"

#ifndef STATS_PARTIALS
#define STATS_PARTIALS 256  // the host passes the same value
#endif

// partials[p] = sum of x[i] for i = p, p + P, ...
__kernel void stats_sum_partial(__global const float* x, const int n, __global float* partials) {
  const int p = get_global_id(0);
  if (p >= STATS_PARTIALS) return;
  float acc = 0.0f;
  for (int i = p; i < n; i += STATS_PARTIALS) acc += x[i];
  partials[p] = acc;
}

// out[0] = sum(partials) / n (the mean).
__kernel void stats_mean_final(__global const float* partials, const int n, __global float* out) {
  if (get_global_id(0) != 0) return;
  float acc = 0.0f;
  for (int p = 0; p < STATS_PARTIALS; ++p) acc += partials[p];
  out[0] = acc / (float)n;
}

// partials[p] = sum of (x[i] - mean)^2 over the same subsets.
__kernel void stats_sqdev_partial(__global const float* x, const int n, __global const float* mean,
                                  __global float* partials) {
  const int p = get_global_id(0);
  if (p >= STATS_PARTIALS) return;
  const float m = mean[0];
  float acc = 0.0f;
  for (int i = p; i < n; i += STATS_PARTIALS) {
    const float d = x[i] - m;
    acc = fma(d, d, acc);
  }
  partials[p] = acc;
}

// out[0] = sqrt(sum(partials) / (n - 1)).
__kernel void stats_std_final(__global const float* partials, const int n, __global float* out) {
  if (get_global_id(0) != 0) return;
  float acc = 0.0f;
  for (int p = 0; p < STATS_PARTIALS; ++p) acc += partials[p];
  out[0] = sqrt(acc / (float)(n - 1));
}

// dx = g * (x - mean) / ((n - 1) * std), written with beta; 0 where std == 0 (PyTorch: NaN).
__kernel void stats_std_bwd(__global const float* x, __global const float* mean, __global const float* sd,
                            __global const float* g, const float beta, __global float* dx, const int n) {
  const int i = get_global_id(0);
  if (i >= n) return;
  const float s = sd[0];
  const float v = s > 0.0f ? g[0] * (x[i] - mean[0]) / ((float)(n - 1) * s) : 0.0f;
  ACCUMULATE(dx[i], beta, v);
}

// partials[p] = sum of x[i] where mask[i] != 0, partials[P + p] = the number of such i.
__kernel void stats_masked_partial(__global const float* x, __global const float* mask, const int n,
                                   __global float* partials) {
  const int p = get_global_id(0);
  if (p >= STATS_PARTIALS) return;
  float acc = 0.0f, cnt = 0.0f;
  for (int i = p; i < n; i += STATS_PARTIALS) {
    if (mask[i] != 0.0f) {
      acc += x[i];
      cnt += 1.0f;
    }
  }
  partials[p] = acc;
  partials[STATS_PARTIALS + p] = cnt;
}

// out[0] = masked sum / count (0 when the mask is empty); count[0] = the count, for the backward.
__kernel void stats_masked_final(__global const float* partials, __global float* out, __global float* count) {
  if (get_global_id(0) != 0) return;
  float acc = 0.0f, cnt = 0.0f;
  for (int p = 0; p < STATS_PARTIALS; ++p) {
    acc += partials[p];
    cnt += partials[STATS_PARTIALS + p];
  }
  out[0] = cnt > 0.0f ? acc / cnt : 0.0f;
  count[0] = cnt;
}

// dx = g / count where mask != 0, else 0 (all 0 when the mask is empty), written with beta.
__kernel void stats_masked_bwd(__global const float* mask, __global const float* count, __global const float* g,
                               const float beta, __global float* dx, const int n) {
  const int i = get_global_id(0);
  if (i >= n) return;
  const float c = count[0];
  const float v = (c > 0.0f && mask[i] != 0.0f) ? g[0] / c : 0.0f;
  ACCUMULATE(dx[i], beta, v);
}
