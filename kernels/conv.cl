// Convolution family: im2col / col2im (the data movement around the GEMM of conv2d and conv-transpose2d), bias
// add and per-channel bias gradient, and weight-norm folding, forward and backward side by side.
//
// Geometry (per image): an input plane H x W, kernel kh x kw, stride sh x sw, zero padding ph x pw, output grid
// Ho x Wo with Ho = (H + 2 ph - kh) / sh + 1. The column matrix of image n is [C * kh * kw, Ho * Wo], row
// r = (c * kh + ky) * kw + kx, column p = oy * Wo + ox, holding x[c][oy * sh - ph + ky][ox * sw - pw + kx] (0 outside).
// conv2d:            out[n] = W [Cout, C kh kw] * col[n]                    (GEMM)
// conv2d dx:         dcol[n] = W^T * G[n], then col2im (gather, no atomics)
// conv-transpose2d:  col[n] = W^T * x[n], then col2im onto the larger plane (the same data movement)
#include "common.h"
#include "cnn_common.h"

// Row segments (cnn_common.h) over the rows (n, r, oy) of the column matrices, each Wo long: reads one input row
// (stride sw), writes contiguously.
__kernel void im2col(__global const float* x, const int C, const int H, const int W, const int kh, const int kw,
                     const int sh, const int sw, const int ph, const int pw, const int Ho, const int Wo,
                     __global float* col, const int rows) {
  int b, e;
  const int q = seg_row((int)get_global_id(0), rows, Wo, &b, &e);
  if (q < 0) return;
  const int oy = q % Ho;
  const int nr = q / Ho;  // n * K + r
  const int K = C * kh * kw;
  const int r = nr % K;
  const int n = nr / K;
  const int kx = r % kw;
  const int ky = (r / kw) % kh;
  const int c = r / (kw * kh);
  const int iy = oy * sh - ph + ky;
  __global float* out = col + (long)q * Wo;
  if (iy < 0 || iy >= H) {
    for (int ox = b; ox < e; ++ox) out[ox] = 0.0f;
    return;
  }
  __global const float* in = x + (((long)n * C + c) * H + iy) * W;
  for (int ox = b; ox < e; ++ox) {
    const int ix = ox * sw - pw + kx;
    out[ox] = (ix >= 0 && ix < W) ? in[ix] : 0.0f;
  }
}

// im2col straight into the packed B panels of kernels/gemm_packed.cl (runtime/gemm_packed.h), so that the GEMM
// needs no packing pass: panels[n][nt][r][j] = col[n][r][nt * nr + j] (r < Kp, j < nr). Each work-item takes a
// segment of CNN_SEG output pixels of one row oy and one column-matrix row r, split into the runs that stay inside
// one panel. r varies fastest between work-items, so a work-group writes consecutive rows of the same panels
// (contiguous memory). items = N * Ho * ceil(Wo / CNN_SEG) * K. The padding (rows r >= K, pixels >= Ho Wo) is not
// written here: the host zero-fills the panels first when they have any.
__kernel void im2col_panel(__global const float* x, const int C, const int H, const int W, const int kh,
                           const int kw, const int sh, const int sw, const int ph, const int pw, const int Ho,
                           const int Wo, const int Kp, const int Nt, const int nr, __global float* panels,
                           const int items) {
  const int q = get_global_id(0);
  if (q >= items) return;
  const int K = C * kh * kw;
  const int segs = (Wo + CNN_SEG - 1) / CNN_SEG;
  const int r = q % K;
  const int t = q / K;
  const int sg = t % segs;
  const int t2 = t / segs;
  const int oy = t2 % Ho;
  const int n = t2 / Ho;
  const int b = sg * CNN_SEG, e = min(b + CNN_SEG, Wo);
  const int kx = r % kw;
  const int ky = (r / kw) % kh;
  const int c = r / (kw * kh);
  const int iy = oy * sh - ph + ky;
  const bool row_in = iy >= 0 && iy < H;
  __global const float* in = x + (((long)n * C + c) * H + (row_in ? iy : 0)) * W;
  __global float* base = panels + ((long)n * Nt * Kp + r) * nr;
  int ox = b;
  while (ox < e) {
    const int p = oy * Wo + ox;
    const int nt = p / nr, j0 = p - nt * nr;
    const int len = min(e - ox, nr - j0);
    __global float* out = base + (long)nt * Kp * nr + j0 - ox;  // out[ox'] for ox' in [ox, ox + len)
    if (!row_in) {
      for (int o = ox; o < ox + len; ++o) out[o] = 0.0f;
    } else {
      for (int o = ox; o < ox + len; ++o) {
        const int ix = o * sw - pw + kx;
        out[o] = (ix >= 0 && ix < W) ? in[ix] : 0.0f;
      }
    }
    ox += len;
  }
}

