// Finite-difference gradient checks against a double-precision host reference.
//
// The device op (fp32, OpenCL, our autograd) and a host reference of the same function in double are given
// the same inputs (the fp32-rounded values). The check:
//   1. forward: device output vs reference output, |a - e| <= fwd_atol + fwd_rtol |e|;
//   2. backward: with a fixed random upstream gradient W (same shape as the output), the device's analytic
//   gradient of
//      L = sum(W * out) is compared with central differences of the reference's L in double
//      (step `eps` relative to max(1, |x|)): per element |g - n| <= rtol |n| + atol_scale * max_j |n_j|.
//      The default rtol 1e-3 is the project's tolerance for fp32 gradients against double references; the
//      scale-aware absolute floor absorbs fp32 cancellation in elements whose true gradient is ~0.
//   3. overwrite and accumulate: gradient buffers are poisoned with NaN before the first backward (beta = 0
//   must
//      overwrite them), and a second forward + backward without zeroing must give exactly twice the first
//      gradient.
#pragma once

#include <gtest/gtest.h>

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "runtime/tensor.h"

namespace endodepth::testing {

struct GradInput {
  Shape shape;
  std::vector<double> values;  // rounded to fp32 before use, so device and reference see the same numbers
  bool differentiable = true;
};

struct GradCheckOptions {
  double eps = 1e-6;          // finite-difference step, relative to max(1, |x|)
  double rtol = 1e-3;         // gradient: relative tolerance per element
  double atol_scale = 1e-4;   // gradient: absolute floor, as a fraction of the largest numeric gradient
  double fwd_rtol = 1e-5;     // forward: relative tolerance
  double fwd_atol = 1e-6;     // forward: absolute tolerance
  std::uint32_t seed = 1234;  // upstream gradient W
  bool check_accumulate = true;
};

using DeviceFn = std::function<Tensor(const std::vector<Tensor>&)>;
using ReferenceFn = std::function<std::vector<double>(const std::vector<std::vector<double>>&)>;

::testing::AssertionResult gradCheck(const std::string& name, const DeviceFn& device,
                                     const ReferenceFn& reference, std::vector<GradInput> inputs,
                                     const GradCheckOptions& options = {});

// Uniform random values in [lo, hi) (deterministic for a seed); `avoid` keeps |x| >= avoid (for kinks at 0).
std::vector<double> randomValues(std::size_t n, double lo, double hi, std::uint32_t seed, double avoid = 0.0);

}  // namespace endodepth::testing
