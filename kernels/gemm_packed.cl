// Packed GEMM: C[b] = alpha * A[b] * B[b] + beta * C[b], in two variants sharing the packing kernels.
//
// Both operands are first copied ("packed") from any strided view into panels that the compute kernels read
// contiguously, zero-padded to whole tiles (and K to Kp, a multiple of the k-block where one is used):
//   Ap[b][mt][k][r] = A(b, mt * GEMM_MR + r, k)      (GEMM_MR rows of A, k-major, k < Kp)
//   Bp[b][nt][k][c] = B(b, k, nt * GEMM_NR + c)      (GEMM_NR columns of B, k-major, k < Kp)
//
// gemm_tile (CPUs, PoCL): each work-item computes one GEMM_MR x GEMM_NR tile of C in registers: per k, GEMM_NR / 16
// float16 loads of B, GEMM_MR broadcasts of A and GEMM_MR * GEMM_NR / 16 vector FMAs. No local memory: on a CPU it
// is plain memory, and PoCL runs a work-group's items in a loop, so one work-item per work-group (local size 1)
// keeps the tile in vector registers.
//
// Tuning parameters (build options, chosen per device in runtime/gemm_tuning.cpp):
//   GEMM_MR  rows of the register tile (default 8)
//   GEMM_NR  columns of the register tile, a multiple of 16 (default 32): MR * NR / 16 float16 accumulators
//   GEMM_KU  unroll factor of the k loop (default 4)
//
// The tile kernels take an optional bias (has_bias, used with beta == 0): bias[boff + n] is added to every row of
// the product, C = alpha * A * B + bias (the same single rounding as filling C with the bias and accumulating with
// beta 1: a linear layer's or the attention projections' bias without a separate fill pass).
//
// gemm_local (GPUs): 16 x 16 work-items compute a 64 x 64 tile of C (4 x 4 each, strided by 16 so that loads and
// stores coalesce), staging GEMM_KB-deep slices of both panels in local memory. Built with GEMM_MR = GEMM_NR = 64.
//   GEMM_KB  depth of the local-memory k-block (default 16); Kp is a multiple of it
#include "common.h"

#ifndef GEMM_MR
#define GEMM_MR 8
#endif
#ifndef GEMM_NR
#define GEMM_NR 32
#endif
#ifndef GEMM_KU
#define GEMM_KU 4
#endif
#ifndef GEMM_KB
#define GEMM_KB 16
#endif
#define GEMM_NV (GEMM_NR / 16)

// Packing: each work-item copies a run of PACK_RUN consecutive elements along the operand's contiguous dimension
// (`along_k` chooses it, from the strides), so the reads stream through memory whatever the layout.
#define PACK_RUN 16

