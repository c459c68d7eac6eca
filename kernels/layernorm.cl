// LayerNorm over the last dimension (torch.nn.LayerNorm(C), eps given, affine), forward and backward.
// One work-item per row for the row kernels; the parameter gradients are deterministic column sums.
#include "colsum.h"
#include "common.h"

// y = (x - mean) * rstd * gamma + beta per row; stores mean and rstd = 1 / sqrt(var + eps) (biased variance,
// two passes) for the backward.
__kernel void layernorm_fwd(__global const float* x, __global const float* gamma, __global const float* beta_p,
                            __global float* y, __global float* mean, __global float* rstd, const int rows,
                            const int cols, const float eps) {
  const int r = get_global_id(0);
  if (r >= rows) return;
  __global const float* xr = x + (size_t)r * cols;
  __global float* yr = y + (size_t)r * cols;
  float s = 0.0f;
  for (int c = 0; c < cols; ++c) s += xr[c];
  const float m = s / (float)cols;
  float v = 0.0f;
  for (int c = 0; c < cols; ++c) {
    const float d = xr[c] - m;
    v = fma(d, d, v);
  }
  const float rs = 1.0f / sqrt(v / (float)cols + eps);
  for (int c = 0; c < cols; ++c) yr[c] = fma((xr[c] - m) * rs, gamma[c], beta_p[c]);
  mean[r] = m;
  rstd[r] = rs;
}

// dx = rstd * (g*gamma - mean(g*gamma) - xhat * mean(g*gamma*xhat)), written with beta.
__kernel void layernorm_bwd_dx(__global const float* g, __global const float* x, __global const float* gamma,
                               __global const float* mean, __global const float* rstd, const float beta,
                               __global float* dx, const int rows, const int cols) {
  const int r = get_global_id(0);
  if (r >= rows) return;
  __global const float* xr = x + (size_t)r * cols;
  __global const float* gr = g + (size_t)r * cols;
  __global float* dr = dx + (size_t)r * cols;
  const float m = mean[r], rs = rstd[r];
  float a = 0.0f, b = 0.0f;
  for (int c = 0; c < cols; ++c) {
    const float gh = gr[c] * gamma[c];
    a += gh;
    b = fma(gh, (xr[c] - m) * rs, b);
  }
  a /= (float)cols;
  b /= (float)cols;
  for (int c = 0; c < cols; ++c) {
    const float xh = (xr[c] - m) * rs;
    ACCUMULATE(dr[c], beta, rs * (gr[c] * gamma[c] - a - xh * b));
  }
}

// First pass of dgamma = sum_r g * xhat and dbeta = sum_r g (finished by colsum_final).
__kernel void layernorm_bwd_params_partial(__global const float* g, __global const float* x,
                                           __global const float* mean, __global const float* rstd, const int rows,
                                           const int cols, __global float* pgamma, __global float* pbeta,
                                           const int nparts) {
  const int id = get_global_id(0);
  if (id >= cols * nparts) return;
  const int c = id % cols;
  const int p = id / cols;
  float ag = 0.0f, ab = 0.0f;
  for (int r = p; r < rows; r += nparts) {
    const float gv = g[(size_t)r * cols + c];
    ag = fma(gv, (x[(size_t)r * cols + c] - mean[r]) * rstd[r], ag);
    ab += gv;
  }
  pgamma[p * cols + c] = ag;
  pbeta[p * cols + c] = ab;
}

// layernorm_bwd_params_partial for cols % 16 == 0: 16 columns per work-item as float16 lanes (each lane the same
// sums in the same order: the same bits).
__kernel void layernorm_bwd_params_partial16(__global const float* g, __global const float* x,
                                             __global const float* mean, __global const float* rstd, const int rows,
                                             const int cols, __global float* pgamma, __global float* pbeta,
                                             const int nparts) {
  const int id = get_global_id(0);
  const int c16s = cols / 16;
  if (id >= c16s * nparts) return;
  const int c = id % c16s * 16;
  const int p = id / c16s;
  float16 ag = (float16)(0.0f), ab = (float16)(0.0f);
  for (int r = p; r < rows; r += nparts) {
    const float16 gv = vload16(0, g + (size_t)r * cols + c);
    ag = fma(gv, (vload16(0, x + (size_t)r * cols + c) - mean[r]) * rstd[r], ag);
    ab += gv;
  }
  vstore16(ag, 0, pgamma + p * cols + c);
  vstore16(ab, 0, pbeta + p * cols + c);
}

// The row kernels for cols % 16 == 0: one work-item per row, float16 vectors along it (lane partial sums finished by
// hsum16; otherwise the same formulas as layernorm_fwd / layernorm_bwd_dx).
__kernel void layernorm_fwd16(__global const float* x, __global const float* gamma, __global const float* beta_p,
                              __global float* y, __global float* mean, __global float* rstd, const int rows,
                              const int cols, const float eps) {
  const int r = get_global_id(0);
  if (r >= rows) return;
  __global const float* xr = x + (size_t)r * cols;
  __global float* yr = y + (size_t)r * cols;
  float16 sv = (float16)(0.0f);
  for (int c = 0; c < cols; c += 16) sv += vload16(0, xr + c);
  const float m = hsum16(sv) / (float)cols;
  float16 vv = (float16)(0.0f);
  for (int c = 0; c < cols; c += 16) {
    const float16 d = vload16(0, xr + c) - m;
    vv = fma(d, d, vv);
  }
  const float rs = 1.0f / sqrt(hsum16(vv) / (float)cols + eps);
  for (int c = 0; c < cols; c += 16)
    vstore16(fma((vload16(0, xr + c) - m) * rs, vload16(0, gamma + c), vload16(0, beta_p + c)), 0, yr + c);
  mean[r] = m;
  rstd[r] = rs;
}

__kernel void layernorm_bwd_dx16(__global const float* g, __global const float* x, __global const float* gamma,
                                 __global const float* mean, __global const float* rstd, const float beta,
                                 __global float* dx, const int rows, const int cols) {
  const int r = get_global_id(0);
  if (r >= rows) return;
  __global const float* xr = x + (size_t)r * cols;
  __global const float* gr = g + (size_t)r * cols;
  __global float* dr = dx + (size_t)r * cols;
  const float m = mean[r], rs = rstd[r];
  float16 av = (float16)(0.0f), bv = (float16)(0.0f);
  for (int c = 0; c < cols; c += 16) {
    const float16 gh = vload16(0, gr + c) * vload16(0, gamma + c);
    av += gh;
    bv = fma(gh, (vload16(0, xr + c) - m) * rs, bv);
  }
  const float a = hsum16(av) / (float)cols;
  const float b = hsum16(bv) / (float)cols;
  for (int c = 0; c < cols; c += 16) {
    const float16 xh = (vload16(0, xr + c) - m) * rs;
    const float16 v = rs * (vload16(0, gr + c) * vload16(0, gamma + c) - a - xh * b);
    vstore16(beta == 0.0f ? v : fma((float16)(beta), vload16(0, dr + c), v), 0, dr + c);
  }
}
