// Relative-position multi-head attention of STTR (MultiheadAttentionRelative), the pieces around the products.
//
// Layout: B sequences of length W with C = E * D channels, rows [B * W, C]; the projections q | k | v are the
// columns of one [B * W, 3C] buffer. Logits are [B, E, W, W] (query i, key j). The relative encodings (2W - 1 rows,
// offset i - j at row W - 1 - i + j, as PositionEncodingSine1DRelative) are projected once with the q/k weights
// (table T, and R = T with its rows reversed). Every relative term then reads one table at row W - 1 + i - j, so
// for a fixed i (or j) the rows it needs are consecutive: on the general path the banded products run as gemms
// batched over i (or j) whose output is reversed along the other index (see runtime/ops_attention.cpp) and the
// kernels here combine them and apply the mask and the softmax; one kernel computes the three products, the
// combine and the softmax per row tile in registers for any W (attn_logits_softmax). The rest form the gradients
// (for W % 16 == 0 mostly attn_softmax_bwd_block). 1-D launches, local size 64, except the block kernels
// (attn_qkv_transposed, attn_logits_softmax, attn_softmax_bwd_block with its 16 x 16 blocks in registers; local
// size 8, see ops_attention.cpp) and the tile transpose (16 x 16).
#include "colsum.h"
#include "common.h"

// out[p, k] for p < 2W - 1, k < F: feature k of offset W - 1 - p (PositionEncodingSine1DRelative, no
// normalisation): x / temperature^(2 floor(k/2) / F), sine for even k, cosine for odd k.
__kernel void pos_enc_sine(__global float* out, const int W, const int F, const float temperature) {
  const int id = get_global_id(0);
  if (id >= (2 * W - 1) * F) return;
  const int p = id / F;
  const int k = id % F;
  const float dim_t = pow(temperature, (float)(2 * (k / 2)) / (float)F);
  const float v = (float)(W - 1 - p) / dim_t;
  out[id] = (k % 2 == 0) ? sin(v) : cos(v);
}

// dst[r, c] = src[rows - 1 - r, c] (dst and src distinct, both row-major [rows, cols]).
__kernel void reverse_rows(__global const float* src, __global float* dst, const int rows, const int cols) {
  const int id = get_global_id(0);
  if (id >= rows * cols) return;
  const int r = id / cols;
  const int c = id % cols;
  dst[id] = src[(rows - 1 - r) * cols + c];
}

// dst[c * ld + r] = src[reverse ? rows - 1 - r : r, c] for r < rows, 0 for rows <= r < ld (dst [cols, ld], src
// [rows, cols], distinct): a table transposed, optionally with its rows reversed first, its rows padded to ld.
// One work-item per element of dst (writes contiguous).
__kernel void transpose_rows(__global const float* src, __global float* dst, const int rows, const int cols,
                             const int reverse, const int ld) {
  const int id = get_global_id(0);
  if (id >= ld * cols) return;
  const int c = id / ld;
  const int r = id % ld;
  dst[id] = r < rows ? src[(reverse ? rows - 1 - r : r) * cols + c] : 0.0f;
}

// y[r * ld + off + c] = value for r < rows, c < cols.
__kernel void fill_block(__global float* y, const int rows, const int cols, const int ld, const int off,
                         const float value) {
  const int id = get_global_id(0);
  if (id >= rows * cols) return;
  y[(id / cols) * ld + off + id % cols] = value;
}

// Per (b, e, i, j) (one work-item per logit, so that consecutive work-items read consecutive memory):
//   L[b,e,i,j] = scale * (QK[b,e,i,j] + (QKR[b,e,i,W-1-j] + KQR[b,e,j,W-1-i]))  (-inf where causal && j > i)
// in place in L (which holds QK). The general path (ENDODEPTH_ATTN_BLOCKS=0); attn_logits_softmax below is the
// one that runs.
__kernel void attn_logits_combine(__global float* L, __global const float* QKR, __global const float* KQR,
                                  const int has_rel, const int BE, const int W, const float scale, const int causal) {
  const int id = get_global_id(0);
  if (id >= BE * W * W) return;
  const int j = id % W;
  const int i = (id / W) % W;
  const int base = id - i * W - j;
  float t = L[id];
  if (has_rel) t += QKR[base + i * W + (W - 1 - j)] + KQR[base + j * W + (W - 1 - i)];
  L[id] = (causal && j > i) ? -INFINITY : scale * t;
}

