// Batched GEMM: C[b] = alpha * op(A[b]) * op(B[b]) + beta * C[b], op = identity or transpose.
//
// Operands are addressed by strides, so one kernel serves both transposes and broadcast operands (batch stride 0):
//   op(A)[m][k] = A[oa + b * sab + m * sam + k * sak],  op(B)[k][n] = B[ob + b * sbb + k * sbk + n * sbn],
//   C[m][n]     = C[oc + b * scb + m * ldc + n].
// This is the straightforward version (one output per work-item, 8x8 work-groups); the tuned register-blocked and
// local-memory versions replace it in the kernel-library work.
#include "common.h"

__kernel void gemm_naive(const int M, const int N, const int K, const float alpha, __global const float* A,
                         const int oa, const int sab, const int sam, const int sak, __global const float* B,
                         const int ob, const int sbb, const int sbk, const int sbn, const float beta,
                         __global float* C, const int oc, const int scb, const int ldc) {
  const int n = get_global_id(0);
  const int m = get_global_id(1);
  const int b = get_global_id(2);
  if (n >= N || m >= M) return;
  __global const float* a = A + oa + b * sab + m * sam;
  __global const float* bb = B + ob + b * sbb + n * sbn;
  float acc = 0.0f;
  for (int k = 0; k < K; ++k) acc = fma(a[k * sak], bb[k * sbk], acc);
  __global float* c = C + oc + b * scb + m * ldc + n;
  ACCUMULATE(*c, beta, alpha * acc);
}

// C[m][n] = S[m][n] + beta * C[m][n] (S contiguous M x N; C at offset oc with leading dimension ldc).
__kernel void add_matrix(const int M, const int N, __global const float* S, const float beta, __global float* C,
                         const int oc, const int ldc) {
  const int n = get_global_id(0);
  const int m = get_global_id(1);
  if (n >= N || m >= M) return;
  ACCUMULATE(C[oc + m * ldc + n], beta, S[m * N + n]);
}

// C[oc + m * ldc + n] = bias[boff + n]: the fill before a product accumulated onto a bias (gemmBias on the variants
// without a bias epilogue).
__kernel void bias_fill_matrix(const int M, const int N, __global const float* bias, const int boff,
                               __global float* C, const int oc, const int ldc) {
  const int n = get_global_id(0);
  const int m = get_global_id(1);
  if (n >= N || m >= M) return;
  C[oc + m * ldc + n] = bias[boff + n];
}

// C[m][n] = beta * C[m][n] (beta == 0 writes zeros): the product with an empty inner dimension.
__kernel void scale_matrix(const int M, const int N, const float beta, __global float* C, const int oc,
                           const int ldc) {
  const int n = get_global_id(0);
  const int m = get_global_id(1);
  if (n >= N || m >= M) return;
  C[oc + m * ldc + n] = beta == 0.0f ? 0.0f : beta * C[oc + m * ldc + n];
}
