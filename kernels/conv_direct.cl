// Direct (implicit-GEMM) stride-1 convolution with kernel width 3 for CPUs: the register-tile scheme of
// kernels/gemm_packed.cl (gemm_tile) with the B operand read straight from a zero-padded copy of the input,
// so no column matrix is written or packed. Used by runtime/ops_conv.cpp for the forward, the input gradient
// (the same convolution of the padded output gradient with the flipped, transposed kernel) and the weight
// gradient of stride-1 convolutions with kw == 3 (any kh, any padding <= k - 1), when the device's conv
// configuration (runtime/gemm_tuning.h, convConfigFor) selects "direct".
//
// Layouts:
//   xp  [N][C][Hp][Wp]  the input with its zero padding (conv_pad), rows Wp long; Wp >= Wo rounded up to
//                       CONV_PX, plus kw - 1, plus 16 (so every vector load stays inside a row);
//   xt  [N][Hp][Wq][Cp] the input padded and channel-last (conv_pad_cl), for the weight gradient;
//   wp  [Cot][K][CONV_CO] the kernel packed per CONV_CO output channels, k-major, K = C kh kw,
//                       k = (c kh + ky) kw + kx, zero-padded to Cot CONV_CO channels (conv_pack_w).
//
// Tuning parameters (build options; the defaults below are the CPU entry of convConfigFor):
//   CONV_CO   output channels of the register tile (default 8): CONV_CO broadcasts of the kernel per tap
//   CONV_PX   output pixels of the register tile along a row, a multiple of 16 (default 32):
//             CONV_CO * CONV_PX / 16 float16 accumulators (16 with the defaults, half the AVX-512 registers)
//   CONV_DW_CO  output channels of the weight gradient's tile (default CONV_CO): CONV_DW_CO x 3 float16
//             accumulators next to 3 float16 input vectors (with 8-float vector registers, AVX2, 1 fits)
//   CONV_DW_ROWS  output rows per block of the weight gradient (default 8): each block gets its own
//             weight-gradient-sized partial sum (summed in order afterwards), and its rows of g and xt (8 x 8 rows
//             of g, 64 KiB, and 10 rows of xt, 660 KiB, at C = 64, Wo = 256) stay in L2 while the block's
//             work-items run; fewer rows give more partials and less work per work-item, more rows a larger
//             working set.
// The tile kernels (conv_direct_fwd, conv_direct_dw, conv_pad_cl) run with local size 1 (PoCL keeps a work-item's
// tile in vector registers), the 1-D helpers (conv_pad, conv_pack_w, conv_dw_reduce) with 64: two local sizes,
// as elsewhere. Every sum runs in a fixed order: results are the same bits on every run.
#include "common.h"

#ifndef CONV_CO
#define CONV_CO 8
#endif
#ifndef CONV_DW_CO
#define CONV_DW_CO CONV_CO
#endif
#ifndef CONV_PX
#define CONV_PX 32
#endif
#ifndef CONV_DW_ROWS
#define CONV_DW_ROWS 8
#endif
#define CONV_KW 3
#define CONV_NV (CONV_PX / 16)

// dst[n][c][y][x] = src[n][c][y - py][x - px] inside the source plane, 0 elsewhere, for y < Hp, x < Wp.
// One work-item per destination row (n, c, y): items = N C Hp.
__kernel void conv_pad(__global const float* src, const int H, const int W, const int py, const int px,
                       const int Hp, const int Wp, __global float* dst, const int items) {
  const int q = get_global_id(0);
  if (q >= items) return;
  const int y = q % Hp;
  const int nc = q / Hp;
  __global float* d = dst + (long)q * Wp;
  const int sy = y - py;
  if (sy < 0 || sy >= H) {
    for (int x = 0; x < Wp; ++x) d[x] = 0.0f;
    return;
  }
  __global const float* s = src + ((long)nc * H + sy) * W;
  for (int x = 0; x < px; ++x) d[x] = 0.0f;
  int x = 0;
  for (; x + 16 <= W; x += 16) vstore16(vload16(0, s + x), 0, d + px + x);
  for (; x < W; ++x) d[px + x] = s[x];
  for (x = px + W; x < Wp; ++x) d[x] = 0.0f;
}