// A(m, k) -> Ap. along_k: global (ceil(Kp / PACK_RUN), Mt * GEMM_MR, batch), else (ceil(Mp / PACK_RUN), Kp, batch).
__kernel void gemm_pack_a(const int M, const int K, const int Kp, __global const float* A, const int oa,
                          const int sab, const int sam, const int sak, __global float* Ap, const int Mt,
                          const int along_k) {
  const int run = get_global_id(0);
  const int other = get_global_id(1);
  const int b = get_global_id(2);
  const int Mp = Mt * GEMM_MR;
  __global const float* src = A + oa + b * sab;
  __global float* dst = Ap + (size_t)b * Mt * Kp * GEMM_MR;
#if GEMM_MR == 8
  // Fast path for row-major A: the work-item of row m = 8 mt (m % 8 == 0) loads 16 k of each of the panel's 8 rows
  // and writes the 16 x 8 block transposed; the other rows of the panel have nothing left to do.
  if (along_k && sak == 1 && run * PACK_RUN + PACK_RUN <= K) {
    if (other % GEMM_MR != 0) {
      if (other / GEMM_MR * GEMM_MR + GEMM_MR <= M) return;  // done by the panel's first row
    } else if (other + GEMM_MR <= M) {
      const int k0 = run * PACK_RUN;
      float16 r[8];
      for (int i = 0; i < 8; ++i) r[i] = vload16(0, src + (other + i) * sam + k0);
      __global float* d = dst + ((size_t)(other / GEMM_MR) * Kp + k0) * GEMM_MR;
      vstore8((float8)(r[0].s0, r[1].s0, r[2].s0, r[3].s0, r[4].s0, r[5].s0, r[6].s0, r[7].s0), 0, d);
      vstore8((float8)(r[0].s1, r[1].s1, r[2].s1, r[3].s1, r[4].s1, r[5].s1, r[6].s1, r[7].s1), 1, d);
      vstore8((float8)(r[0].s2, r[1].s2, r[2].s2, r[3].s2, r[4].s2, r[5].s2, r[6].s2, r[7].s2), 2, d);
      vstore8((float8)(r[0].s3, r[1].s3, r[2].s3, r[3].s3, r[4].s3, r[5].s3, r[6].s3, r[7].s3), 3, d);
      vstore8((float8)(r[0].s4, r[1].s4, r[2].s4, r[3].s4, r[4].s4, r[5].s4, r[6].s4, r[7].s4), 4, d);
      vstore8((float8)(r[0].s5, r[1].s5, r[2].s5, r[3].s5, r[4].s5, r[5].s5, r[6].s5, r[7].s5), 5, d);
      vstore8((float8)(r[0].s6, r[1].s6, r[2].s6, r[3].s6, r[4].s6, r[5].s6, r[6].s6, r[7].s6), 6, d);
      vstore8((float8)(r[0].s7, r[1].s7, r[2].s7, r[3].s7, r[4].s7, r[5].s7, r[6].s7, r[7].s7), 7, d);
      vstore8((float8)(r[0].s8, r[1].s8, r[2].s8, r[3].s8, r[4].s8, r[5].s8, r[6].s8, r[7].s8), 8, d);
      vstore8((float8)(r[0].s9, r[1].s9, r[2].s9, r[3].s9, r[4].s9, r[5].s9, r[6].s9, r[7].s9), 9, d);
      vstore8((float8)(r[0].sa, r[1].sa, r[2].sa, r[3].sa, r[4].sa, r[5].sa, r[6].sa, r[7].sa), 10, d);
      vstore8((float8)(r[0].sb, r[1].sb, r[2].sb, r[3].sb, r[4].sb, r[5].sb, r[6].sb, r[7].sb), 11, d);
      vstore8((float8)(r[0].sc, r[1].sc, r[2].sc, r[3].sc, r[4].sc, r[5].sc, r[6].sc, r[7].sc), 12, d);
      vstore8((float8)(r[0].sd, r[1].sd, r[2].sd, r[3].sd, r[4].sd, r[5].sd, r[6].sd, r[7].sd), 13, d);
      vstore8((float8)(r[0].se, r[1].se, r[2].se, r[3].se, r[4].se, r[5].se, r[6].se, r[7].se), 14, d);
      vstore8((float8)(r[0].sf, r[1].sf, r[2].sf, r[3].sf, r[4].sf, r[5].sf, r[6].sf, r[7].sf), 15, d);
      return;
    }
  }
#endif
  // Fast path for a transposed (column-major) A, A(m, k) = src[m + k * sak] (the attention's per-head products
  // with transposed probabilities / logit gradients, the weight gradients' dY^T): a run of 16 m at one k is
  // contiguous both in A and in the panels (GEMM_MR consecutive m per k), so it is one vector load and
  // 16 / GEMM_MR vector stores, no transpose. Runs that reach past M (the tail and the padding rows) take the
  // general loop below.
  if (!along_k && sam == 1 && other < K && run * PACK_RUN + PACK_RUN <= M) {
    const int m0 = run * PACK_RUN;
    const float16 v = vload16(0, src + other * sak + m0);
#if GEMM_MR == 16
    vstore16(v, 0, dst + ((size_t)(m0 / 16) * Kp + other) * 16);
#elif GEMM_MR == 8
    __global float* d = dst + ((size_t)(m0 / 8) * Kp + other) * 8;
    vstore8(v.lo, 0, d);
    vstore8(v.hi, 0, d + (size_t)Kp * 8);
#elif GEMM_MR == 4
    __global float* d = dst + ((size_t)(m0 / 4) * Kp + other) * 4;
    const size_t ps = (size_t)Kp * 4;  // distance between consecutive panels
    vstore4(v.s0123, 0, d);
    vstore4(v.s4567, 0, d + ps);
    vstore4(v.s89ab, 0, d + 2 * ps);
    vstore4(v.scdef, 0, d + 3 * ps);
#else
    float vals[PACK_RUN];
    vstore16(v, 0, vals);
    for (int j = 0; j < PACK_RUN; ++j) {
      const int m = m0 + j;
      dst[((size_t)(m / GEMM_MR) * Kp + other) * GEMM_MR + m % GEMM_MR] = vals[j];
    }
#endif
    return;
  }
  for (int j = 0; j < PACK_RUN; ++j) {
    const int m = along_k ? other : run * PACK_RUN + j;
    const int k = along_k ? run * PACK_RUN + j : other;
    if (m >= Mp || k >= Kp) break;
    const float v = (m < M && k < K) ? src[m * sam + k * sak] : 0.0f;
    dst[((size_t)(m / GEMM_MR) * Kp + k) * GEMM_MR + m % GEMM_MR] = v;
  }
}