// --- 16-wide helpers (float16 along the contiguous index; sums and maxima in a fixed order) ----------------------

// (a.s0, b.s0, a.s1, b.s1, ..., a.s7, b.s7) and the same of lanes 8..15: one two-source shuffle each.
#define ZIP_LO(a, b) \
  (float16)(a.s0, b.s0, a.s1, b.s1, a.s2, b.s2, a.s3, b.s3, a.s4, b.s4, a.s5, b.s5, a.s6, b.s6, a.s7, b.s7)
#define ZIP_HI(a, b) \
  (float16)(a.s8, b.s8, a.s9, b.s9, a.sa, b.sa, a.sb, b.sb, a.sc, b.sc, a.sd, b.sd, a.se, b.se, a.sf, b.sf)
#define REVERSE16(v) ((v).sfedcba9876543210)

// Transposes the 16 x 16 block r[row].s(lane) in registers: afterwards r[l].s(m) is the former r[m].s(l). Each
// stage interleaves rows k and k + 8 into rows 2k, 2k + 1, which rotates the 8-bit (row, lane) address left by
// one bit; four stages swap the row and lane bits: 64 two-source shuffles, where gathering each column lane by
// lane takes 16 x 15 single-lane inserts.
inline void transpose16(float16* r) {
#pragma unroll
  for (int stage = 0; stage < 4; ++stage) {
    float16 t[16];
#pragma unroll
    for (int k = 0; k < 8; ++k) {
      t[2 * k] = ZIP_LO(r[k], r[k + 8]);
      t[2 * k + 1] = ZIP_HI(r[k], r[k + 8]);
    }
#pragma unroll
    for (int k = 0; k < 16; ++k) r[k] = t[k];
  }
}

// Softmax of one row x[0..n) in place, any n: 16-wide for the first 16 floor(n / 16) entries, scalar for the
// tail. Three passes (max; exp once, stored, and the sum: 16 lane partial sums over the vectors, then the tail,
// then the lanes halving; normalise by division). A row that is entirely -inf gives zeros.
inline void softmax_row_v16(__global float* x, const int n) {
  const int nv = n & ~15;
  float16 mv = (float16)(-INFINITY);
  for (int j = 0; j < nv; j += 16) mv = fmax(mv, vload16(0, x + j));
  float m = hmax16(mv);
  for (int j = nv; j < n; ++j) m = fmax(m, x[j]);
  if (m == -INFINITY) {
    for (int j = 0; j < nv; j += 16) vstore16((float16)(0.0f), 0, x + j);
    for (int j = nv; j < n; ++j) x[j] = 0.0f;
    return;
  }
  float16 sv = (float16)(0.0f);
  for (int j = 0; j < nv; j += 16) {
    const float16 e = exp(vload16(0, x + j) - m);
    vstore16(e, 0, x + j);
    sv += e;
  }
  float st = 0.0f;
  for (int j = nv; j < n; ++j) {
    const float e = exp(x[j] - m);
    x[j] = e;
    st += e;
  }
  const float s = hsum16(sv) + st;
  for (int j = 0; j < nv; j += 16) vstore16(vload16(0, x + j) / s, 0, x + j);
  for (int j = nv; j < n; ++j) x[j] = x[j] / s;
}

