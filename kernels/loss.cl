// Losses and metrics: deterministic row sums, STTR's losses (rr with 1-D linear sampling and dustbins, SmoothL1 on
// low-res and full-res disparity, occlusion binary entropy) forward and backward, and the evaluation metrics.
//
// Every loss is a masked mean: a term kernel writes per-pixel values and counts as rows of a [R, n] buffer, the row
// sums are taken in two fixed-order passes (no atomics), and a one-work-item kernel forms the means. Backward
// kernels are gathers: each work-item writes the gradient of the element it owns.
#include "common.h"

#ifndef ROWS_PARTIALS
#define ROWS_PARTIALS 256  // first-pass partial sums per row (the host passes the same value)
#endif

// partials[r * ROWS_PARTIALS + p] = sum_{k} x[r * n + p + k * ROWS_PARTIALS]; global size rows * ROWS_PARTIALS.
__kernel void rows_partial(__global const float* x, const int rows, const int n, __global float* partials) {
  const int gid = get_global_id(0);
  if (gid >= rows * ROWS_PARTIALS) return;
  const int r = gid / ROWS_PARTIALS, p = gid - r * ROWS_PARTIALS;
  __global const float* row = x + (long)r * n;
  float acc = 0.0f;
  for (int i = p; i < n; i += ROWS_PARTIALS) acc += row[i];
  partials[gid] = acc;
}

// out[r] = sum of the row's partials in order; one work-item per row.
__kernel void rows_final(__global const float* partials, const int rows, __global float* out) {
  const int r = get_global_id(0);
  if (r >= rows) return;
  float acc = 0.0f;
  for (int p = 0; p < ROWS_PARTIALS; ++p) acc += partials[r * ROWS_PARTIALS + p];
  out[r] = acc;
}

inline int disp_valid(const float d, const float max_disp) {
  return isfinite(d) && d > 0.0f && (max_disp <= 0.0f || d < max_disp);
}

// --- STTR losses ----------------------------------------------------------------------------------------------------
//
// Shapes: attn [N, h, w+1, w+1] (optimal-transport matching probabilities, last row/column the dustbins), disp_low
// [N, h, w], disp / occ / gt / occ_l / occ_r [N, H, W], with h = ceil(H / s), w = ceil(W / s) and s the
// downsampling (4). Low-res pixel (i, j) sits at full-res (s i, s j).

// Validity indicator rows [N, H*W] (for the per-sample valid counts).
__kernel void sttr_valid(__global const float* gt, const int n, const float max_disp, __global float* out) {
  const int i = get_global_id(0);
  if (i < n) out[i] = disp_valid(gt[i], max_disp) ? 1.0f : 0.0f;
}

// rr response at GT: target t = (s j - gt) / s, l = clamp(floor t), r = clamp(ceil t), wr = t - l, wl = 1 - wr
// (as torch_1d_sample of the official code: linear inside, the edge value outside).
inline void rr_sample(const float t, const int w, int* il, int* ir, float* wl, float* wr) {
  *il = clamp((int)floor(t), 0, w - 1);
  *ir = clamp((int)ceil(t), 0, w - 1);
  *wr = t - (float)(*il);
  *wl = 1.0f - *wr;
}

#define STTR_ROWS 8
#define STTR_EPS 1e-6f

inline float smooth_l1(const float x) {
  const float a = fabs(x);
  return a < 1.0f ? 0.5f * x * x : a - 0.5f;
}

// terms rows (each N*H*W): 0 rr sum, 1 rr count, 2 l1_raw sum, 3 l1_raw count, 4 l1 sum, 5 l1 count,
// 6 occ_be sum, 7 occ_be count. Samples whose GT has no valid pixel (counts[b] == 0) contribute nothing.
__kernel void sttr_terms(__global const float* attn, __global const float* disp_low, __global const float* disp,
                         __global const float* occ, __global const float* gt, __global const float* occ_l,
                         __global const float* occ_r, __global const float* counts, const int B, const int H,
                         const int W, const int h, const int w, const int s, const float max_disp,
                         __global float* terms) {
  const int i = get_global_id(0);
  const int HW = H * W, n = B * HW;
  if (i >= n) return;
  const int b = i / HW, r = i - b * HW, y = r / W, x = r - y * W;
  float t[STTR_ROWS];
  for (int k = 0; k < STTR_ROWS; ++k) t[k] = 0.0f;
  if (counts[b] > 0.0f) {
    const float g = gt[i];
    const int valid = disp_valid(g, max_disp);
    const int ol = occ_l[i] != 0.0f;
    // full resolution
    if (valid) {
      t[4] = smooth_l1(disp[i] - g);
      t[5] = 1.0f;
      t[6] += -log(1.0f - occ[i] + STTR_EPS);
      t[7] += 1.0f;
    }
    if (ol) {
      t[6] += -log(occ[i] + STTR_EPS);
      t[7] += 1.0f;
    }
    // low resolution
    if (y % s == 0 && x % s == 0) {
      const int li = y / s, lj = x / s;
      const int W1 = w + 1;
      __global const float* row = attn + ((long)(b * h + li) * W1 + lj) * W1;  // attn[b, li, lj, :]
      if (valid) {
        int il, ir;
        float wl, wr;
        rr_sample(((float)x - g) / (float)s, w, &il, &ir, &wl, &wr);
        t[0] += -log(row[il] * wl + row[ir] * wr + STTR_EPS);
        t[1] += 1.0f;
        t[2] = smooth_l1(disp_low[(b * h + li) * w + lj] - g);
        t[3] = 1.0f;
      }
      if (ol) {  // left pixel occluded: matched to the right dustbin (last column)
        t[0] += -log(row[w] + STTR_EPS);
        t[1] += 1.0f;
      }
      if (occ_r[i] != 0.0f) {  // right pixel occluded: matched to the left dustbin (last row), attn[b, li, w, lj]
        t[0] += -log(attn[((long)(b * h + li) * W1 + w) * W1 + lj] + STTR_EPS);
        t[1] += 1.0f;
      }
    }
  }
  for (int k = 0; k < STTR_ROWS; ++k) terms[(long)k * n + i] = t[k];
}