// wp[ct][k][r] = weight of output channel o = ct CONV_CO + r, input channel i, tap (ky, kx), k = (i kh + ky) kw
// + kx, 0 for o >= Co. flip == 0: w is [Co][Ci][kh][kw] (the forward). flip == 1: w is the forward kernel
// [Ci][Co][kh][kw] of the convolution whose input gradient this is, read transposed and rotated by 180 degrees
// (wp(o, i, ky, kx) = w[i][o][kh - 1 - ky][kw - 1 - kx]). items = Cot K CONV_CO.
__kernel void conv_pack_w(__global const float* w, const int Co, const int Ci, const int kh, const int kw,
                          const int flip, __global float* wp, const int items) {
  const int q = get_global_id(0);
  if (q >= items) return;
  const int K = Ci * kh * kw;
  const int r = q % CONV_CO;
  const int k = (q / CONV_CO) % K;
  const int o = q / CONV_CO / K * CONV_CO + r;
  const int kx = k % kw, ky = (k / kw) % kh, i = k / (kw * kh);
  float v = 0.0f;
  if (o < Co) {
    v = flip ? w[((i * Co + o) * kh + (kh - 1 - ky)) * kw + (kw - 1 - kx)]
             : w[((o * Ci + i) * kh + ky) * kw + kx];
  }
  wp[q] = v;
}

// y[n][o][oy][ox] = beta y + sum_{i, ky, kx} wp(o, i, ky, kx) xp[n][i][oy + ky][ox + kx] (+ bias[o]); relu:
// y = max(y, 0) in the store (beta 0 only; the same bits as relu_fwd after it). Global (ceil(Wo / CONV_PX), Ho,
// N), local (1, 1, 1). A work-item computes CONV_PX pixels of output row oy for every output channel, CONV_CO at a
// time: the C x kh input row pieces it reads (C kh (CONV_PX + 2) floats, 26 KiB for C = 64, CONV_PX 32) stay in
// L1 for the Cot tiles.
// Why a padded copy rather than the border handled in the kernel: reading x in place (rows outside the plane
// skipped, the vectors that cross a row's ends shifted in) was measured about 1.5x slower at 2 x 64 x 128 x 256
// (20.7-21.4 against 12.2-15.7 ms with the copy, AMD EPYC AVX-512): planes of power-of-two size put every
// channel's rows at a multiple of 4 KiB, so the Cot re-reads miss L1 (set conflicts); the copy's rows, Wp floats
// apart, do not.
__kernel void conv_direct_fwd(__global const float* xp, const int C, const int Hp, const int Wp,
                              __global const float* wp, const int Co, const int kh, __global float* y,
                              const int Ho, const int Wo, const float beta, __global const float* bias,
                              const int has_bias, const int relu) {
  const int ox0 = get_global_id(0) * CONV_PX;
  const int oy = get_global_id(1);
  const int n = get_global_id(2);
  if (ox0 >= Wo || oy >= Ho) return;
  const int K = C * kh * CONV_KW;
  const int Cot = (Co + CONV_CO - 1) / CONV_CO;
  __global const float* xn = xp + (long)n * C * Hp * Wp + (long)oy * Wp + ox0;
  const bool full = ox0 + CONV_PX <= Wo;
  for (int ct = 0; ct < Cot; ++ct) {
    float16 acc[CONV_CO][CONV_NV];
#pragma unroll
    for (int r = 0; r < CONV_CO; ++r) {
#pragma unroll
      for (int v = 0; v < CONV_NV; ++v) acc[r][v] = (float16)(0.0f);
    }
    __global const float* a = wp + (long)ct * K * CONV_CO;
    for (int i = 0; i < C; ++i) {
      for (int ky = 0; ky < kh; ++ky) {
        __global const float* row = xn + ((long)i * Hp + ky) * Wp;
#pragma unroll
        for (int kx = 0; kx < CONV_KW; ++kx) {
          float16 bv[CONV_NV];
#pragma unroll
          for (int v = 0; v < CONV_NV; ++v) bv[v] = vload16(0, row + kx + 16 * v);
#pragma unroll
          for (int r = 0; r < CONV_CO; ++r) {
            const float16 av = (float16)(a[r]);
#pragma unroll
            for (int v = 0; v < CONV_NV; ++v) acc[r][v] = fma(av, bv[v], acc[r][v]);
          }
          a += CONV_CO;
        }
      }
    }
#pragma unroll
    for (int r = 0; r < CONV_CO; ++r) {
      const int o = ct * CONV_CO + r;
      if (o >= Co) break;
      const float b0 = has_bias ? bias[o] : 0.0f;
      __global float* out = y + (((long)n * Co + o) * Ho + oy) * Wo + ox0;
      if (full) {
#pragma unroll
        for (int v = 0; v < CONV_NV; ++v) {
          float16 res = acc[r][v] + (float16)(b0);
          if (beta != 0.0f) res = fma((float16)(beta), vload16(0, out + 16 * v), res);
          if (relu) res = fmax(res, (float16)(0.0f));
          vstore16(res, 0, out + 16 * v);
        }
      } else {
#pragma unroll
        for (int v = 0; v < CONV_NV; ++v) {
          float vals[16];
          vstore16(acc[r][v], 0, vals);
          for (int j = 0; j < 16; ++j) {
            if (ox0 + 16 * v + j < Wo) {
              ACCUMULATE(out[16 * v + j], beta, vals[j] + b0);
              if (relu) out[16 * v + j] = fmax(out[16 * v + j], 0.0f);
            }
          }
        }
      }
    }
  }
}

