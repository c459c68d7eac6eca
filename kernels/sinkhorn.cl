// Log-domain Sinkhorn optimal transport with a learnable dustbin score (RegressionHead._optimal_transport of the
// official STTR): the W x W logits of a sequence get a last row and column of phi; marginals 1/(2W) per pixel and
// 1/2 for the dustbin (float32 as PyTorch computes them); `iters` iterations of
//   v_t = log_nu - LSE_i(S + u_{t-1}),  u_t = log_mu - LSE_j(S + v_t)   (columns first, then rows, u_0 = 0);
// out = exp(S + u + v + log(2W)).
// One work-group of SK_LOCAL work-items per sequence; the iterates u_t, v_t are stored in global memory (for the
// backward) and shared within the work-group through barriers. Work-items always stride over the contiguous index
// (PoCL runs a work-group as loops over its work-items, vectorised across them): column passes read S, row passes
// read its transpose ST (built once by the forward, kept for the backward).
#include "common.h"

#define SK_LOCAL 64  // the host launches work-groups of this size

inline float sk_sim(__global const float* a, const int W, const int i, const int j, const float phi) {
  return (i < W && j < W) ? a[i * W + j] : phi;
}

// log of the marginal of index i: lpix = log(1 / (2W)) for pixels, lbin = log(W / (2W)) for the dustbin (computed
// once per kernel, float32 as PyTorch's marginal.log()).
inline float sk_logmarg(const int i, const int W, const float lpix, const float lbin) {
  return i < W ? lpix : lbin;
}

// attn [S, W, W]; out [S, W+1, W+1]; U, V [S, iters + 1, W + 1] (row t holds u_t, v_t; v_0 is unused);
// ST [S, W+1, W+1]: ST[j][i] = S[i][j].
__kernel void sinkhorn_fwd(__global const float* attn, __global const float* phi_p, __global float* out,
                           __global float* U, __global float* V, __global float* ST, const int W, const int iters) {
  const int s = get_group_id(0);
  const int lid = get_local_id(0);
  const int n = W + 1;
  __global const float* a = attn + (size_t)s * W * W;
  __global float* o = out + (size_t)s * n * n;
  __global float* u = U + (size_t)s * (iters + 1) * n;
  __global float* v = V + (size_t)s * (iters + 1) * n;
  __global float* st = ST + (size_t)s * n * n;
  const float phi = phi_p[0];
  const float lpix = log(1.0f / (float)(2 * W));
  const float lbin = log((float)W / (float)(2 * W));
  for (int i = lid; i < n; i += SK_LOCAL) {
    u[i] = 0.0f;
    v[i] = 0.0f;
  }
  for (int j = lid; j < n; j += SK_LOCAL) {
    for (int i = 0; i < n; ++i) st[j * n + i] = sk_sim(a, W, i, j, phi);
  }
  barrier(CLK_GLOBAL_MEM_FENCE);
  for (int t = 1; t <= iters; ++t) {
    __global const float* up = u + (t - 1) * n;
    __global float* vt = v + t * n;
    __global float* ut = u + t * n;
    for (int j = lid; j < n; j += SK_LOCAL) {  // columns: LSE over i
      float m = -INFINITY;
      for (int i = 0; i < n; ++i) m = fmax(m, sk_sim(a, W, i, j, phi) + up[i]);
      const float sh = isinf(m) ? 0.0f : m;
      float acc = 0.0f;
      for (int i = 0; i < n; ++i) acc += exp(sk_sim(a, W, i, j, phi) + up[i] - sh);
      vt[j] = sk_logmarg(j, W, lpix, lbin) - (log(acc) + sh);
    }
    barrier(CLK_GLOBAL_MEM_FENCE);
    for (int i = lid; i < n; i += SK_LOCAL) {  // rows: LSE over j
      float m = -INFINITY;
      for (int j = 0; j < n; ++j) m = fmax(m, st[j * n + i] + vt[j]);
      const float sh = isinf(m) ? 0.0f : m;
      float acc = 0.0f;
      for (int j = 0; j < n; ++j) acc += exp(st[j * n + i] + vt[j] - sh);
      ut[i] = sk_logmarg(i, W, lpix, lbin) - (log(acc) + sh);
    }
    barrier(CLK_GLOBAL_MEM_FENCE);
  }
  __global const float* uT = u + iters * n;
  __global const float* vT = v + iters * n;
  const float l2w = log((float)(2 * W));
  for (int idx = lid; idx < n * n; idx += SK_LOCAL) {
    const int i = idx / n;
    const int j = idx % n;
    o[idx] = exp(sk_sim(a, W, i, j, phi) + uT[i] + vT[j] + l2w);
  }
}