// XT[b, c, j] = QKV[(b * W + j) * 3C + part C + c] for j < W, 0 for W <= j < Wp: the keys (part 1) or the values
// (part 2) transposed per sequence ([B, C, Wp], Wp = W rounded up to 16), so that attn_logits_softmax and
// attn_softmax_bwd_block load 16 consecutive tokens of one channel as a vector. One work-item per block of 16
// tokens x 16 channels (channel blocks fastest, so that neighbouring work-items read neighbouring lines): 16 row
// loads (zeros past W), transposed in registers, 16 row stores; a last partial channel block (C % 16 != 0)
// element by element.
__kernel void attn_qkv_transposed(__global const float* QKV, __global float* XT, const int B, const int W,
                                  const int Wp, const int C, const int part) {
  const int ncb = (C + 15) / 16, njb = Wp / 16;
  const int id = get_global_id(0);
  if (id >= B * njb * ncb) return;
  const int c0 = (id % ncb) * 16;
  const int j0 = (id / ncb) % njb * 16;
  const int b = id / (ncb * njb);
  const int nj = min(16, W - j0);  // tokens of the block inside the sequence
  __global const float* src = QKV + ((size_t)b * W + j0) * 3 * C + part * C + c0;  // x[j0 + jj, c0 + l]
  __global float* dst = XT + ((size_t)b * C + c0) * Wp + j0;                       // XT[c0 + l, j0 + jj]
  if (c0 + 16 <= C) {
    float16 r[16];
#pragma unroll
    for (int jj = 0; jj < 16; ++jj) r[jj] = jj < nj ? vload16(0, src + (size_t)jj * 3 * C) : (float16)(0.0f);
    transpose16(r);  // r[l].s(jj) = x[j0 + jj, c0 + l]
#pragma unroll
    for (int l = 0; l < 16; ++l) vstore16(r[l], 0, dst + (size_t)l * Wp);
  } else {
    for (int l = 0; l < C - c0; ++l)
      for (int jj = 0; jj < 16; ++jj) dst[(size_t)l * Wp + jj] = jj < nj ? src[(size_t)jj * 3 * C + l] : 0.0f;
  }
}

// Rows of attn_logits_softmax's register tile: 3 ATTN_ROWS float16 accumulators, 12 AVX2 registers at 2 (2, 4 and
// 8 measured alike on AVX-512 as one tile per work-item). A work-item does a block of ATTN_BLOCK rows.
#define ATTN_ROWS 2
#define ATTN_BLOCK 16

