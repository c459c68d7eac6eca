// GEMM variants and their tuning parameters, chosen per device (a small table, like CLBlast's database).
#pragma once

#include <string>

#include "runtime/device.h"

namespace endodepth {

struct GemmConfig {
  // "packed": operands packed into panels, one register tile per work-item (kernels/gemm_packed.cl) - CPUs;
  // "local":  the same panels, 64 x 64 local-memory tiles per 16 x 16 work-group (gemm_packed.cl) - GPUs;
  // "naive":  one output per work-item straight from the strided operands (kernels/gemm.cl) - the reference.
  std::string variant = "packed";
  int mr = 8;   // register tile rows (GEMM_MR); 64 for "local"
  int nr = 32;  // register tile columns, a multiple of 16 (GEMM_NR); 64 for "local"
  int ku = 4;   // k-loop unroll (GEMM_KU)
  int kb = 16;  // local-memory k-block (GEMM_KB), "local" only
  // "packed" only: a row-major B (unit column stride, N a multiple of nr) is read in place instead of packed
  // when M <= direct_b_max_m (thin products, where packing B costs as much as the product); 0 never.
  int direct_b_max_m = 0;
  // "packed" only: A is read in place instead of packed when the product has at most direct_a_max_nt column tiles
  // (ceil(N / nr)), i.e. when each A panel would be read only that often; 0 never.
  int direct_a_max_nt = 2;

  // The -D options of kernels/gemm_packed.cl.
  std::string buildOptions() const;
  std::string describe() const;
};

// The configuration for a device: ENDODEPTH_GEMM if set ("naive", "local", "local:KB", or
// "packed:MRxNRxKU[:dD][:aA]" e.g. "packed:8x32x4" or "packed:8x32x4:d0:a0", D = direct_b_max_m,
// A = direct_a_max_nt), else the table entry for the device, else the default for its type. Throws
// endodepth::Error on a malformed ENDODEPTH_GEMM.
GemmConfig gemmConfigFor(const DeviceInfo& device);

// Parses "naive" / "local[:KB]" / "packed:MRxNRxKU[:dD][:aA]"; throws endodepth::Error naming the text when malformed.
GemmConfig parseGemmConfig(const std::string& text);

// Convolution kernels (runtime/ops_conv.cpp), chosen per device like the GEMM.
struct ConvConfig {
  // "direct": stride-1 convolutions with kernel width 3 (any kh, padding <= k - 1) run forward, input gradient
  //           and weight gradient as register-tile kernels reading a zero-padded copy of the input in place
  //           (kernels/conv_direct.cl, local size 1) - CPUs;
  // "gemm":   im2col + gemm() for every shape (GPUs, whose GEMM is the local-memory "local" variant).
  std::string variant = "direct";
  int co = 8;       // output channels of the register tile (CONV_CO)
  int px = 32;      // output pixels of the register tile along a row, a multiple of 16 (CONV_PX)
  int dw_rows = 8;  // output rows per block of the weight gradient (CONV_DW_ROWS)
  int dw_co = 0;    // output channels of the weight gradient's register tile (CONV_DW_CO); 0 = co

  int dwCo() const { return dw_co > 0 ? dw_co : co; }

  // The -D options of kernels/conv_direct.cl.
  std::string buildOptions() const;
};

// ENDODEPTH_CONV if set ("gemm", or "direct[:COxPXxR[xDCO]]" e.g. "direct:8x32x8", "direct:4x16x8x1"), else
// the table entry for the device, else "direct" for CPUs and "gemm" for other devices. Throws endodepth::Error on a malformed
// ENDODEPTH_CONV. Read on every call (cheap), so a test can switch paths.
ConvConfig convConfigFor(const DeviceInfo& device);

}  // namespace endodepth
