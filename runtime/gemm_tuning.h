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

  // The -D options of kernels/gemm_packed.cl.
  std::string buildOptions() const;
  std::string describe() const;
};

// The configuration for a device: ENDODEPTH_GEMM if set ("naive", "local", "local:KB", or
// "packed:MRxNRxKU[:dD]" e.g. "packed:8x32x4" or "packed:8x32x4:d0", D = direct_b_max_m), else the table entry for the device, else the default for its type. Throws
// endodepth::Error on a malformed ENDODEPTH_GEMM.
GemmConfig gemmConfigFor(const DeviceInfo& device);

// Parses "naive" / "local[:KB]" / "packed:MRxNRxKU[:dD]"; throws endodepth::Error naming the text when malformed.
GemmConfig parseGemmConfig(const std::string& text);

}  // namespace endodepth