// wf[ci][co][ky][kx] = w[co][ci][kh - 1 - ky][kw - 1 - kx]: the kernel of the stride-1 input gradient as a
// correlation of the output gradient. n = Cout * Cin * kh * kw.
__kernel void conv_weight_flip(__global const float* w, const int Cout, const int Cin, const int kh, const int kw,
                               __global float* wf, const int n) {
  const int i = get_global_id(0);
  if (i >= n) return;
  const int kx = i % kw;
  int t = i / kw;
  const int ky = t % kh;
  t /= kh;
  const int co = t % Cout;
  const int ci = t / Cout;
  wf[i] = w[((co * Cin + ci) * kh + (kh - 1 - ky)) * kw + (kw - 1 - kx)];
}

// The adjoint of im2col: dst[n][c][iy][ix] = beta * dst + sum of the column entries that im2col reads from that
// pixel (+ bias[c] when has_bias). Each pixel gathers its entries in a fixed (ky, kx) order (no atomics).
// Row segments over the rows (n, c, iy) of dst, each W long.
__kernel void col2im(__global const float* col, const int C, const int H, const int W, const int kh, const int kw,
                     const int sh, const int sw, const int ph, const int pw, const int Ho, const int Wo,
                     const float beta, __global float* dst, __global const float* bias, const int has_bias,
                     const int rows) {
  int b, e;
  const int q = seg_row((int)get_global_id(0), rows, W, &b, &e);
  if (q < 0) return;
  const int iy = q % H;
  const int nc = q / H;
  const int P = Ho * Wo;
  __global const float* cc = col + (long)nc * kh * kw * P;
  const float b0 = has_bias ? bias[nc % C] : 0.0f;
  __global float* out = dst + (long)q * W;
  // The segment's pixels accumulate in a private array; for each tap (ky, kx), in order, the column entries ox
  // that read a pixel of the segment (ix = ox * sw - pw + kx in [b, e)) are visited: no division per pixel, and
  // every pixel sums its taps in the same (ky, kx) order.
  float acc[CNN_SEG];
  for (int i = 0; i < CNN_SEG; ++i) acc[i] = 0.0f;
  // Rows: ky = ky0, ky0 + sh, ... with oy = (iy + ph - ky) / sh decreasing by one per step.
  const int ky0 = (iy + ph) % sh;
  for (int ky = ky0, oy = (iy + ph - ky0) / sh; ky < kh; ky += sh, --oy) {
    if (oy >= Ho) continue;
    if (oy < 0) break;
    __global const float* crow = cc + ky * kw * P + oy * Wo;
    for (int kx = 0; kx < kw; ++kx) {
      const int t0 = b + pw - kx;      // ox * sw for ix = b
      const int t1 = e - 1 + pw - kx;  // ... for ix = e - 1
      if (t1 < 0) continue;
      const int ox0 = t0 <= 0 ? 0 : (t0 + sw - 1) / sw;
      const int ox1 = min(Wo - 1, t1 / sw);
      __global const float* cx = crow + kx * P;
      for (int ox = ox0; ox <= ox1; ++ox) {
        const int i = ox * sw - pw + kx - b;
        acc[i] += cx[ox];
      }
    }
  }
  for (int ix = b; ix < e; ++ix) ACCUMULATE(out[ix], beta, acc[ix - b] + b0);
}

// y[n][c][i] += bias[c] over [N, C, HW] (in place, after the GEMM). Row segments over the N * C rows.
__kernel void bias_add(__global float* y, __global const float* bias, const int C, const int HW, const int rows) {
  int b, e;
  const int nc = seg_row((int)get_global_id(0), rows, HW, &b, &e);
  if (nc < 0) return;
  const float v = bias[nc % C];
  __global float* p = y + (long)nc * HW;
  for (int i = b; i < e; ++i) p[i] += v;
}