// sums: the 8 row sums. out = [rr, l1_raw, l1, occ_be] (0 for an empty set); total = sum of weight_k * out_k.
// stats = [rr count, l1_raw count, l1 count, occ_be count].
__kernel void sttr_finalize(__global const float* sums, const float w_rr, const float w_l1_raw, const float w_l1,
                            const float w_occ, __global float* rr, __global float* l1_raw, __global float* l1,
                            __global float* occ_be, __global float* total, __global float* stats) {
  if (get_global_id(0) != 0) return;
  float v[4];
  for (int k = 0; k < 4; ++k) {
    v[k] = sums[2 * k + 1] > 0.0f ? sums[2 * k] / sums[2 * k + 1] : 0.0f;
    stats[k] = sums[2 * k + 1];
  }
  rr[0] = v[0];
  l1_raw[0] = v[1];
  l1[0] = v[2];
  occ_be[0] = v[3];
  total[0] = w_rr * v[0] + w_l1_raw * v[1] + w_l1 * v[2] + w_occ * v[3];
}

// wts[k] = (upstream gradient of loss k + weight_k * upstream of total) / count_k (0 for an empty set).
__kernel void sttr_bwd_weights(__global const float* g_rr, __global const float* g_l1_raw,
                               __global const float* g_l1, __global const float* g_occ,
                               __global const float* g_total, __global const float* stats, const float w_rr,
                               const float w_l1_raw, const float w_l1, const float w_occ, __global float* wts) {
  if (get_global_id(0) != 0) return;
  const float g[4] = {g_rr[0] + w_rr * g_total[0], g_l1_raw[0] + w_l1_raw * g_total[0],
                      g_l1[0] + w_l1 * g_total[0], g_occ[0] + w_occ * g_total[0]};
  for (int k = 0; k < 4; ++k) wts[k] = stats[k] > 0.0f ? g[k] / stats[k] : 0.0f;
}

// Gradient of rr w.r.t. attn, one work-item per attn element (b, li, jl, jr) of [N, h, w+1, w+1].
__kernel void sttr_bwd_attn(__global const float* attn, __global const float* gt, __global const float* occ_l,
                            __global const float* occ_r, __global const float* counts, __global const float* wts,
                            const int B, const int H, const int W, const int h, const int w, const int s,
                            const float max_disp, const float beta, __global float* dattn) {
  const int W1 = w + 1;
  const int e = get_global_id(0);
  if (e >= B * h * W1 * W1) return;
  const int jr = e % W1, jl = (e / W1) % W1, li = (e / (W1 * W1)) % h, b = e / (W1 * W1 * h);
  float v = 0.0f;
  if (counts[b] > 0.0f) {
    const int y = li * s;
    if (jl < w && jr < w) {
      const int i = (b * H + y) * W + jl * s;
      const float g = gt[i];
      if (disp_valid(g, max_disp)) {
        int il, ir;
        float wl, wr;
        rr_sample(((float)(jl * s) - g) / (float)s, w, &il, &ir, &wl, &wr);
        __global const float* row = attn + (long)(e - jr);
        const float dr = -wts[0] / (row[il] * wl + row[ir] * wr + STTR_EPS);
        v = dr * ((jr == il ? wl : 0.0f) + (jr == ir ? wr : 0.0f));
      }
    } else if (jl < w && jr == w) {
      const int i = (b * H + y) * W + jl * s;
      if (occ_l[i] != 0.0f) v = -wts[0] / (attn[e] + STTR_EPS);
    } else if (jl == w && jr < w) {
      const int i = (b * H + y) * W + jr * s;
      if (occ_r[i] != 0.0f) v = -wts[0] / (attn[e] + STTR_EPS);
    }
  }
  ACCUMULATE(dattn[e], beta, v);
}