// B(k, n) -> Bp. along_k: global (ceil(Kp / PACK_RUN), Nt * GEMM_NR, batch), else (ceil(Np / PACK_RUN), Kp, batch).
__kernel void gemm_pack_b(const int N, const int K, const int Kp, __global const float* B, const int ob,
                          const int sbb, const int sbk, const int sbn, __global float* Bp, const int Nt,
                          const int along_k) {
  const int run = get_global_id(0);
  const int other = get_global_id(1);
  const int b = get_global_id(2);
  const int Np = Nt * GEMM_NR;
  __global const float* src = B + ob + b * sbb;
  __global float* dst = Bp + (size_t)b * Nt * Kp * GEMM_NR;
  // Fast path for row-major B: a run of 16 n never crosses a panel (GEMM_NR is a multiple of 16), so it is one
  // vector load and one vector store.
  if (!along_k && sbn == 1 && other < K && run * PACK_RUN + PACK_RUN <= N) {
    const int n0 = run * PACK_RUN;
    vstore16(vload16(0, src + other * sbk + n0), 0,
             dst + ((size_t)(n0 / GEMM_NR) * Kp + other) * GEMM_NR + n0 % GEMM_NR);
    return;
  }
  // Fast path for a transposed (column-major) B, B(k, n) = src[n * sbn + k] (the weight gradient's col^T): the
  // work-item of column n = 16 j loads 16 k of each of 16 columns and writes the 16 x 16 block transposed, 16
  // consecutive columns per k; the other 15 columns' work-items have nothing left to do.
  if (along_k && sbk == 1 && run * PACK_RUN + PACK_RUN <= K) {
    const int n16 = other / 16 * 16;
    if (n16 + 16 <= N) {
      if (other != n16) return;  // done by the block's first column
      const int k0 = run * PACK_RUN;
      float16 r[16];
      for (int i = 0; i < 16; ++i) r[i] = vload16(0, src + (size_t)(other + i) * sbn + k0);
      __global float* d = dst + ((size_t)(other / GEMM_NR) * Kp + k0) * GEMM_NR + other % GEMM_NR;
      vstore16((float16)(r[0].s0, r[1].s0, r[2].s0, r[3].s0, r[4].s0, r[5].s0, r[6].s0, r[7].s0, r[8].s0, r[9].s0, r[10].s0, r[11].s0, r[12].s0, r[13].s0, r[14].s0, r[15].s0), 0, d + 0 * GEMM_NR);
      vstore16((float16)(r[0].s1, r[1].s1, r[2].s1, r[3].s1, r[4].s1, r[5].s1, r[6].s1, r[7].s1, r[8].s1, r[9].s1, r[10].s1, r[11].s1, r[12].s1, r[13].s1, r[14].s1, r[15].s1), 0, d + 1 * GEMM_NR);
      vstore16((float16)(r[0].s2, r[1].s2, r[2].s2, r[3].s2, r[4].s2, r[5].s2, r[6].s2, r[7].s2, r[8].s2, r[9].s2, r[10].s2, r[11].s2, r[12].s2, r[13].s2, r[14].s2, r[15].s2), 0, d + 2 * GEMM_NR);
      vstore16((float16)(r[0].s3, r[1].s3, r[2].s3, r[3].s3, r[4].s3, r[5].s3, r[6].s3, r[7].s3, r[8].s3, r[9].s3, r[10].s3, r[11].s3, r[12].s3, r[13].s3, r[14].s3, r[15].s3), 0, d + 3 * GEMM_NR);
      vstore16((float16)(r[0].s4, r[1].s4, r[2].s4, r[3].s4, r[4].s4, r[5].s4, r[6].s4, r[7].s4, r[8].s4, r[9].s4, r[10].s4, r[11].s4, r[12].s4, r[13].s4, r[14].s4, r[15].s4), 0, d + 4 * GEMM_NR);
      vstore16((float16)(r[0].s5, r[1].s5, r[2].s5, r[3].s5, r[4].s5, r[5].s5, r[6].s5, r[7].s5, r[8].s5, r[9].s5, r[10].s5, r[11].s5, r[12].s5, r[13].s5, r[14].s5, r[15].s5), 0, d + 5 * GEMM_NR);
      vstore16((float16)(r[0].s6, r[1].s6, r[2].s6, r[3].s6, r[4].s6, r[5].s6, r[6].s6, r[7].s6, r[8].s6, r[9].s6, r[10].s6, r[11].s6, r[12].s6, r[13].s6, r[14].s6, r[15].s6), 0, d + 6 * GEMM_NR);
      vstore16((float16)(r[0].s7, r[1].s7, r[2].s7, r[3].s7, r[4].s7, r[5].s7, r[6].s7, r[7].s7, r[8].s7, r[9].s7, r[10].s7, r[11].s7, r[12].s7, r[13].s7, r[14].s7, r[15].s7), 0, d + 7 * GEMM_NR);
      vstore16((float16)(r[0].s8, r[1].s8, r[2].s8, r[3].s8, r[4].s8, r[5].s8, r[6].s8, r[7].s8, r[8].s8, r[9].s8, r[10].s8, r[11].s8, r[12].s8, r[13].s8, r[14].s8, r[15].s8), 0, d + 8 * GEMM_NR);
      vstore16((float16)(r[0].s9, r[1].s9, r[2].s9, r[3].s9, r[4].s9, r[5].s9, r[6].s9, r[7].s9, r[8].s9, r[9].s9, r[10].s9, r[11].s9, r[12].s9, r[13].s9, r[14].s9, r[15].s9), 0, d + 9 * GEMM_NR);
      vstore16((float16)(r[0].sa, r[1].sa, r[2].sa, r[3].sa, r[4].sa, r[5].sa, r[6].sa, r[7].sa, r[8].sa, r[9].sa, r[10].sa, r[11].sa, r[12].sa, r[13].sa, r[14].sa, r[15].sa), 0, d + 10 * GEMM_NR);
      vstore16((float16)(r[0].sb, r[1].sb, r[2].sb, r[3].sb, r[4].sb, r[5].sb, r[6].sb, r[7].sb, r[8].sb, r[9].sb, r[10].sb, r[11].sb, r[12].sb, r[13].sb, r[14].sb, r[15].sb), 0, d + 11 * GEMM_NR);
      vstore16((float16)(r[0].sc, r[1].sc, r[2].sc, r[3].sc, r[4].sc, r[5].sc, r[6].sc, r[7].sc, r[8].sc, r[9].sc, r[10].sc, r[11].sc, r[12].sc, r[13].sc, r[14].sc, r[15].sc), 0, d + 12 * GEMM_NR);
      vstore16((float16)(r[0].sd, r[1].sd, r[2].sd, r[3].sd, r[4].sd, r[5].sd, r[6].sd, r[7].sd, r[8].sd, r[9].sd, r[10].sd, r[11].sd, r[12].sd, r[13].sd, r[14].sd, r[15].sd), 0, d + 13 * GEMM_NR);
      vstore16((float16)(r[0].se, r[1].se, r[2].se, r[3].se, r[4].se, r[5].se, r[6].se, r[7].se, r[8].se, r[9].se, r[10].se, r[11].se, r[12].se, r[13].se, r[14].se, r[15].se), 0, d + 14 * GEMM_NR);
      vstore16((float16)(r[0].sf, r[1].sf, r[2].sf, r[3].sf, r[4].sf, r[5].sf, r[6].sf, r[7].sf, r[8].sf, r[9].sf, r[10].sf, r[11].sf, r[12].sf, r[13].sf, r[14].sf, r[15].sf), 0, d + 15 * GEMM_NR);
      return;
    }
  }
  for (int j = 0; j < PACK_RUN; ++j) {
    const int n = along_k ? other : run * PACK_RUN + j;
    const int k = along_k ? run * PACK_RUN + j : other;
    if (n >= Np || k >= Kp) break;
    const float v = (n < N && k < K) ? src[k * sbk + n * sbn] : 0.0f;
    dst[((size_t)(n / GEMM_NR) * Kp + k) * GEMM_NR + n % GEMM_NR] = v;
  }
}

