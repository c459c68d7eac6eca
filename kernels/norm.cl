// BatchNorm2d with the current batch's statistics (STTR-light normalises with them in training and inference),
// forward and exact backward. x is [N, C, HW]; per channel c over the M = N * HW values:
//   mean = sum x / M,  var = sum (x - mean)^2 / M (biased, two passes),  invstd = 1 / sqrt(var + eps),
//   xhat = (x - mean) * invstd,  y = weight * xhat + bias.
// Backward (dy given):
//   dbias = sum dy,  dweight = sum dy * xhat,
//   dx = weight * invstd * (dy - sum(dy) / M - xhat * sum(dy * xhat) / M).
// Per-channel sums use one work-group of CNN_GROUP work-items per channel in a fixed order (no atomics).
#include "common.h"
#include "cnn_common.h"

__kernel void bn_stats(__global const float* x, const int N, const int C, const int HW, const float eps,
                       __global float* mean, __global float* invstd) {
  __local float s[CNN_GROUP];
  const int c = get_group_id(0);
  const int l = get_local_id(0);
  const float inv_m = 1.0f / ((float)N * (float)HW);
  const float mu = channel_sum_of(s, x, N, C, HW, c) * inv_m;
  float acc = 0.0f;
  for (int n = 0; n < N; ++n) {
    __global const float* p = x + ((long)n * C + c) * HW;
    for (int i = l; i < HW; i += CNN_GROUP) {
      const float d = p[i] - mu;
      acc = fma(d, d, acc);
    }
  }
  const float var = group_sum(s, acc) * inv_m;
  if (l == 0) {
    mean[c] = mu;
    invstd[c] = 1.0f / sqrt(var + eps);
  }
}

// Row segments over the N * C rows of HW values.
__kernel void bn_fwd(__global const float* x, __global const float* mean, __global const float* invstd,
                     __global const float* weight, __global const float* bias, const int affine, const int relu,
                     const int C, const int HW, __global float* y, const int rows) {
  int b, e;
  const int nc = seg_row((int)get_global_id(0), rows, HW, &b, &e);
  if (nc < 0) return;
  const int c = nc % C;
  const float mu = mean[c];
  const float is = invstd[c];
  const float w = affine ? weight[c] : 1.0f;
  const float bb = affine ? bias[c] : 0.0f;
  __global const float* xp = x + (long)nc * HW;
  __global float* yp = y + (long)nc * HW;
  // Uniform branches outside the loops, so that PoCL vectorises each loop.
  if (relu) {
    for (int i = b; i < e; ++i) yp[i] = fmax(fma(w, (xp[i] - mu) * is, bb), 0.0f);
  } else {
    for (int i = b; i < e; ++i) yp[i] = fma(w, (xp[i] - mu) * is, bb);
  }
}

// The gradient reaching the normalised value: dy, or with the fused ReLU dy where the forward's output was
// positive (the pre-activation recomputed exactly as bn_fwd computes it), else 0, as relu_bwd.
inline float bn_relu_grad(const float dy, const float xh, const float w, const float bb, const int affine,
                          const int relu) {
  if (!relu) return dy;
  const float v = affine ? fma(w, xh, bb) : xh;
  return v > 0.0f ? dy : 0.0f;
}

// sums[c] = sum dy, sums[C + c] = sum dy * xhat (dy after the fused ReLU's mask); with want_w / want_b also
// dweight / dbias (beta each).
__kernel void bn_bwd_reduce(__global const float* dy, __global const float* x, __global const float* mean,
                            __global const float* invstd, __global const float* weight,
                            __global const float* bias, const int affine, const int relu, const int N,
                            const int C, const int HW, __global float* sums, const int want_w, const float beta_w,
                            __global float* dweight, const int want_b, const float beta_b, __global float* dbias) {
  __local float s[CNN_GROUP];
  const int c = get_group_id(0);
  const int l = get_local_id(0);
  const float mu = mean[c];
  const float is = invstd[c];
  const float w = affine ? weight[c] : 1.0f;
  const float bb = affine ? bias[c] : 0.0f;
  float a = 0.0f, b = 0.0f;
  for (int n = 0; n < N; ++n) {
    const long base = ((long)n * C + c) * HW;
    for (int i = l; i < HW; i += CNN_GROUP) {
      const float xh = (x[base + i] - mu) * is;
      const float g = bn_relu_grad(dy[base + i], xh, w, bb, affine, relu);
      a += g;
      b = fma(g, xh, b);
    }
  }
  const float sa = group_sum(s, a);
  const float sb = group_sum(s, b);
  if (l == 0) {
    sums[c] = sa;
    sums[C + c] = sb;
    if (want_b) ACCUMULATE(dbias[c], beta_b, sa);
    if (want_w) ACCUMULATE(dweight[c], beta_w, sb);
  }
}

// Row segments over the N * C rows of HW values.
__kernel void bn_bwd_input(__global const float* dy, __global const float* x, __global const float* mean,
                           __global const float* invstd, __global const float* weight, __global const float* bias,
                           const int affine, const int relu, __global const float* sums, const int N, const int C,
                           const int HW, const float beta, __global float* dx, const int rows) {
  int b, e;
  const int nc = seg_row((int)get_global_id(0), rows, HW, &b, &e);
  if (nc < 0) return;
  const int c = nc % C;
  const float inv_m = 1.0f / ((float)N * (float)HW);
  const float mu = mean[c];
  const float is = invstd[c];
  const float w = affine ? weight[c] : 1.0f;
  const float bb = affine ? bias[c] : 0.0f;
  const float f = affine ? w * is : is;
  const float mean_dy = sums[c] * inv_m;
  const float mean_dyxh = sums[C + c] * inv_m;
  const long base = (long)nc * HW;
  for (int i = b; i < e; ++i) {
    const float xh = (x[base + i] - mu) * is;
    const float g = bn_relu_grad(dy[base + i], xh, w, bb, affine, relu);
    ACCUMULATE(dx[base + i], beta, f * (g - mean_dy - xh * mean_dyxh));
  }
}