// Backward through the iterations with the stored iterates. With P = dL/d(log out) = gout * out:
//   dS = P, du = row sums of P, dv = column sums of P; then for t = iters .. 1:
//   through u_t: A = exp(S + v_t + u_t - log_mu) (row softmax): dS -= du A, dv_t = [t = iters] dv - sum_i du A;
//   through v_t: B = exp(S + u_{t-1} + v_t - log_nu) (column softmax): dS -= dv B, du_{t-1} = -sum_j dv B.
// The column-pass terms accumulate in DC [S, W+1, W+1] (row-major, starting from P), the row-pass terms in DR
// (transposed, starting from 0), so every pass writes contiguously; dS = DC + DR^T. DU, DV [S, W+1] are scratch.
// dattn = dS[:W, :W] (with beta, if write_dattn); phi_part[s] = the sum of dS over the last row and column
// (finished by sinkhorn_phi_final).
__kernel void sinkhorn_bwd(__global const float* attn, __global const float* phi_p, __global const float* out,
                           __global const float* gout, __global const float* U, __global const float* V,
                           __global const float* ST, __global float* DC, __global float* DR, __global float* DU,
                           __global float* DV, const int W, const int iters, const int write_dattn, const float beta,
                           __global float* dattn, __global float* phi_part) {
  const int s = get_group_id(0);
  const int lid = get_local_id(0);
  const int n = W + 1;
  __global const float* a = attn + (size_t)s * W * W;
  __global const float* o = out + (size_t)s * n * n;
  __global const float* go = gout + (size_t)s * n * n;
  __global const float* u = U + (size_t)s * (iters + 1) * n;
  __global const float* v = V + (size_t)s * (iters + 1) * n;
  __global const float* st = ST + (size_t)s * n * n;
  __global float* dc = DC + (size_t)s * n * n;
  __global float* dr = DR + (size_t)s * n * n;
  __global float* du = DU + (size_t)s * n;
  __global float* dv = DV + (size_t)s * n;
  const float phi = phi_p[0];
  const float lpix = log(1.0f / (float)(2 * W));
  const float lbin = log((float)W / (float)(2 * W));
  for (int idx = lid; idx < n * n; idx += SK_LOCAL) {
    dc[idx] = go[idx] * o[idx];
    dr[idx] = 0.0f;
  }
  barrier(CLK_GLOBAL_MEM_FENCE);
  for (int i = lid; i < n; i += SK_LOCAL) {
    float acc = 0.0f;
    for (int j = 0; j < n; ++j) acc += dc[i * n + j];
    du[i] = acc;
  }
  for (int j = lid; j < n; j += SK_LOCAL) {
    float acc = 0.0f;
    for (int i = 0; i < n; ++i) acc += dc[i * n + j];
    dv[j] = acc;
  }
  barrier(CLK_GLOBAL_MEM_FENCE);
  for (int t = iters; t >= 1; --t) {
    __global const float* ut = u + t * n;
    __global const float* up = u + (t - 1) * n;
    __global const float* vt = v + t * n;
    for (int j = lid; j < n; j += SK_LOCAL) {  // through u_t (work-items over columns j)
      float acc = 0.0f;
      for (int i = 0; i < n; ++i) {
        const float x = du[i] * exp(sk_sim(a, W, i, j, phi) + vt[j] + ut[i] - sk_logmarg(i, W, lpix, lbin));
        dc[i * n + j] -= x;
        acc += x;
      }
      dv[j] = (t == iters ? dv[j] : 0.0f) - acc;
    }
    barrier(CLK_GLOBAL_MEM_FENCE);
    for (int i = lid; i < n; i += SK_LOCAL) {  // through v_t (work-items over rows i, reading ST)
      float acc = 0.0f;
      for (int j = 0; j < n; ++j) {
        const float x = dv[j] * exp(st[j * n + i] + up[i] + vt[j] - sk_logmarg(j, W, lpix, lbin));
        dr[j * n + i] -= x;
        acc += x;
      }
      du[i] = -acc;
    }
    barrier(CLK_GLOBAL_MEM_FENCE);
  }
  if (write_dattn) {
    __global float* da = dattn + (size_t)s * W * W;
    for (int idx = lid; idx < W * W; idx += SK_LOCAL) {
      const int i = idx / W;
      const int j = idx % W;
      ACCUMULATE(da[idx], beta, dc[i * n + j] + dr[j * n + i]);
    }
  }
  if (lid == 0) {
    float acc = 0.0f;
    for (int j = 0; j < n; ++j) acc += dc[W * n + j] + dr[j * n + W];
    for (int i = 0; i < W; ++i) acc += dc[i * n + W] + dr[W * n + i];
    phi_part[s] = acc;
  }
}