// The logits computed and softmaxed in one pass, any W, without the [B, E, W, W] products QK, QKR and KQR in
// memory: one work-item per (b, e, block of ATTN_BLOCK rows i0 ..) (global size B E ceil(W / ATTN_BLOCK), local
// size kFusedLocal). Per block of 16 keys j0 .. j0 + 15, per ATTN_ROWS rows of the block, for d = 0 .. D - 1 in
// order (q, k from QKV [B W, 3C], head e at columns e D and C + e D; KT from attn_qkv_transposed, part 1, rows
// padded to Wp = W rounded up to 16; TT = the projected encodings transposed, [2C, Pt] with Pt >= W + Wp - 1,
// with the reversal that makes both banded terms read column W - 1 - i + j of it, see ops_attention.cpp):
//   QK[i, j]  += q[i, d] * KT[d, j]                  (a broadcast times the key vector)
//   QKR[i, j] += q[i, d] * TT[C + e D + d, W-1-i+j]   (a broadcast times a window of the k_r table)
//   KQR[i, j] += KT[d, j] * TT[e D + d, W-1-i+j]      (the key vector times a window of the q_r table)
// each an fma chain from zero, the order and operands of the products the other path runs as gemms (their
// gemm_tile family computes every entry as the same chain), then scale * (QK + (QKR + KQR)) and the causal mask.
// Lanes of a last partial key block (keys from W on: KT's zero padding, TT's columns up to W + Wp - 2, zeros from
// 2W - 1 on) are computed and not stored; rows of a last partial row block past W are computed as row W - 1 and
// not stored.
// The key block outside the rows keeps what they share in L1 (KT's 16 columns, the tables' windows: 31 columns
// for 16 rows), where a loop over all keys per row pair streams all of KT and both tables from L2 for every pair
// (at W = 320: 79 against 36 ms a launch, profiled). The block's rows (16 W floats, 20 KB at W = 320) are then
// softmaxed as attn_softmax does (softmax_row_v16): on a CPU the same bits as the gemms + attn_logits_combine +
// attn_softmax. With `softmax` 0 the logits are left in L (for attn_raw_sum + attn_softmax).
__kernel void attn_logits_softmax(__global float* L, __global const float* QKV, __global const float* KT,
                                  __global const float* TT, const int has_rel, const int B, const int E,
                                  const int W, const int Wp, const int Pt, const int D, const float scale,
                                  const int causal, const int softmax) {
  const int nb = (W + ATTN_BLOCK - 1) / ATTN_BLOCK;
  const int id = get_global_id(0);
  if (id >= B * E * nb) return;
  const int be = id / nb;
  const int b = be / E, e = be % E;
  const int i0 = (id % nb) * ATTN_BLOCK;
  const int rows = min(ATTN_BLOCK, W - i0);  // rows of the block inside the sequence
  const int C = E * D, C3 = 3 * C;
  __global const float* q = QKV + ((size_t)b * W + i0) * C3 + e * D;  // q[i0 + r, d] at q[r * C3 + d]
  __global const float* kt = KT + ((size_t)b * C + e * D) * Wp;         // KT[d, j] at kt[d * Wp + j]
  __global const float* xq = TT + (size_t)(C + e * D) * Pt + (W - 1 - i0);  // row d, column W-1-i0+j: d * Pt + j
  __global const float* xk = TT + (size_t)(e * D) * Pt + (W - 1 - i0);
  __global float* Lb = L + ((size_t)be * W + i0) * W;
  const int16 lane = (int16)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
  for (int j0 = 0; j0 < W; j0 += 16) {
    for (int g = 0; g < rows; g += ATTN_ROWS) {  // rows i0 + g + r
      int rr[ATTN_ROWS];                         // the row each accumulator computes (clamped to the block)
#pragma unroll
      for (int r = 0; r < ATTN_ROWS; ++r) rr[r] = min(g + r, rows - 1);
      float16 aq[ATTN_ROWS], ar[ATTN_ROWS], ak[ATTN_ROWS];
#pragma unroll
      for (int r = 0; r < ATTN_ROWS; ++r) aq[r] = ar[r] = ak[r] = (float16)(0.0f);
      if (has_rel) {
        for (int d = 0; d < D; ++d) {
          const float16 kv = vload16(0, kt + d * Wp + j0);
#pragma unroll
          for (int r = 0; r < ATTN_ROWS; ++r) {
            const float16 qs = (float16)(q[rr[r] * C3 + d]);
            const int o = d * Pt + j0 - rr[r];  // column W-1-(i0+rr)+j0 of row d
            aq[r] = fma(qs, kv, aq[r]);
            ar[r] = fma(qs, vload16(0, xq + o), ar[r]);
            ak[r] = fma(kv, vload16(0, xk + o), ak[r]);
          }
        }
      } else {
        for (int d = 0; d < D; ++d) {
          const float16 kv = vload16(0, kt + d * Wp + j0);
#pragma unroll
          for (int r = 0; r < ATTN_ROWS; ++r) aq[r] = fma((float16)(q[rr[r] * C3 + d]), kv, aq[r]);
        }
      }
#pragma unroll
      for (int r = 0; r < ATTN_ROWS; ++r) {
        if (g + r >= rows) break;
        float16 t = aq[r];
        if (has_rel) t += ar[r] + ak[r];
        t *= scale;
        if (causal) t = select(t, (float16)(-INFINITY), lane + j0 > i0 + g + r);
        __global float* out = Lb + (size_t)(g + r) * W + j0;
        if (j0 + 16 <= W) {
          vstore16(t, 0, out);
        } else {
          float v[16];
          vstore16(t, 0, v);
          for (int l = 0; l < W - j0; ++l) out[l] = v[l];
        }
      }
    }
  }
  if (!softmax) return;
  for (int r = 0; r < rows; ++r) softmax_row_v16(Lb + (size_t)r * W, W);
}

// raw[b,i,j] = sum_e L[b,e,i,j] (the raw logits summed over heads, -inf where masked).
__kernel void attn_raw_sum(__global const float* L, __global float* raw, const int B, const int E, const int W) {
  const int id = get_global_id(0);
  if (id >= B * W * W) return;
  const int WW = W * W;
  const int b = id / WW;
  const int ij = id % WW;
  float s = 0.0f;
  for (int e = 0; e < E; ++e) s += L[(b * E + e) * WW + ij];
  raw[id] = s;
}

// Softmax of each row of W in place (any W), one work-item per row: softmax_row_v16 (16-wide, scalar tail). A row
// that is entirely -inf gives zeros.
__kernel void attn_softmax(__global float* L, const int rows, const int W) {
  const int r = get_global_id(0);
  if (r >= rows) return;
  softmax_row_v16(L + (size_t)r * W, W);
}

// sum_j y[j] * g[j] over a row of n, any n: 16 lane partial sums (fma) over the vectors, the lanes halving, then
// the scalar tail (a fixed order).
inline float row_dot_v16(__global const float* y, __global const float* g, const int n) {
  const int nv = n & ~15;
  float16 dv = (float16)(0.0f);
  for (int j = 0; j < nv; j += 16) dv = fma(vload16(0, y + j), vload16(0, g + j), dv);
  float d = hsum16(dv);
  for (int j = nv; j < n; ++j) d = fma(y[j], g[j], d);
  return d;
}

