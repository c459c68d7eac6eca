// Internal to the runtime (not part of the public API): products whose B operand a producer kernel writes straight
// into the packed panel layout of kernels/gemm_packed.cl, skipping the packing pass. conv2d's im2col uses it: the
// column matrix is written once, as panels, instead of written, read and written again.
//
// Panel layout (as gemm_pack_b writes it): panels[b][nt][k][c] = B(b, k, nt * nr + c) for k < Kp, c < nr, zero
// where k >= K or nt * nr + c >= N. The producer must write every element, padding included.
#pragma once

#include "runtime/gemm.h"
#include "runtime/tensor.h"

namespace endodepth {

struct PackedB {
  Tensor panels;  // [batch, Nt * nr, Kp]
  int batch = 0, N = 0, K = 0;
  int nr = 0, Nt = 0, Kp = 0;
};

// True when the device's GEMM variant reads packed panels ("packed", "local"); false for "naive", where a
// producer must fall back to a plain row-major B and gemm().
bool gemmUsesPackedB();

// Allocates the panels of a [batch][K x N] operand for the device's GEMM configuration.
PackedB allocPackedB(int batch, int N, int K);

// gemm() (runtime/gemm.h) with B given as panels, including the batch-summed output (c.batch_stride == 0,
// batch > 1: one rounding into C).
void gemmPackedB(int batch, int M, float alpha, const GemmOperand& a, const PackedB& b, float beta,
                 const GemmOutput& c);

}  // namespace endodepth
