// Argmax-window disparity regression (RegressionHead._compute_low_res_disp / _compute_low_res_occ of the official
// STTR): per left pixel i of a row, a = argmax_j p[i, j] over the W right pixels (first maximum), the window
// a-1, a, a+1 (zero outside the row), norm = window mass; norm is replaced by 1 where the GT occlusion mask is set
// (training) or, without a mask, where norm < 0.1 (inference). disparity = scale * sum_k (w_k / norm) * max(i - k, 0),
// occlusion = 1 - norm. p is the transport plan [S, rows, ld] (rows = W + 1 and ld = W + 1 with dustbins; only the
// top-left W x W is read). One work-item per row; 1-D launches, local size 64.
#include "common.h"

typedef struct {
  int a;
  float w[3];
  float pos[3];
  float norm;
  int replaced;
} Window;

inline Window dr_window(__global const float* row, const int i, const int W, const int has_mask, const float mask) {
  Window r;
  int a = 0;
  float best = row[0];
  for (int j = 1; j < W; ++j) {
    if (row[j] > best) {
      best = row[j];
      a = j;
    }
  }
  r.a = a;
  for (int k = 0; k < 3; ++k) {
    const int j = a - 1 + k;
    const bool in = j >= 0 && j < W;
    r.w[k] = in ? row[j] : 0.0f;
    r.pos[k] = in ? (float)max(i - j, 0) : 0.0f;
  }
  const float norm = r.w[0] + r.w[1] + r.w[2];
  r.replaced = has_mask ? (mask != 0.0f) : (norm < 0.1f);
  r.norm = r.replaced ? 1.0f : norm;
  return r;
}

__kernel void disp_regress_fwd(__global const float* p, __global const float* occ_mask, const int has_mask,
                               __global float* disp, __global float* occ, const int S, const int W, const int rows,
                               const int ld, const float scale) {
  const int id = get_global_id(0);
  if (id >= S * W) return;
  const int s = id / W;
  const int i = id % W;
  const Window r = dr_window(p + ((size_t)s * rows + i) * ld, i, W, has_mask, has_mask ? occ_mask[id] : 0.0f);
  float d = 0.0f;
  for (int k = 0; k < 3; ++k) d += (r.w[k] / r.norm) * r.pos[k];
  disp[id] = d * scale;
  occ[id] = 1.0f - r.norm;
}

// dp for every row of p (dustbin rows and columns get 0), written with beta. Gradients flow through the gathered
// probabilities only (argmax is not differentiated; a replaced norm is a constant, as PyTorch's in-place fill).
__kernel void disp_regress_bwd(__global const float* p, __global const float* occ_mask, const int has_mask,
                               __global const float* gdisp, const int has_gd, __global const float* gocc,
                               const int has_go, const float beta, __global float* dp, const int S, const int W,
                               const int rows, const int ld, const float scale) {
  const int id = get_global_id(0);
  if (id >= S * rows) return;
  const int s = id / rows;
  const int i = id % rows;
  __global float* drow = dp + (size_t)id * ld;
  if (i >= W) {
    for (int j = 0; j < ld; ++j) ACCUMULATE(drow[j], beta, 0.0f);
    return;
  }
  const int o = s * W + i;
  const Window r = dr_window(p + (size_t)id * ld, i, W, has_mask, has_mask ? occ_mask[o] : 0.0f);
  float gw[3] = {0.0f, 0.0f, 0.0f};
  if (has_gd) {
    const float g = gdisp[o] * scale;
    float wp = 0.0f;
    for (int k = 0; k < 3; ++k) wp += r.w[k] * r.pos[k];
    const float dn = r.replaced ? 0.0f : -g * wp / (r.norm * r.norm);
    for (int k = 0; k < 3; ++k) gw[k] = g * r.pos[k] / r.norm + dn;
  }
  if (has_go && !r.replaced) {
    for (int k = 0; k < 3; ++k) gw[k] -= gocc[o];
  }
  for (int j = 0; j < ld; ++j) {
    const int k = j - (r.a - 1);
    const float v = (j < W && k >= 0 && k < 3) ? gw[k] : 0.0f;
    ACCUMULATE(drow[j], beta, v);
  }
}