// Gradient of the unscaled logit sum S (L = scale * S + mask), one work-item per row (b, e, i), any W (16-wide,
// scalar tail):
//   G[b,e,i,j] = scale * (A * (dA - sum_j A dA) + graw[b,i,j])
// with either part absent (has_dA / has_graw). The general path; attn_softmax_bwd_block is the W % 16 == 0 one.
__kernel void attn_softmax_bwd(__global const float* A, __global const float* dA, const int has_dA,
                               __global const float* graw, const int has_graw, __global float* G, const int rows,
                               const int E, const int W, const float scale) {
  const int r = get_global_id(0);
  if (r >= rows) return;
  const int i = r % W;
  const int b = r / (E * W);
  __global const float* ar = A + (size_t)r * W;
  __global const float* dr = dA + (size_t)r * W;
  __global const float* rr = graw + ((size_t)b * W + i) * W;
  __global float* gr = G + (size_t)r * W;
  const float d = has_dA ? row_dot_v16(ar, dr, W) : 0.0f;
  const int nv = W & ~15;
  for (int j = 0; j < nv; j += 16) {
    const float16 sm = has_dA ? vload16(0, ar + j) * (vload16(0, dr + j) - d) : (float16)(0.0f);
    vstore16(scale * (sm + (has_graw ? vload16(0, rr + j) : (float16)(0.0f))), 0, gr + j);
  }
  for (int j = nv; j < W; ++j) {
    const float sm = has_dA ? ar[j] * (dr[j] - d) : 0.0f;
    gr[j] = scale * (sm + (has_graw ? rr[j] : 0.0f));
  }
}

// The W % 16 == 0 path of the dA product, attn_softmax_bwd, attn_reverse_last and attn_transpose_reverse, fused:
// one work-item per (b, e, block of 16 rows i0 .. i0 + 15) (global size BE * W / 16, the fixed local size of
// attn_logits_softmax):
//   1. when has_dA, the block of dA = dO v^T (dO [B W, C], head e at columns e D; VT from attn_qkv_transposed,
//      part 2) into the block's rows of G: per 4 rows (8 AVX2 registers) and 16 keys, for d = 0 .. D - 1 in order,
//      dA[i, j..] += dO[i, d] * VT[d, j..], the fma chain from zero of the gemm the general path runs;
//   2. the 16 row dots (row_dot_v16, as the general path) of A and dA;
//   3. the 16 rows of G, 16-wide (the general path's expression), over dA in place;
//   4. when has_rel, from the block just written (16 W floats, 8 KB at W = 128, in L1), per block of 16 columns
//      j0: RG[i, W-16-j0 ..] = the row vector reversed, and the 16 x 16 block transposed in registers to
//      GT[j0 + l, W-16-i0 ..] (GT[j, n] = G[W-1-n, j]: lane m of that vector is row i = i0+15-m, so the
//      transposed column is stored reversed).
// Bit-identical to the general path (its gemm for dA, then the three kernels).
__kernel void attn_softmax_bwd_block(__global const float* A, __global const float* dO, __global const float* VT,
                                     const int has_dA, __global const float* graw, const int has_graw,
                                     __global float* G, __global float* RG, __global float* GT, const int has_rel,
                                     const int BE, const int E, const int W, const int D, const float scale) {
  const int nb = W / 16;
  const int id = get_global_id(0);
  if (id >= BE * nb) return;
  const int be = id / nb;
  const int i0 = (id % nb) * 16;
  const size_t base = (size_t)be * W * W + (size_t)i0 * W;  // row i0 of the block
  __global const float* ab = A + base;
  __global const float* rb = graw + (size_t)(be / E) * W * W + (size_t)i0 * W;
  __global float* gb = G + base;
  if (has_dA) {
    const int b = be / E, e = be % E, C = E * D;
    __global const float* go = dO + ((size_t)b * W + i0) * C + e * D;  // dO[i0 + r, d] at go[r * C + d]
    __global const float* vt = VT + ((size_t)b * C + e * D) * W;       // VT[d, j] at vt[d * W + j]
    for (int r0 = 0; r0 < 16; r0 += 4) {
      for (int j0 = 0; j0 < W; j0 += 16) {
        float16 acc[4];
#pragma unroll
        for (int r = 0; r < 4; ++r) acc[r] = (float16)(0.0f);
        for (int d = 0; d < D; ++d) {
          const float16 v = vload16(0, vt + d * W + j0);
#pragma unroll
          for (int r = 0; r < 4; ++r) acc[r] = fma((float16)(go[(r0 + r) * C + d]), v, acc[r]);
        }
#pragma unroll
        for (int r = 0; r < 4; ++r) vstore16(acc[r], 0, gb + (r0 + r) * W + j0);
      }
    }
  }
  for (int r = 0; r < 16; ++r) {
    const int o = r * W;
    const float d = has_dA ? row_dot_v16(ab + o, gb + o, W) : 0.0f;
    for (int j = 0; j < W; j += 16) {
      const float16 sm = has_dA ? vload16(0, ab + o + j) * (vload16(0, gb + o + j) - d) : (float16)(0.0f);
      vstore16(scale * (sm + (has_graw ? vload16(0, rb + o + j) : (float16)(0.0f))), 0, gb + o + j);
    }
  }
  if (!has_rel) return;
  __global float* rg = RG + base;
  __global float* gt = GT + (size_t)be * W * W + (W - 16 - i0);
  for (int j0 = 0; j0 < W; j0 += 16) {
    float16 g[16];
#pragma unroll
    for (int r = 0; r < 16; ++r) {
      g[r] = vload16(0, gb + r * W + j0);
      vstore16(REVERSE16(g[r]), 0, rg + r * W + (W - 16 - j0));
    }
    transpose16(g);  // g[l].s(r) = G[i0 + r, j0 + l]
#pragma unroll
    for (int l = 0; l < 16; ++l) vstore16(REVERSE16(g[l]), 0, gt + (size_t)(j0 + l) * W);
  }
}