// The input zero-padded and channel-last for the weight gradient: xt[n][y][x][c] = x[n][c][y - py][x - px]
// inside the source plane, 0 elsewhere (and for c >= C), y < Hp, x < Wq, c < Cp (C rounded up to 16). A
// work-item transposes 16 x 16 blocks (16 channels x 16 pixels of one row) in registers: 16 row loads (one
// vload16 each inside the plane), 16 contiguous vstore16 of channel vectors. Global (ceil(Wq / 16), Cp / 16,
// N Hp), local (1, 1, 1).
inline float16 cl_row16(__global const float* s, const int sx0, const int W) {
  if (sx0 >= 0 && sx0 + 16 <= W) return vload16(0, s + sx0);
  float v[16];
  for (int j = 0; j < 16; ++j) v[j] = (sx0 + j >= 0 && sx0 + j < W) ? s[sx0 + j] : 0.0f;
  return vload16(0, v);
}

__kernel void conv_pad_cl(__global const float* src, const int C, const int H, const int W, const int py,
                          const int px, const int Hp, const int Wq, const int Cp, __global float* dst) {
  const int x0 = get_global_id(0) * 16;
  const int c0 = get_global_id(1) * 16;
  const int ny = get_global_id(2);
  if (x0 >= Wq || c0 >= Cp) return;
  const int y = ny % Hp;
  const int n = ny / Hp;
  const int sy = y - py, sx0 = x0 - px;
  const bool row_in = sy >= 0 && sy < H;
  float16 r[16];
#pragma unroll
  for (int i = 0; i < 16; ++i) {
    const int c = c0 + i;
    r[i] = (c < C && row_in) ? cl_row16(src + (((long)n * C + c) * H + sy) * W, sx0, W) : (float16)(0.0f);
  }
  __global float* d = dst + ((long)ny * Wq + x0) * Cp + c0;
  if (x0 + 16 <= Wq) {
    vstore16((float16)(r[0].s0, r[1].s0, r[2].s0, r[3].s0, r[4].s0, r[5].s0, r[6].s0, r[7].s0, r[8].s0,
                       r[9].s0, r[10].s0, r[11].s0, r[12].s0, r[13].s0, r[14].s0, r[15].s0),
             0, d + 0 * Cp);
    vstore16((float16)(r[0].s1, r[1].s1, r[2].s1, r[3].s1, r[4].s1, r[5].s1, r[6].s1, r[7].s1, r[8].s1,
                       r[9].s1, r[10].s1, r[11].s1, r[12].s1, r[13].s1, r[14].s1, r[15].s1),
             0, d + 1 * Cp);
    vstore16((float16)(r[0].s2, r[1].s2, r[2].s2, r[3].s2, r[4].s2, r[5].s2, r[6].s2, r[7].s2, r[8].s2,
                       r[9].s2, r[10].s2, r[11].s2, r[12].s2, r[13].s2, r[14].s2, r[15].s2),
             0, d + 2 * Cp);
    vstore16((float16)(r[0].s3, r[1].s3, r[2].s3, r[3].s3, r[4].s3, r[5].s3, r[6].s3, r[7].s3, r[8].s3,
                       r[9].s3, r[10].s3, r[11].s3, r[12].s3, r[13].s3, r[14].s3, r[15].s3),
             0, d + 3 * Cp);
    vstore16((float16)(r[0].s4, r[1].s4, r[2].s4, r[3].s4, r[4].s4, r[5].s4, r[6].s4, r[7].s4, r[8].s4,
                       r[9].s4, r[10].s4, r[11].s4, r[12].s4, r[13].s4, r[14].s4, r[15].s4),
             0, d + 4 * Cp);
    vstore16((float16)(r[0].s5, r[1].s5, r[2].s5, r[3].s5, r[4].s5, r[5].s5, r[6].s5, r[7].s5, r[8].s5,
                       r[9].s5, r[10].s5, r[11].s5, r[12].s5, r[13].s5, r[14].s5, r[15].s5),
             0, d + 5 * Cp);
    vstore16((float16)(r[0].s6, r[1].s6, r[2].s6, r[3].s6, r[4].s6, r[5].s6, r[6].s6, r[7].s6, r[8].s6,
                       r[9].s6, r[10].s6, r[11].s6, r[12].s6, r[13].s6, r[14].s6, r[15].s6),
             0, d + 6 * Cp);
    vstore16((float16)(r[0].s7, r[1].s7, r[2].s7, r[3].s7, r[4].s7, r[5].s7, r[6].s7, r[7].s7, r[8].s7,
                       r[9].s7, r[10].s7, r[11].s7, r[12].s7, r[13].s7, r[14].s7, r[15].s7),
             0, d + 7 * Cp);
    vstore16((float16)(r[0].s8, r[1].s8, r[2].s8, r[3].s8, r[4].s8, r[5].s8, r[6].s8, r[7].s8, r[8].s8,
                       r[9].s8, r[10].s8, r[11].s8, r[12].s8, r[13].s8, r[14].s8, r[15].s8),
             0, d + 8 * Cp);
    vstore16((float16)(r[0].s9, r[1].s9, r[2].s9, r[3].s9, r[4].s9, r[5].s9, r[6].s9, r[7].s9, r[8].s9,
                       r[9].s9, r[10].s9, r[11].s9, r[12].s9, r[13].s9, r[14].s9, r[15].s9),
             0, d + 9 * Cp);
    vstore16((float16)(r[0].sa, r[1].sa, r[2].sa, r[3].sa, r[4].sa, r[5].sa, r[6].sa, r[7].sa, r[8].sa,
                       r[9].sa, r[10].sa, r[11].sa, r[12].sa, r[13].sa, r[14].sa, r[15].sa),
             0, d + 10 * Cp);
    vstore16((float16)(r[0].sb, r[1].sb, r[2].sb, r[3].sb, r[4].sb, r[5].sb, r[6].sb, r[7].sb, r[8].sb,
                       r[9].sb, r[10].sb, r[11].sb, r[12].sb, r[13].sb, r[14].sb, r[15].sb),
             0, d + 11 * Cp);
    vstore16((float16)(r[0].sc, r[1].sc, r[2].sc, r[3].sc, r[4].sc, r[5].sc, r[6].sc, r[7].sc, r[8].sc,
                       r[9].sc, r[10].sc, r[11].sc, r[12].sc, r[13].sc, r[14].sc, r[15].sc),
             0, d + 12 * Cp);
    vstore16((float16)(r[0].sd, r[1].sd, r[2].sd, r[3].sd, r[4].sd, r[5].sd, r[6].sd, r[7].sd, r[8].sd,
                       r[9].sd, r[10].sd, r[11].sd, r[12].sd, r[13].sd, r[14].sd, r[15].sd),
             0, d + 13 * Cp);
    vstore16((float16)(r[0].se, r[1].se, r[2].se, r[3].se, r[4].se, r[5].se, r[6].se, r[7].se, r[8].se,
                       r[9].se, r[10].se, r[11].se, r[12].se, r[13].se, r[14].se, r[15].se),
             0, d + 14 * Cp);
    vstore16((float16)(r[0].sf, r[1].sf, r[2].sf, r[3].sf, r[4].sf, r[5].sf, r[6].sf, r[7].sf, r[8].sf,
                       r[9].sf, r[10].sf, r[11].sf, r[12].sf, r[13].sf, r[14].sf, r[15].sf),
             0, d + 15 * Cp);
  } else {
    float tv[16][16];
#pragma unroll
    for (int i = 0; i < 16; ++i) vstore16(r[i], 0, tv[i]);
    for (int j = 0; j < Wq - x0; ++j) {
      for (int i = 0; i < 16; ++i) d[(long)j * Cp + i] = tv[i][j];
    }
  }
}