// The register tile of C at (mt, nt) of batch entry b: `a` is the tile's first row of A at k = 0, A(m0 + r, k) at
// a[k * ak + r * am] (a packed panel: ak = GEMM_MR, am = 1; A in place: its strides, with clamp_rows for the rows
// past M), `bp` the first of the tile's GEMM_NR columns of B at k = 0, `bs` the distance between consecutive k of B
// (GEMM_NR in a packed panel, the leading dimension when B is read in place).
// always_inline: each kernel needs its own copy with its constant strides folded (without it PoCL keeps one
// out-of-line copy, and the packed path loses 40% to the runtime row offsets).
inline __attribute__((always_inline)) void tile_compute(const int M, const int N, const int K, const float alpha,
                                                        __global const float* a, const int ak, const int am,
                                                        const int clamp_rows, __global const float* bp, const int bs,
                                                        const float beta, __global const float* bias,
                                                        const int has_bias, __global float* C, const int oc,
                                                        const int scb, const int ldc, const int mt, const int nt,
                                                        const int b) {
  // Offsets of the tile's rows of A; with clamp_rows, rows past M read row M - 1 (their results are not stored).
  int ro[GEMM_MR];
#pragma unroll
  for (int r = 0; r < GEMM_MR; ++r) ro[r] = (clamp_rows ? min(r, M - 1 - mt * GEMM_MR) : r) * am;
  float16 acc[GEMM_MR][GEMM_NV];
#pragma unroll
  for (int r = 0; r < GEMM_MR; ++r) {
#pragma unroll
    for (int v = 0; v < GEMM_NV; ++v) acc[r][v] = (float16)(0.0f);
  }
  int k = 0;
  for (; k + GEMM_KU <= K; k += GEMM_KU) {
#pragma unroll
    for (int u = 0; u < GEMM_KU; ++u) {
      float16 bv[GEMM_NV];
#pragma unroll
      for (int v = 0; v < GEMM_NV; ++v) bv[v] = vload16(0, bp + (size_t)(k + u) * bs + 16 * v);
#pragma unroll
      for (int r = 0; r < GEMM_MR; ++r) {
        const float16 av = (float16)(a[(k + u) * ak + ro[r]]);
#pragma unroll
        for (int v = 0; v < GEMM_NV; ++v) acc[r][v] = fma(av, bv[v], acc[r][v]);
      }
    }
  }
  for (; k < K; ++k) {
    float16 bv[GEMM_NV];
#pragma unroll
    for (int v = 0; v < GEMM_NV; ++v) bv[v] = vload16(0, bp + (size_t)k * bs + 16 * v);
#pragma unroll
    for (int r = 0; r < GEMM_MR; ++r) {
      const float16 av = (float16)(a[k * ak + ro[r]]);
#pragma unroll
      for (int v = 0; v < GEMM_NV; ++v) acc[r][v] = fma(av, bv[v], acc[r][v]);
    }
  }

  __global float* c = C + oc + (size_t)b * scb;
  const int m0 = mt * GEMM_MR;
  const int n0 = nt * GEMM_NR;
  const bool full_n = n0 + GEMM_NR <= N;
#pragma unroll
  for (int r = 0; r < GEMM_MR; ++r) {
    const int m = m0 + r;
    if (m >= M) break;
    __global float* row = c + (size_t)m * ldc + n0;
    if (full_n) {
#pragma unroll
      for (int v = 0; v < GEMM_NV; ++v) {
        float16 out = alpha * acc[r][v];
        if (beta != 0.0f) out = fma((float16)(beta), vload16(0, row + 16 * v), out);
        if (has_bias) out += vload16(0, bias + n0 + 16 * v);
        vstore16(out, 0, row + 16 * v);
      }
    } else {
#pragma unroll
      for (int v = 0; v < GEMM_NV; ++v) {
        float vals[16];
        vstore16(acc[r][v], 0, vals);
        for (int j = 0; j < 16; ++j) {
          const int n = n0 + 16 * v + j;
          if (n >= N) continue;
          const float p = alpha * vals[j];
          if (has_bias) {
            row[16 * v + j] = p + bias[n];
          } else {
            ACCUMULATE(row[16 * v + j], beta, p);
          }
        }
      }
    }
  }
}

