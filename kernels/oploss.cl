// The Oriented Point (OP) loss, forward and backward fused (docs/design.md, "Losses"; derivation and implementation
// notes in docs/oploss.md, host side loss/oploss.cpp).
//
// Tiling: a work-item owns OP_OUT = 12 consecutive columns x `rows` rows (a kernel argument) of one image and
// computes on float16 vectors whose 16 lanes are the columns x0 - 2 .. x0 + 13 (x0 = 12 * strip): normals on
// all 16 lanes, the gradients w.r.t. the Sobel gradients on lanes 1..14 (they need the normals of the
// horizontal neighbours), the depth gradient on lanes 2..13 (it needs the Sobel-gradient gradients of the
// horizontal neighbours). Horizontal neighbours are lane shifts inside a vector; vertical ones are the previous
// / next row of a software pipeline that walks down the rows: per step t it loads depth row t + 1, computes the
// normals of row t, the Sobel-gradient gradients of row t - 1 and completes the depth gradient of row t - 2.
// Reads outside the image give depth 0 (an invalid GT pixel), so the border needs no special case: a normal is
// valid only where its 9 GT pixels are.
//
// Every value is computed by the one work-item that owns it, every sum in a fixed order (lanes, then work-items
// by loss/rows.h): the loss and the gradient are the same bits on every run on one device. No atomics, no local
// memory, no barriers.
#include "common.h"

#define OP_LANES 16
#define OP_OUT 12  // output columns per work-item (lanes 2..13); loss/oploss.cpp: kOut
// The Sobel stencils are used without their factor 1/8 (both gradients 8x, c = Gx x Gy 64x, exactly: powers of
// 2), so the normalisation's eps is 64 x 1e-12 here and the transposed stencil of the backward drops its 1/8 too:
// n, the loss and the gradient are the documented ones.
#define OP_EPS 6.4e-11f   // 64 x 1e-12
#define OP_EPS2 4.096e-21f  // OP_EPS^2: |c| > eps  <=>  |c|^2 > eps^2

typedef struct {
  float16 x, y, z;
} v3;

// Lane k gets lane k - 1 (lane 0 keeps lane 0) / lane k + 1 (lane 15 keeps lane 15); the edge lanes are never
// used for a result.
inline float16 lane_prev(const float16 v) { return (float16)(v.s0, v.s0123, v.s456789ab, v.scde); }
inline float16 lane_next(const float16 v) { return (float16)(v.s1234, v.s56789abc, v.sdef, v.sf); }
inline int16 ilane_prev(const int16 v) { return (int16)(v.s0, v.s0123, v.s456789ab, v.scde); }
inline int16 ilane_next(const int16 v) { return (int16)(v.s1234, v.s56789abc, v.sdef, v.sf); }

