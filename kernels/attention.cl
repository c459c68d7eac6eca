// Relative-position multi-head attention of STTR (MultiheadAttentionRelative), the pieces around the products.
//
// Layout: B sequences of length W with C = E * D channels, rows [B * W, C]; the projections q | k | v are the
// columns of one [B * W, 3C] buffer. Logits are [B, E, W, W] (query i, key j). The relative encodings (2W - 1 rows,
// offset i - j at row W - 1 - i + j, as PositionEncodingSine1DRelative) are projected once with the q/k weights
// (table T, and R = T with its rows reversed). Every relative term then reads one table at row W - 1 + i - j, so
// for a fixed i (or j) the rows it needs are consecutive: the banded products run as gemms batched over i (or j)
// whose output is reversed along the other index, see runtime/ops_attention.cpp. The kernels here combine those
// products, apply the mask and the softmax, and form the gradients of the banded products.
// 1-D launches, local size 64.
#include "colsum.h"
#include "common.h"
#include "softmax_rows.h"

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

// y[r * ld + off + c] = value for r < rows, c < cols.
__kernel void fill_block(__global float* y, const int rows, const int cols, const int ld, const int off,
                         const float value) {
  const int id = get_global_id(0);
  if (id >= rows * cols) return;
  y[(id / cols) * ld + off + id % cols] = value;
}

// Per (b, e, i, j) (one work-item per logit, so that consecutive work-items read consecutive memory):
//   L[b,e,i,j] = scale * (QK[b,e,i,j] + QKR[b,e,i,W-1-j] + KQR[b,e,j,W-1-i])  (-inf where causal && j > i)
// in place in L (which holds QK).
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

// Softmax of each row of W in place, one work-item per row (measured faster on PoCL than a work-group per row
// with barrier reductions). Three passes (max, sum, normalise) so nothing but the result is written; a row that is
// entirely -inf gives zeros.
__kernel void attn_softmax(__global float* L, const int rows, const int W) {
  const int r = get_global_id(0);
  if (r >= rows) return;
  __global float* x = L + (size_t)r * W;
  float m = -INFINITY;
  for (int j = 0; j < W; ++j) m = fmax(m, x[j]);
  if (m == -INFINITY) {
    for (int j = 0; j < W; ++j) x[j] = 0.0f;
    return;
  }
  float s = 0.0f;
  for (int j = 0; j < W; ++j) s += exp(x[j] - m);
  for (int j = 0; j < W; ++j) x[j] = exp(x[j] - m) / s;
}

// Gradient of the unscaled logit sum S (L = scale * S + mask), one work-item per row (b, e, i):
//   G[b,e,i,j] = scale * (A * (dA - sum_j A dA) + graw[b,i,j])
// with either part absent (has_dA / has_graw).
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
  const float d = has_dA ? row_dot(ar, dr, W) : 0.0f;
  for (int j = 0; j < W; ++j) {
    const float sm = has_dA ? ar[j] * (dr[j] - d) : 0.0f;
    gr[j] = scale * (sm + (has_graw ? rr[j] : 0.0f));
  }
}

// RG[b,e,i,n] = G[b,e,i,W-1-n]: the gradient of the banded product QKR.
__kernel void attn_reverse_last(__global const float* G, __global float* RG, const int BE, const int W) {
  const int id = get_global_id(0);
  if (id >= BE * W * W) return;
  const int n = id % W;
  RG[id] = G[id - n + (W - 1 - n)];
}

#define TR_TILE 16  // attn_transpose_reverse runs TR_TILE x TR_TILE work-groups

// GT[be,j,n] = G[be,W-1-n,j]: the gradient of the banded product KQR (a transpose through a local tile, so that
// reads and writes are both contiguous). Global size (W, W, BE) rounded up to the tile.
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