// Global size (Mt, Nt, batch), local size (1, 1, 1). Consecutive work-groups share a B panel (mt varies fastest).
// C[b] at C + oc + b * scb, row-major with leading dimension ldc.
// The panels start at Ap + oap and Bp + obp (a batch entry of a larger panel buffer, and/or the first k of a
// k-chunk); ks is the panels' depth (their K), K the number of k this launch sums (K <= ks: a deep product runs as
// k-chunks that stay in the cache, see runtime/ops_gemm.cpp).
__kernel void gemm_tile(const int M, const int N, const int K, const int ks, const float alpha,
                        __global const float* Ap, const int oap, __global const float* Bp, const int obp,
                        const float beta, __global const float* bias, const int boff, const int has_bias,
                        __global float* C, const int oc, const int scb, const int ldc, const int Mt, const int Nt) {
  const int mt = get_global_id(0);
  const int nt = get_global_id(1);
  const int b = get_global_id(2);
  if (mt >= Mt || nt >= Nt) return;
  tile_compute(M, N, K, alpha, Ap + oap + (size_t)(b * Mt + mt) * ks * GEMM_MR, GEMM_MR, 1, 0,
               Bp + obp + (size_t)(b * Nt + nt) * ks * GEMM_NR, GEMM_NR, beta, bias + boff, has_bias, C, oc, scb,
               ldc, mt, nt, b);
}

