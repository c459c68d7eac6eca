// Internal to the runtime (not part of the public API): the GEMM kernels' names and the "packed" variant's choice of
// kernels (tests check it through the profiler), and products whose B operand a producer kernel writes straight
// into the packed panel layout of kernels/gemm_packed.cl, skipping the packing pass. conv2d's im2col uses it: the
// column matrix is written once, as panels, instead of written, read and written again.
//
// Panel layout (as gemm_pack_b writes it): panels[b][nt][k][c] = B(b, k, nt * nr + c) for k < Kp, c < nr, zero
// where k >= K or nt * nr + c >= N. The producer must write every element, padding included.
#pragma once

#include "runtime/gemm.h"
#include "runtime/gemm_tuning.h"
#include "runtime/tensor.h"

namespace endodepth {

// The product kernels (kernels/gemm.cl, kernels/gemm_packed.cl), as launched and as the profiler names them.
namespace gemm_kernel {
inline constexpr const char* kNaive = "gemm_naive";
inline constexpr const char* kPackA = "gemm_pack_a";
inline constexpr const char* kPackB = "gemm_pack_b";
inline constexpr const char* kTile = "gemm_tile";
inline constexpr const char* kTileDirectA = "gemm_tile_direct_a";
inline constexpr const char* kTileDirectB = "gemm_tile_direct_b";
inline constexpr const char* kLocal = "gemm_local";
}  // namespace gemm_kernel

// How one product (batch entries of op(A) M x K times op(B) K x N) runs on the "packed" variant: A read in place
// (gemm_tile_direct_a, reading B in place too when direct_b, else packed by gemm_pack_b), or A packed (gemm_pack_a)
// and then B read in place (gemm_tile_direct_b) or packed (gemm_pack_b + gemm_tile). Both false on "local".
struct PackedPlan {
  bool direct_a = false;
  bool direct_b = false;
};
PackedPlan packedPlan(const GemmConfig& cfg, int batch, int M, int N, int K, const GemmOperand& a,
                      const GemmOperand& b);

// The depth of one launch of gemm_tile / gemm_tile_direct_a: K, or k-chunks of a deep product whose C may take
// several roundings (split: C overwritten, beta 0, or an internal temporary).
int gemmChunkDepth(bool split, int K);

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