inline v3 v3_prev(const v3 a) {
  v3 r = {lane_prev(a.x), lane_prev(a.y), lane_prev(a.z)};
  return r;
}
inline v3 v3_next(const v3 a) {
  v3 r = {lane_next(a.x), lane_next(a.y), lane_next(a.z)};
  return r;
}
inline float16 v3_dot(const v3 a, const v3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline v3 v3_cross(const v3 a, const v3 b) {
  v3 c = {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
  return c;
}
inline v3 v3_sel(const v3 a, const int16 m) {  // a where m, else 0
  const float16 z = (float16)(0.0f);
  v3 r = {select(z, a.x, m), select(z, a.y, m), select(z, a.z, m)};
  return r;
}
inline v3 v3_zero(void) {
  v3 r = {(float16)(0.0f), (float16)(0.0f), (float16)(0.0f)};
  return r;
}

// A GT depth is valid when finite and > 0 (-1 per valid lane).
inline int16 valid16(const float16 d) { return (d > 0.0f) & (d < INFINITY); }

// Image row `row` at columns xb - 1 + k, xb + k, xb + 1 + k (k the lane): m, c, p; 0 outside the image.
inline void load_row(__global const float* img, const int row, const int xb, const int H, const int W,
                     const int fast, float16* m, float16* c, float16* p) {
  if (row < 0 || row >= H) {
    *m = *c = *p = (float16)(0.0f);
    return;
  }
  __global const float* r = img + (long)row * W;
  if (fast) {
    *m = vload16(0, r + xb - 1);
    *c = vload16(0, r + xb);
    *p = vload16(0, r + xb + 1);
    return;
  }
  float v[OP_LANES + 2];
  for (int k = 0; k < OP_LANES + 2; ++k) {
    const int col = xb - 1 + k;
    v[k] = (col >= 0 && col < W) ? r[col] : 0.0f;
  }
  *m = vload16(0, v);
  *c = vload16(0, v + 1);
  *p = vload16(0, v + 2);
}

// Image row `row` at columns xb + k; 0 outside the image.
inline float16 load_c(__global const float* img, const int row, const int xb, const int H, const int W,
                      const int fast) {
  if (row < 0 || row >= H) return (float16)(0.0f);
  __global const float* r = img + (long)row * W;
  if (fast) return vload16(0, r + xb);
  float v[OP_LANES];
  for (int k = 0; k < OP_LANES; ++k) v[k] = (xb + k >= 0 && xb + k < W) ? r[xb + k] : 0.0f;
  return vload16(0, v);
}

// Horizontal parts of the Sobel stencils of one row of a point image P = d (rx, ry, 1): for X = d rx and Z = d,
// the difference P(x+1) - P(x-1) (dx, dz) and the smoothing P(x-1) + 2 P(x) + P(x+1) (sx, sz); Y = d ry has
// ry times Z's (ry is constant along a row).
typedef struct {
  float16 dx, sx, dz, sz;
} hrow;

inline hrow horiz(const float16 m, const float16 c, const float16 p, const float16 rxm, const float16 rx0,
                  const float16 rxp) {
  hrow h;
  h.dz = p - m;
  h.sz = m + 2.0f * c + p;
  const float16 xm = m * rxm, x0 = c * rx0, xp = p * rxp;
  h.dx = xp - xm;
  h.sx = xm + 2.0f * x0 + xp;
  return h;
}

// 8 x the Sobel gradients of row y from the horizontal parts of rows y - 1 (u), y (c), y + 1 (d) and their ry.
inline void sobel_rows(const hrow u, const hrow c, const hrow d, const float ryu, const float ryc, const float ryd,
                       v3* gx, v3* gy) {
  gx->x = u.dx + 2.0f * c.dx + d.dx;
  gx->y = ryu * u.dz + 2.0f * ryc * c.dz + ryd * d.dz;
  gx->z = u.dz + 2.0f * c.dz + d.dz;
  gy->x = d.sx - u.sx;
  gy->y = ryd * d.sz - ryu * u.sz;
  gy->z = d.sz - u.sz;
}

// n = c / max(|c|, eps) as c * inv, inv = 1 / max(|c|, eps); *clamped where |c| <= eps.
inline v3 normal16(const v3 c, float16* inv, int16* clamped) {
  const float16 l2 = v3_dot(c, c);
  *clamped = !(l2 > OP_EPS2);
  *inv = select(rsqrt(l2), (float16)(1.0f / OP_EPS), *clamped);
  v3 n = {c.x * *inv, c.y * *inv, c.z * *inv};
  return n;
}

// Per work-item counts of the means' normalisers, from the GT only: valid pixels, normal-valid pixels and
// smoothness pairs starting at an owned pixel (right and down neighbours), as floats (exact: at most
// 3 OP_OUT rows) in counts[t * nwi + wi], wi = (b * nchunks + chunk) * nstrips + strip.
__kernel void op_counts(__global const float* gt, const int B, const int H, const int W, const int nstrips,
                        const int nchunks, const int rows, __global float* counts) {
  const int s = get_global_id(0), ch = get_global_id(1), b = get_global_id(2);
  if (s >= nstrips) return;
  const int nwi = B * nchunks * nstrips, wi = (b * nchunks + ch) * nstrips + s;
  const int x0 = s * OP_OUT, xb = x0 - 2, y0 = ch * rows, y1 = min(y0 + rows, H);
  const int fast = xb >= 0 && xb + OP_LANES <= W;
  __global const float* g = gt + (long)b * H * W;
  const int16 li = (int16)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
  const int16 own = (li >= 2) & (li <= 13) & ((int16)(xb) + li < (int16)(W));
  int16 nval = (int16)(0), nnorm = (int16)(0), npair = (int16)(0);
  // Rolling horizontal validity hv (a pixel and its left and right neighbours valid; lane shifts, right on lanes
  // 1..14, the only ones counted: own lanes 2..13 and their right neighbours) of rows t - 1, t, t + 1, and the
  // normal validity of row t - 1.
  int16 vc = valid16(load_c(g, y0 - 1, xb, H, W, fast));
  int16 hv0 = ilane_prev(vc) & vc & ilane_next(vc);
  vc = valid16(load_c(g, y0, xb, H, W, fast));
  int16 hv1 = ilane_prev(vc) & vc & ilane_next(vc);
  int16 nvprev = (int16)(0);
  for (int t = y0; t <= y1; ++t) {
    if (t < y1) nval -= vc & own;  // row t's valid pixels (-1 per valid lane)
    vc = valid16(load_c(g, t + 1, xb, H, W, fast));
    const int16 hv2 = ilane_prev(vc) & vc & ilane_next(vc);
    const int16 nv = hv0 & hv1 & hv2;  // normal-valid, row t
    if (t > y0) {                      // row t - 1 is owned
      nnorm -= nvprev & own;
      npair -= nvprev & ilane_next(nvprev) & own;
      npair -= nvprev & nv & own;
    }
    nvprev = nv;
    hv0 = hv1;
    hv1 = hv2;
  }
  counts[wi] = hsum16(convert_float16(nval));
  counts[nwi + wi] = hsum16(convert_float16(nnorm));
  counts[2 * nwi + wi] = hsum16(convert_float16(npair));
}

// The fused forward (+ backward when want_grad). csum = the three summed counts (op_counts, then loss/rows.h).
// Writes per work-item partial sums of the p2p term, the alignment term 1 - <n^, n> and the smoothness term
// 1 - <n^(u), n^(u')> to partials[t * nwi + wi] and, when want_grad, the gradient w.r.t. pred for the upstream
// gradients g_op, g_p2p, g_n2n (device scalars) into dpred with the tape's acc_beta (0 overwrites):
//   w0 = g_P / |V_p|, w1 = g_N / |V_n|, w2 = g_N beta / |E| (0 for an empty set),
//   g_P = alpha1 g_op + g_p2p, g_N = alpha2 g_op + g_n2n.
__kernel void op_fused(__global const float* pred, __global const float* gt, __global const float* csum,
                       const int B, const int H, const int W, const int nstrips, const int nchunks, const int rows,
                       const float fx, const float fy, const float cx, const float cy, const float alpha1,
                       const float alpha2, const float beta, const int want_grad, __global const float* g_op,
                       __global const float* g_p2p, __global const float* g_n2n, const float acc_beta,
                       __global float* partials, __global float* dpred) {
  const int s = get_global_id(0), ch = get_global_id(1), b = get_global_id(2);
  if (s >= nstrips) return;
  const int nwi = B * nchunks * nstrips, wi = (b * nchunks + ch) * nstrips + s;
  const int x0 = s * OP_OUT, xb = x0 - 2, y0 = ch * rows, y1 = min(y0 + rows, H);
  const int fast = xb >= 1 && xb + OP_LANES < W;
  const long off = (long)b * H * W;
  __global const float* P = pred + off;
  __global const float* G = gt + off;
  __global float* out = dpred + off;
  float w0 = 0.0f, w1 = 0.0f, w2 = 0.0f;
  if (want_grad) {
    const float gp = alpha1 * g_op[0] + g_p2p[0];
    const float gn = alpha2 * g_op[0] + g_n2n[0];
    w0 = csum[0] > 0.0f ? gp / csum[0] : 0.0f;
    w1 = csum[1] > 0.0f ? gn / csum[1] : 0.0f;
    w2 = csum[2] > 0.0f ? gn * beta / csum[2] : 0.0f;
  }

  const int16 li = (int16)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
  const int16 own = (li >= 2) & (li <= 13) & ((int16)(xb) + li < (int16)(W));
  const float16 col = (float16)((float)xb) + convert_float16(li);
  const float16 rxm = (col - 1.0f - cx) / fx, rx0 = (col - cx) / fx, rxp = (col + 1.0f - cx) / fx;
  const float16 zero = (float16)(0.0f);

  float16 s_p2p = zero, s_align = zero, s_smooth = zero;

  // Pipeline state. Depth rows: horizontal parts (pred hp*, GT hg*) and horizontal validity hv of rows t - 1 and
  // t. Normal rows: n^ and validity of rows t - 2 (a) and t - 1 (b), plus row t - 1's GT normal, Sobel gradients
  // and 1 / max(|c^|, eps). Depth-gradient accumulators of rows t - 2 (acc0) and t - 1 (acc1).
  hrow hp0, hp1, hg0, hg1;
  int16 hv0, hv1;
  float16 m, c, p;
  float ry0 = ((float)(y0 - 3) - cy) / fy, ry1 = ((float)(y0 - 2) - cy) / fy;
  load_row(P, y0 - 3, xb, H, W, fast, &m, &c, &p);
  hp0 = horiz(m, c, p, rxm, rx0, rxp);
  load_row(G, y0 - 3, xb, H, W, fast, &m, &c, &p);
  hg0 = horiz(m, c, p, rxm, rx0, rxp);
  hv0 = valid16(m) & valid16(c) & valid16(p);
  load_row(P, y0 - 2, xb, H, W, fast, &m, &c, &p);
  hp1 = horiz(m, c, p, rxm, rx0, rxp);
  load_row(G, y0 - 2, xb, H, W, fast, &m, &c, &p);
  hg1 = horiz(m, c, p, rxm, rx0, rxp);
  hv1 = valid16(m) & valid16(c) & valid16(p);

  v3 na = v3_zero(), nb = v3_zero(), ngb = v3_zero(), gxb = v3_zero(), gyb = v3_zero();
  int16 nva = (int16)(0), nvb = (int16)(0), clb = (int16)(0);
  float16 invb = zero, acc0 = zero, acc1 = zero;

  for (int t = y0 - 2; t < y1 + 2; ++t) {
    // Depth row t + 1: horizontal parts, validity, its p2p terms when owned.
    const float ry2 = ((float)(t + 1) - cy) / fy;
    float16 pm, pc, pp;
    load_row(P, t + 1, xb, H, W, fast, &pm, &pc, &pp);
    const hrow hp2 = horiz(pm, pc, pp, rxm, rx0, rxp);
    load_row(G, t + 1, xb, H, W, fast, &m, &c, &p);
    const hrow hg2 = horiz(m, c, p, rxm, rx0, rxp);
    const int16 vc = valid16(c);
    const int16 hv2 = valid16(m) & vc & valid16(p);
    if (t + 1 >= y0 && t + 1 < y1) {
      const float16 term = fabs(pc - c) * (fabs(rx0) + fabs(ry2) + 1.0f);
      s_p2p += select(zero, term, vc & own);
    }

    // Normals of row t.
    v3 gxp, gyp, gxg, gyg;
    sobel_rows(hp0, hp1, hp2, ry0, ry1, ry2, &gxp, &gyp);
    sobel_rows(hg0, hg1, hg2, ry0, ry1, ry2, &gxg, &gyg);
    float16 invc, invg;
    int16 clc, clg;
    const v3 nc = normal16(v3_cross(gxp, gyp), &invc, &clc);
    const v3 ngc = normal16(v3_cross(gxg, gyg), &invg, &clg);
    const int16 nvc = hv0 & hv1 & hv2;

    // Row t - 1 (normals b): forward terms when owned, then its Sobel-gradient gradients.
    const int rb = t - 1;
    const v3 nbl = v3_prev(nb), nbr = v3_next(nb);
    const int16 nvl = ilane_prev(nvb), nvr = ilane_next(nvb);
    if (rb >= y0 && rb < y1) {
      const int16 o = nvb & own;
      s_align += select(zero, 1.0f - v3_dot(nb, ngb), o);
      s_smooth += select(zero, 1.0f - v3_dot(nb, nbr), o & nvr);
      s_smooth += select(zero, 1.0f - v3_dot(nb, nc), o & nvc);
    }
    if (want_grad) {
      // dL/dn^ = -w1 n - w2 (sum of the normal-valid 4-neighbours' n^), in the order left, right, up, down.
      const v3 s1 = v3_sel(nbl, nvl), s2 = v3_sel(nbr, nvr), s3 = v3_sel(na, nva), s4 = v3_sel(nc, nvc);
      v3 dn;
      dn.x = -w1 * ngb.x - w2 * (((s1.x + s2.x) + s3.x) + s4.x);
      dn.y = -w1 * ngb.y - w2 * (((s1.y + s2.y) + s3.y) + s4.y);
      dn.z = -w1 * ngb.z - w2 * (((s1.z + s2.z) + s3.z) + s4.z);
      // Backward of the normalisation: (g - n <n, g>) / |c|, or g / eps where the clamp is active.
      const float16 proj = select(v3_dot(nb, dn), zero, clb);
      v3 dc = {(dn.x - nb.x * proj) * invb, (dn.y - nb.y * proj) * invb, (dn.z - nb.z * proj) * invb};
      // c = Gx^ x Gy^: dGx^ = Gy^ x dc, dGy^ = dc x Gx^; 0 where not normal-valid.
      const v3 dgx = v3_sel(v3_cross(gyb, dc), nvb), dgy = v3_sel(v3_cross(dc, gxb), nvb);
      // Transposed Sobel, horizontal parts: hx = dGx^(x-1) - dGx^(x+1), hy = dGy^(x-1) + 2 dGy^(x) + dGy^(x+1);
      // row rb contributes (hx - hy) to row rb - 1, 2 hx to row rb, (hx + hy) to row rb + 1, each dotted with the
      // ray of the receiving pixel (the stencil's 1/8 is in dc, see OP_EPS).
      const v3 gxl = v3_prev(dgx), gxr = v3_next(dgx), gyl = v3_prev(dgy), gyr = v3_next(dgy);
      v3 hx = {gxl.x - gxr.x, gxl.y - gxr.y, gxl.z - gxr.z};
      v3 hy = {gyl.x + 2.0f * dgy.x + gyr.x, gyl.y + 2.0f * dgy.y + gyr.y, gyl.z + 2.0f * dgy.z + gyr.z};
      // (ry0 and ry1 are the rays of rows t - 1 and t.)
      const float rym = ((float)(t - 2) - cy) / fy;
      const float16 up = rx0 * (hx.x - hy.x) + rym * (hx.y - hy.y) + (hx.z - hy.z);
      const float16 mid = 2.0f * (rx0 * hx.x + ry0 * hx.y + hx.z);
      const float16 down = rx0 * (hx.x + hy.x) + ry1 * (hx.y + hy.y) + (hx.z + hy.z);
      // Row t - 2 is complete: add its p2p gradient w0 sign(pred - gt) (|rx| + |ry| + 1) [gt valid] (pred and gt
      // of that row are read again, from the cache) and write it.
      const int ro = t - 2;
      if (ro >= y0 && ro < y1) {
        const float16 po = load_c(P, ro, xb, H, W, fast), go = load_c(G, ro, xb, H, W, fast);
        const float16 t0 = w0 * sign(po - go) * (fabs(rx0) + fabs(rym) + 1.0f);
        float16 v = (acc0 + up) + select(zero, t0, valid16(go));
        __global float* dst = out + (long)ro * W + x0;
        if (x0 + OP_OUT <= W) {
          if (acc_beta != 0.0f) {
            v.s23456789 = fma((float8)(acc_beta), vload8(0, dst), v.s23456789);
            v.sabcd = fma((float4)(acc_beta), vload4(0, dst + 8), v.sabcd);
          }
          vstore8(v.s23456789, 0, dst);
          vstore4(v.sabcd, 0, dst + 8);
        } else {
          float tmp[OP_LANES];
          vstore16(v, 0, tmp);
          for (int k = 0; k < OP_OUT && x0 + k < W; ++k) ACCUMULATE(dst[k], acc_beta, tmp[k + 2]);
        }
      }
      acc0 = acc1 + mid;
      acc1 = down;
    }

    // Shift the pipeline.
    hp0 = hp1;
    hp1 = hp2;
    hg0 = hg1;
    hg1 = hg2;
    hv0 = hv1;
    hv1 = hv2;
    ry0 = ry1;
    ry1 = ry2;
    na = nb;
    nva = nvb;
    nb = nc;
    nvb = nvc;
    ngb = ngc;
    gxb = gxp;
    gyb = gyp;
    invb = invc;
    clb = clc;
  }
  partials[wi] = hsum16(s_p2p);
  partials[nwi + wi] = hsum16(s_align);
  partials[2 * nwi + wi] = hsum16(s_smooth);
}

// csum: summed counts [valid, normal-valid, pairs]; lsum: summed terms [p2p, alignment, smoothness]. One
// work-item. Empty sets give 0.  stats = [valid_pixels, valid_normals, pairs, alignment mean, smoothness mean S]
__kernel void op_finalize(__global const float* csum, __global const float* lsum, const float alpha1,
                          const float alpha2, const float beta, __global float* op, __global float* p2p,
                          __global float* n2n, __global float* stats) {
  if (get_global_id(0) != 0) return;
  const float nvalid = csum[0], nnorm = csum[1], npairs = csum[2];
  const float lp = nvalid > 0.0f ? lsum[0] / nvalid : 0.0f;
  const float la = nnorm > 0.0f ? lsum[1] / nnorm : 0.0f;
  const float ls = npairs > 0.0f ? lsum[2] / npairs : 0.0f;
  const float ln = la + beta * ls;
  p2p[0] = lp;
  n2n[0] = ln;
  op[0] = alpha1 * lp + alpha2 * ln;
  stats[0] = nvalid;
  stats[1] = nnorm;
  stats[2] = npairs;
  stats[3] = la;
  stats[4] = ls;
}

// The backward when only op has an upstream gradient (training): dpred = g_op F, F the gradient for g_op = 1 that
// op_fused wrote in the forward; with the tape's beta. 16 values per work-item.
__kernel void op_bwd_scale(__global const float* F, __global const float* g_op, const int n, const float beta,
                           __global float* dpred) {
  const int i = get_global_id(0) * OP_LANES;
  if (i >= n) return;
  const float g = g_op[0];
  if (i + OP_LANES <= n) {
    const float16 v = g * vload16(0, F + i);
    vstore16(beta == 0.0f ? v : fma((float16)(beta), vload16(0, dpred + i), v), 0, dpred + i);
  } else {
    for (int k = i; k < n; ++k) ACCUMULATE(dpred[k], beta, g * F[k]);
  }
}