// RG[b,e,i,n] = G[b,e,i,W-1-n]: the gradient of the banded product QKR (general path).
__kernel void attn_reverse_last(__global const float* G, __global float* RG, const int BE, const int W) {
  const int id = get_global_id(0);
  if (id >= BE * W * W) return;
  const int n = id % W;
  RG[id] = G[id - n + (W - 1 - n)];
}

#define TR_TILE 16  // attn_transpose_reverse runs TR_TILE x TR_TILE work-groups

// GT[be,j,n] = G[be,W-1-n,j]: the gradient of the banded product KQR (a transpose through a local tile, so that
// reads and writes are both contiguous). Global size (W, W, BE) rounded up to the tile (general path).
__kernel void attn_transpose_reverse(__global const float* G, __global float* GT, const int W) {
  __local float tile[TR_TILE][TR_TILE + 1];
  const int lx = get_local_id(0), ly = get_local_id(1);
  const int j0 = get_group_id(0) * TR_TILE;  // columns of G = rows of GT
  const int n0 = get_group_id(1) * TR_TILE;  // reversed rows of G = columns of GT
  const size_t base = (size_t)get_global_id(2) * W * W;
  if (j0 + lx < W && n0 + ly < W) tile[ly][lx] = G[base + (size_t)(W - 1 - (n0 + ly)) * W + j0 + lx];
  barrier(CLK_LOCAL_MEM_FENCE);
  if (j0 + ly < W && n0 + lx < W) GT[base + (size_t)(j0 + ly) * W + n0 + lx] = tile[lx][ly];
}

// Band reduction of P[t][n][k] (t, n < W, k < D, from a gemm batched over t): for every table row Q < 2W - 1,
//   dst[row(Q) * ld + off + k] = sum_{t + n = Q} P[t][n][k],   row(Q) = reverse ? 2W - 2 - Q : Q
// (overwrites; a fixed summation order).
__kernel void attn_band_reduce(__global const float* P, __global float* dst, const int W, const int D, const int ld,
                               const int off, const int reverse) {
  const int id = get_global_id(0);
  if (id >= (2 * W - 1) * D) return;
  const int Q = id / D;
  const int k = id % D;
  const int t0 = max(0, Q - W + 1);
  const int t1 = min(W - 1, Q);
  float acc = 0.0f;
  for (int t = t0; t <= t1; ++t) acc += P[((size_t)t * W + (Q - t)) * D + k];
  const int row = reverse ? 2 * W - 2 - Q : Q;
  dst[row * ld + off + k] = acc;
}