// dphi = sum_s phi_part[s] in order, written with beta; one work-item.
__kernel void sinkhorn_phi_final(__global const float* phi_part, const int S, const float beta, __global float* dphi) {
  if (get_global_id(0) != 0) return;
  float acc = 0.0f;
  for (int s = 0; s < S; ++s) acc += phi_part[s];
  ACCUMULATE(dphi[0], beta, acc);
}

// ---------------------------------------------------------------------------------------------------------------
// CPU variant (runtime/ops_sinkhorn.cpp picks it for CPU devices; ENDODEPTH_SINKHORN=rows|group overrides): one
// work-item per sequence (local size 1: no barriers, nothing shared), float16 vectors along the contiguous index j
// of S. Column passes (LSE over i) take 16 columns at a time and walk down the rows (one cache line per row; the
// sequence's S stays in L2), row passes reduce a row's vectors and finish with one horizontal reduction. No
// transposed copy is needed, so ST (forward) and DR (backward) are not used; the backward accumulates both passes'
// terms in DC. Columns past the last whole 16 and the dustbin run as scalar loops. Same iterates, same formulas as
// sinkhorn_fwd / sinkhorn_bwd; the rounding differs where sums are vector partial sums and where an exponent's
// argument is grouped differently (the backward's S + v + (u - log_mu)).

// Row i of the (W+1) x (W+1) similarity: S[i][j] for j < W from attn (phi on the dustbin row).
inline float16 sk_row16(__global const float* a, const int W, const int i, const int j0, const float phi) {
  return i < W ? vload16(0, a + (size_t)i * W + j0) : (float16)(phi);
}

// v_t[j] = log_nu_j - LSE_i(S[i][j] + up[i]) for every column j (up = u_{t-1}).
inline void sk_cols_lse(__global const float* a, const int W, const float phi, __global const float* up,
                        __global float* vt, const float lpix, const float lbin) {
  const int n = W + 1;
  const int W16 = W / 16 * 16;
  for (int j0 = 0; j0 < W16; j0 += 16) {
    float16 m = (float16)(-INFINITY);
    for (int i = 0; i < n; ++i) m = fmax(m, sk_row16(a, W, i, j0, phi) + up[i]);
    const float16 sh = select(m, (float16)(0.0f), isinf(m));
    float16 acc = (float16)(0.0f);
    for (int i = 0; i < n; ++i) acc += exp(sk_row16(a, W, i, j0, phi) + up[i] - sh);
    vstore16((float16)(lpix) - (log(acc) + sh), 0, vt + j0);
  }
  for (int j = W16; j < n; ++j) {
    float m = -INFINITY;
    for (int i = 0; i < n; ++i) m = fmax(m, sk_sim(a, W, i, j, phi) + up[i]);
    const float sh = isinf(m) ? 0.0f : m;
    float acc = 0.0f;
    for (int i = 0; i < n; ++i) acc += exp(sk_sim(a, W, i, j, phi) + up[i] - sh);
    vt[j] = sk_logmarg(j, W, lpix, lbin) - (log(acc) + sh);
  }
}