// SmoothL1 (beta 1) derivative, as torch: x for |x| <= 1, else sign(x).
inline float smooth_l1_grad(const float x) { return clamp(x, -1.0f, 1.0f); }

// Gradient w.r.t. disp_low [N, h, w].
__kernel void sttr_bwd_disp_low(__global const float* disp_low, __global const float* gt,
                                __global const float* counts, __global const float* wts, const int B, const int H,
                                const int W, const int h, const int w, const int s, const float max_disp,
                                const float beta, __global float* ddl) {
  const int e = get_global_id(0);
  if (e >= B * h * w) return;
  const int lj = e % w, li = (e / w) % h, b = e / (w * h);
  float v = 0.0f;
  if (counts[b] > 0.0f) {
    const float g = gt[(b * H + li * s) * W + lj * s];
    if (disp_valid(g, max_disp)) v = wts[1] * smooth_l1_grad(disp_low[e] - g);
  }
  ACCUMULATE(ddl[e], beta, v);
}

// Gradients w.r.t. disp and occ [N, H, W]; write_d / write_o pick which.
__kernel void sttr_bwd_full(__global const float* disp, __global const float* occ, __global const float* gt,
                            __global const float* occ_l, __global const float* counts, __global const float* wts,
                            const int B, const int HW, const float max_disp, const int write_d, const float beta_d,
                            __global float* dd, const int write_o, const float beta_o, __global float* dO) {
  const int i = get_global_id(0);
  if (i >= B * HW) return;
  const int b = i / HW;
  float vd = 0.0f, vo = 0.0f;
  if (counts[b] > 0.0f) {
    const float g = gt[i];
    if (disp_valid(g, max_disp)) {
      vd = wts[2] * smooth_l1_grad(disp[i] - g);
      vo += wts[3] / (1.0f - occ[i] + STTR_EPS);
    }
    if (occ_l[i] != 0.0f) vo -= wts[3] / (occ[i] + STTR_EPS);
  }
  if (write_d) ACCUMULATE(dd[i], beta_d, vd);
  if (write_o) ACCUMULATE(dO[i], beta_o, vo);
}

// --- metrics --------------------------------------------------------------------------------------------------------

// Depth rows [4, n]: 0 evaluated (GT valid, <= cap if cap > 0, prediction finite), 1 |e|, 2 e^2,
// 3 GT valid but prediction non-finite (excluded and counted).
__kernel void metrics_depth(__global const float* pred, __global const float* gt, const int n, const float cap,
                            __global float* rows) {
  const int i = get_global_id(0);
  if (i >= n) return;
  const float g = gt[i], p = pred[i];
  const int valid = isfinite(g) && g > 0.0f && (cap <= 0.0f || g <= cap);
  const int ok = valid && isfinite(p);
  const float e = ok ? p - g : 0.0f;
  rows[i] = ok ? 1.0f : 0.0f;
  rows[n + i] = fabs(e);
  rows[2 * n + i] = e * e;
  rows[3 * n + i] = (valid && !ok) ? 1.0f : 0.0f;
}

// Disparity rows [8, n]: 0 evaluated (GT valid, < max_disp if > 0, not occluded, prediction finite), 1 |e|,
// 2 |e| > threshold, 3-6 occlusion IoU terms of the official STTR code (inter_occ, union_occ, inter_noc,
// union_noc, with invalid = not (GT valid and not occluded)), 7 GT valid but prediction non-finite.
__kernel void metrics_disp(__global const float* pred, __global const float* gt, __global const float* occ_pred,
                           __global const float* occ_mask, const int n, const float max_disp,
                           const float threshold, const int has_occ, __global float* rows) {
  const int i = get_global_id(0);
  if (i >= n) return;
  const float g = gt[i], p = pred[i];
  const int occ = has_occ && occ_mask[i] != 0.0f;
  const int valid = disp_valid(g, max_disp) && !occ;
  const int ok = valid && isfinite(p);
  const float e = ok ? fabs(p - g) : 0.0f;
  rows[i] = ok ? 1.0f : 0.0f;
  rows[n + i] = e;
  rows[2 * n + i] = (ok && e > threshold) ? 1.0f : 0.0f;
  float io = 0.0f, uo = 0.0f, in = 0.0f, un = 0.0f;
  if (has_occ) {
    const int pm = occ_pred[i] > 0.5f;
    io = (pm && occ) ? 1.0f : 0.0f;
    uo = ((pm && valid) || occ) ? 1.0f : 0.0f;
    in = (!pm && valid) ? 1.0f : 0.0f;
    un = ((!pm && occ) || valid) ? 1.0f : 0.0f;
  }
  rows[3 * n + i] = io;
  rows[4 * n + i] = uo;
  rows[5 * n + i] = in;
  rows[6 * n + i] = un;
  rows[7 * n + i] = (valid && !ok) ? 1.0f : 0.0f;
}