// db[c] = beta * db[c] + sum over n, i of g[n][c][i], in two passes with a fixed order (no barriers, so PoCL
// runs both without work-group synchronisation):
// channel_sum_partial: one work-item per (n, c, chunk of CHSUM_CHUNK elements) sums its chunk with 8 interleaved
//   accumulators (element i into accumulator i % 8, combined pairwise) into partials[(c * N + n) * chunks + k];
// channel_sum_final: one work-item per channel sums its N * chunks partials in order.
#define CHSUM_CHUNK 2048
__kernel void channel_sum_partial(__global const float* g, const int N, const int C, const int HW, const int chunks,
                                  __global float* partials) {
  const int q = get_global_id(0);
  if (q >= N * C * chunks) return;
  const int k = q % chunks;
  const int nc = q / chunks;  // n * C + c
  const int c = nc % C, n = nc / C;
  __global const float* p = g + (long)nc * HW;
  const int b = k * CHSUM_CHUNK, e = min(b + CHSUM_CHUNK, HW);
  float a[8] = {0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f};
  int i = b;
  for (; i + 8 <= e; i += 8) {
    for (int j = 0; j < 8; ++j) a[j] += p[i + j];
  }
  for (int j = 0; i < e; ++i, ++j) a[j] += p[i];
  partials[((long)c * N + n) * chunks + k] = ((a[0] + a[1]) + (a[2] + a[3])) + ((a[4] + a[5]) + (a[6] + a[7]));
}

__kernel void channel_sum_final(__global const float* partials, const int C, const int count, const float beta,
                                __global float* db) {
  const int c = get_global_id(0);
  if (c >= C) return;
  float acc = 0.0f;
  for (int i = 0; i < count; ++i) acc += partials[(long)c * count + i];
  ACCUMULATE(db[c], beta, acc);
}

// Weight norm (PyTorch weight_norm, dim = 0): w[o] = g[o] * v[o] / |v[o]| with the norm over the K = numel / O
// entries of output channel o. norms[o] = |v[o]| is kept for the backward. One work-group per output channel.
__kernel void weight_norm_fwd(__global const float* v, __global const float* g, const int K, __global float* w,
                              __global float* norms) {
  __local float s[CNN_GROUP];
  const int o = get_group_id(0);
  const int l = get_local_id(0);
  __global const float* vo = v + (long)o * K;
  float acc = 0.0f;
  for (int i = l; i < K; i += CNN_GROUP) acc = fma(vo[i], vo[i], acc);
  const float nrm = sqrt(group_sum(s, acc));
  const float f = g[o] / nrm;
  for (int i = l; i < K; i += CNN_GROUP) w[(long)o * K + i] = f * vo[i];
  if (l == 0) norms[o] = nrm;
}

// Backward of weight norm with s = <dw[o], v[o]>, n = |v[o]|:
//   dg[o] = s / n,   dv[o] = (g / n) dw[o] - (g s / n^3) v[o].
// want_v / want_g select the outputs (the others' buffers are not touched).
__kernel void weight_norm_bwd(__global const float* v, __global const float* g, __global const float* norms,
                              __global const float* dw, const int K, const int want_v, const float beta_v,
                              __global float* dv, const int want_g, const float beta_g, __global float* dg) {
  __local float s[CNN_GROUP];
  const int o = get_group_id(0);
  const int l = get_local_id(0);
  __global const float* vo = v + (long)o * K;
  __global const float* dwo = dw + (long)o * K;
  float acc = 0.0f;
  for (int i = l; i < K; i += CNN_GROUP) acc = fma(dwo[i], vo[i], acc);
  const float sv = group_sum(s, acc);
  const float nrm = norms[o];
  if (want_g && l == 0) ACCUMULATE(dg[o], beta_g, sv / nrm);
  if (want_v) {
    const float a = g[o] / nrm;
    const float b = a * sv / (nrm * nrm);
    for (int i = l; i < K; i += CNN_GROUP) ACCUMULATE(dv[(long)o * K + i], beta_v, a * dwo[i] - b * vo[i]);
  }
}