// u_t[i] = log_mu_i - LSE_j(S[i][j] + vt[j]) for every row i.
inline void sk_rows_lse(__global const float* a, const int W, const float phi, __global const float* vt,
                        __global float* ut, const float lpix, const float lbin) {
  const int n = W + 1;
  const int W16 = W / 16 * 16;
  for (int i = 0; i < n; ++i) {
    float16 mv = (float16)(-INFINITY);
    for (int j0 = 0; j0 < W16; j0 += 16) mv = fmax(mv, sk_row16(a, W, i, j0, phi) + vload16(0, vt + j0));
    float m = W16 > 0 ? hmax16(mv) : -INFINITY;
    for (int j = W16; j < n; ++j) m = fmax(m, sk_sim(a, W, i, j, phi) + vt[j]);
    const float sh = isinf(m) ? 0.0f : m;
    float16 av = (float16)(0.0f);
    for (int j0 = 0; j0 < W16; j0 += 16) av += exp(sk_row16(a, W, i, j0, phi) + vload16(0, vt + j0) - sh);
    float acc = W16 > 0 ? hsum16(av) : 0.0f;
    for (int j = W16; j < n; ++j) acc += exp(sk_sim(a, W, i, j, phi) + vt[j] - sh);
    ut[i] = sk_logmarg(i, W, lpix, lbin) - (log(acc) + sh);
  }
}

// attn [S, W, W]; out [S, W+1, W+1]; U, V [S, iters + 1, W + 1] as sinkhorn_fwd. Global size S, local size 1.
__kernel void sinkhorn_fwd_rows(__global const float* attn, __global const float* phi_p, __global float* out,
                                __global float* U, __global float* V, const int W, const int iters, const int S) {
  const int s = get_global_id(0);
  if (s >= S) return;
  const int n = W + 1;
  const int W16 = W / 16 * 16;
  __global const float* a = attn + (size_t)s * W * W;
  __global float* o = out + (size_t)s * n * n;
  __global float* u = U + (size_t)s * (iters + 1) * n;
  __global float* v = V + (size_t)s * (iters + 1) * n;
  const float phi = phi_p[0];
  const float lpix = log(1.0f / (float)(2 * W));
  const float lbin = log((float)W / (float)(2 * W));
  for (int i = 0; i < n; ++i) {
    u[i] = 0.0f;
    v[i] = 0.0f;
  }
  for (int t = 1; t <= iters; ++t) {
    sk_cols_lse(a, W, phi, u + (t - 1) * n, v + t * n, lpix, lbin);
    sk_rows_lse(a, W, phi, v + t * n, u + t * n, lpix, lbin);
  }
  __global const float* uT = u + iters * n;
  __global const float* vT = v + iters * n;
  const float l2w = log((float)(2 * W));
  for (int i = 0; i < n; ++i) {
    const float ui = uT[i] + l2w;
    for (int j0 = 0; j0 < W16; j0 += 16)
      vstore16(exp(sk_row16(a, W, i, j0, phi) + ui + vload16(0, vT + j0)), 0, o + (size_t)i * n + j0);
    for (int j = W16; j < n; ++j) o[(size_t)i * n + j] = exp(sk_sim(a, W, i, j, phi) + ui + vT[j]);
  }
}