// The same tile with a row-major B read in place (no packing): B(b, k, n) = B[ob + b * sbb + k * ldb + n], for
// N a multiple of GEMM_NR (every tile full). Saves the packing pass of the thin products (conv: M = Cout,
// B = the column matrix), where packing B costs as much as the product. Consecutive work-groups (mt fastest)
// read the same GEMM_NR-wide strip of B, which stays in the cache.
__kernel void gemm_tile_direct_b(const int M, const int N, const int K, const float alpha, __global const float* Ap,
                                 __global const float* B, const int ob, const int sbb, const int ldb,
                                 const float beta, __global const float* bias, const int boff, const int has_bias,
                                 __global float* C, const int oc, const int scb, const int ldc, const int Mt,
                                 const int Nt) {
  const int mt = get_global_id(0);
  const int nt = get_global_id(1);
  const int b = get_global_id(2);
  if (mt >= Mt || nt >= Nt) return;
  tile_compute(M, N, K, alpha, Ap + (size_t)(b * Mt + mt) * K * GEMM_MR, GEMM_MR, 1, 0,
               B + ob + (size_t)b * sbb + (size_t)nt * GEMM_NR, ldb, beta, bias + boff, has_bias, C, oc, scb, ldc,
               mt, nt, b);
}

// The same tile with A read in place (no packing): A(b, m, k) = A[oa + b * sab + m * sam + k * sak] (strides of
// any sign: a reversed view reads backwards), and B either packed (sbb = Nt * Kp * GEMM_NR, snt = Kp * GEMM_NR,
// bs = GEMM_NR) or row-major in place (snt = GEMM_NR, bs = its leading dimension; N a multiple of GEMM_NR). For
// products whose A panel would be read by a few column tiles only (the attention's per-head products with
// N = head_dim; runtime/ops_gemm.cpp chooses), where packing A costs more than the tile reads it: the tile loads
// GEMM_MR broadcasts per k from GEMM_MR rows (row-major A) or one cache line (column-major A), the same values in
// the same order as from a panel, so the result is bit-identical to the packed path.
__kernel void gemm_tile_direct_a(const int M, const int N, const int K, const float alpha, __global const float* A,
                                 const int oa, const int sab, const int sam, const int sak, __global const float* B,
                                 const int ob, const int sbb, const int snt, const int bs, const float beta,
                                 __global const float* bias, const int boff, const int has_bias, __global float* C,
                                 const int oc, const int scb, const int ldc, const int Mt, const int Nt) {
  const int mt = get_global_id(0);
  const int nt = get_global_id(1);
  const int b = get_global_id(2);
  if (mt >= Mt || nt >= Nt) return;
  tile_compute(M, N, K, alpha, A + oa + (long)b * sab + (long)mt * GEMM_MR * sam, sak, sam, 1,
               B + ob + (size_t)b * sbb + (size_t)nt * snt, bs, beta, bias + boff, has_bias, C, oc, scb, ldc, mt,
               nt, b);
}