// Weight-gradient partial sums of one block of CONV_DW_ROWS output rows of image n (nb = n RB + block):
//   part[nb][o][i][ky][kx] = sum_{oy in block, ox < Wo} g[n][o][oy][ox] xt[n][oy + ky][ox + kx][i],
// the partial being [Co][Ci][kh][3]. A work-item owns CONV_DW_CO output channels x 16 input channels (one float16,
// channel-last, so no reduction across lanes) x the 3 taps kx of one ky: CONV_DW_CO x 3 float16 accumulators; per
// output pixel three vector loads of xt, CONV_DW_CO broadcasts of g, 3 CONV_DW_CO FMAs (the GEMM tile again: no
// column matrix). Global (Ct kh, Cot, N RB) with Ct = Cp / 16: the Ct kh work-items that read the same rows of g
// run next to each other, then the Cot tiles that read the same rows of xt. Local (1, 1, 1).
__kernel void conv_direct_dw(__global const float* xt, const int Ci, const int Cp, const int Hp, const int Wq,
                             __global const float* g, const int Co, const int Ho, const int Wo, const int kh,
                             const int RB, __global float* part) {
  const int q0 = get_global_id(0);
  const int ct = get_global_id(1);
  const int nb = get_global_id(2);
  const int Ct = Cp / 16;
  const int Cot = (Co + CONV_DW_CO - 1) / CONV_DW_CO;
  if (q0 >= Ct * kh || ct >= Cot) return;
  const int ky = q0 % kh, it = q0 / kh;
  const int n = nb / RB, blk = nb % RB;
  const int oy0 = blk * CONV_DW_ROWS;
  const int rows = min(CONV_DW_ROWS, Ho - oy0);
  const int o0 = ct * CONV_DW_CO;
  const int no = min(CONV_DW_CO, Co - o0);
  // Channels past Co read channel o0 (a valid row) and their sums are not stored.
  __global const float* grow[CONV_DW_CO];
#pragma unroll
  for (int r = 0; r < CONV_DW_CO; ++r) grow[r] = g + (((long)n * Co + o0 + (r < no ? r : 0)) * Ho + oy0) * Wo;
  float16 acc[CONV_DW_CO][CONV_KW];
#pragma unroll
  for (int r = 0; r < CONV_DW_CO; ++r) {
#pragma unroll
    for (int kx = 0; kx < CONV_KW; ++kx) acc[r][kx] = (float16)(0.0f);
  }
  for (int rr = 0; rr < rows; ++rr) {
    __global const float* xr = xt + (((long)n * Hp + oy0 + rr + ky) * Wq) * Cp + it * 16;
    const int go = rr * Wo;
    for (int ox = 0; ox < Wo; ++ox) {
      float16 xv[CONV_KW];
#pragma unroll
      for (int kx = 0; kx < CONV_KW; ++kx) xv[kx] = vload16(0, xr + (long)(ox + kx) * Cp);
#pragma unroll
      for (int r = 0; r < CONV_DW_CO; ++r) {
        const float16 gv = (float16)(grow[r][go + ox]);
#pragma unroll
        for (int kx = 0; kx < CONV_KW; ++kx) acc[r][kx] = fma(gv, xv[kx], acc[r][kx]);
      }
    }
  }
  __global float* pout = part + ((long)nb * Co + o0) * Ci * kh * CONV_KW;
  const int ni = min(16, Ci - it * 16);
#pragma unroll
  for (int r = 0; r < CONV_DW_CO; ++r) {
    if (r >= no) break;
#pragma unroll
    for (int kx = 0; kx < CONV_KW; ++kx) {
      float vals[16];
      vstore16(acc[r][kx], 0, vals);
      for (int l = 0; l < ni; ++l) pout[(((long)r * Ci + it * 16 + l) * kh + ky) * CONV_KW + kx] = vals[l];
    }
  }
}

// dw[j] = beta dw[j] + sum_{b < blocks} part[b][j] in order, j < count.
__kernel void conv_dw_reduce(__global const float* part, const int blocks, const int count, const float beta,
                             __global float* dw) {
  const int j = get_global_id(0);
  if (j >= count) return;
  float acc = 0.0f;
  for (int b = 0; b < blocks; ++b) acc += part[(long)b * count + j];
  ACCUMULATE(dw[j], beta, acc);
}