// Backward of sinkhorn_fwd_rows, the recursion of sinkhorn_bwd with both passes' terms in DC [S, W+1, W+1]
// (dS = DC); DU, DV [S, W+1] scratch; dattn and phi_part as sinkhorn_bwd. Global size S, local size 1.
__kernel void sinkhorn_bwd_rows(__global const float* attn, __global const float* phi_p, __global const float* out,
                                __global const float* gout, __global const float* U, __global const float* V,
                                __global float* DC, __global float* DU, __global float* DV, const int W,
                                const int iters, const int S, const int write_dattn, const float beta,
                                __global float* dattn, __global float* phi_part) {
  const int s = get_global_id(0);
  if (s >= S) return;
  const int n = W + 1;
  const int W16 = W / 16 * 16;
  __global const float* a = attn + (size_t)s * W * W;
  __global const float* o = out + (size_t)s * n * n;
  __global const float* go = gout + (size_t)s * n * n;
  __global const float* u = U + (size_t)s * (iters + 1) * n;
  __global const float* v = V + (size_t)s * (iters + 1) * n;
  __global float* dc = DC + (size_t)s * n * n;
  __global float* du = DU + (size_t)s * n;
  __global float* dv = DV + (size_t)s * n;
  const float phi = phi_p[0];
  const float lpix = log(1.0f / (float)(2 * W));
  const float lbin = log((float)W / (float)(2 * W));
  const int nn = n * n;
  int idx = 0;
  for (; idx + 16 <= nn; idx += 16) vstore16(vload16(0, go + idx) * vload16(0, o + idx), 0, dc + idx);
  for (; idx < nn; ++idx) dc[idx] = go[idx] * o[idx];
  for (int i = 0; i < n; ++i) {  // du = row sums, dv = column sums of P
    __global const float* r = dc + (size_t)i * n;
    float16 av = (float16)(0.0f);
    for (int j0 = 0; j0 < W16; j0 += 16) av += vload16(0, r + j0);
    float acc = W16 > 0 ? hsum16(av) : 0.0f;
    for (int j = W16; j < n; ++j) acc += r[j];
    du[i] = acc;
  }
  for (int j0 = 0; j0 < W16; j0 += 16) {
    float16 acc = (float16)(0.0f);
    for (int i = 0; i < n; ++i) acc += vload16(0, dc + (size_t)i * n + j0);
    vstore16(acc, 0, dv + j0);
  }
  for (int j = W16; j < n; ++j) {
    float acc = 0.0f;
    for (int i = 0; i < n; ++i) acc += dc[(size_t)i * n + j];
    dv[j] = acc;
  }
  for (int t = iters; t >= 1; --t) {
    __global const float* ut = u + t * n;
    __global const float* up = u + (t - 1) * n;
    __global const float* vt = v + t * n;
    const int last = t == iters;
    // through u_t: x = du_i exp(S + v_t[j] + u_t[i] - log_mu_i), column sums into dv
    for (int j0 = 0; j0 < W16; j0 += 16) {
      const float16 vj = vload16(0, vt + j0);
      float16 acc = (float16)(0.0f);
      for (int i = 0; i < n; ++i) {
        const float ci = ut[i] - sk_logmarg(i, W, lpix, lbin);
        const float16 x = du[i] * exp(sk_row16(a, W, i, j0, phi) + vj + ci);
        __global float* d = dc + (size_t)i * n + j0;
        vstore16(vload16(0, d) - x, 0, d);
        acc += x;
      }
      vstore16((last ? vload16(0, dv + j0) : (float16)(0.0f)) - acc, 0, dv + j0);
    }
    for (int j = W16; j < n; ++j) {
      float acc = 0.0f;
      for (int i = 0; i < n; ++i) {
        const float x = du[i] * exp(sk_sim(a, W, i, j, phi) + vt[j] + ut[i] - sk_logmarg(i, W, lpix, lbin));
        dc[(size_t)i * n + j] -= x;
        acc += x;
      }
      dv[j] = (last ? dv[j] : 0.0f) - acc;
    }
    // through v_t: x = dv_j exp(S + u_{t-1}[i] + v_t[j] - log_nu_j), row sums into du
    for (int i = 0; i < n; ++i) {
      __global float* d = dc + (size_t)i * n;
      const float ui = up[i];
      float16 av = (float16)(0.0f);
      for (int j0 = 0; j0 < W16; j0 += 16) {
        const float16 x = vload16(0, dv + j0) * exp(sk_row16(a, W, i, j0, phi) + ui + vload16(0, vt + j0) - lpix);
        vstore16(vload16(0, d + j0) - x, 0, d + j0);
        av += x;
      }
      float acc = W16 > 0 ? hsum16(av) : 0.0f;
      for (int j = W16; j < n; ++j) {
        const float x = dv[j] * exp(sk_sim(a, W, i, j, phi) + ui + vt[j] - sk_logmarg(j, W, lpix, lbin));
        d[j] -= x;
        acc += x;
      }
      du[i] = -acc;
    }
  }
  if (write_dattn) {
    __global float* da = dattn + (size_t)s * W * W;
    for (int i = 0; i < W; ++i) {
      for (int j0 = 0; j0 < W16; j0 += 16) {
        const float16 g = vload16(0, dc + (size_t)i * n + j0);
        __global float* dst = da + (size_t)i * W + j0;
        vstore16(beta == 0.0f ? g : fma((float16)(beta), vload16(0, dst), g), 0, dst);
      }
      for (int j = W16; j < W; ++j) ACCUMULATE(da[(size_t)i * W + j], beta, dc[(size_t)i * n + j]);
    }
  }
  float acc = 0.0f;
  for (int j = 0; j < n; ++j) acc += dc[(size_t)W * n + j];
  for (int i = 0; i < W; ++i) acc += dc[(size_t)i * n + W];
  phi_part[s] = acc;
}