// Global size (Nt * 16, Mt * 16, batch), local size (16, 16, 1); GEMM_MR = GEMM_NR = 64; Kp % GEMM_KB == 0.
__kernel void gemm_local(const int M, const int N, const int Kp, const float alpha, __global const float* Ap,
                         const int oap, __global const float* Bp, const int obp, const float beta,
                         __global float* C, const int oc, const int scb, const int ldc, const int Mt, const int Nt) {
  __local float As[GEMM_KB * 64];
  __local float Bs[GEMM_KB * 64];
  const int tx = get_local_id(0);  // n direction
  const int ty = get_local_id(1);  // m direction
  const int nt = get_group_id(0);
  const int mt = get_group_id(1);
  const int b = get_global_id(2);
  __global const float* a = Ap + oap + (size_t)(b * Mt + mt) * Kp * 64;
  __global const float* bp = Bp + obp + (size_t)(b * Nt + nt) * Kp * 64;
  const int t = ty * 16 + tx;
  float acc[4][4];
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) acc[i][j] = 0.0f;
  for (int k0 = 0; k0 < Kp; k0 += GEMM_KB) {  // uniform trip count: every work-item reaches every barrier
    for (int i = t; i < GEMM_KB * 64; i += 256) {
      As[i] = a[k0 * 64 + i];
      Bs[i] = bp[k0 * 64 + i];
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    for (int kk = 0; kk < GEMM_KB; ++kk) {
      float av[4], bv[4];
      for (int i = 0; i < 4; ++i) av[i] = As[kk * 64 + ty + 16 * i];
      for (int j = 0; j < 4; ++j) bv[j] = Bs[kk * 64 + tx + 16 * j];
      for (int i = 0; i < 4; ++i)
        for (int j = 0; j < 4; ++j) acc[i][j] = fma(av[i], bv[j], acc[i][j]);
    }
    barrier(CLK_LOCAL_MEM_FENCE);
  }
  __global float* c = C + oc + (size_t)b * scb;
  for (int i = 0; i < 4; ++i) {
    const int m = mt * 64 + ty + 16 * i;
    if (m >= M) continue;
    for (int j = 0; j < 4; ++j) {
      const int n = nt * 64 + tx + 16 * j;
      if (n < N) ACCUMULATE(c[(size_t)m * ldc + n], beta, alpha * acc[i][j]);
    }
  }
}
