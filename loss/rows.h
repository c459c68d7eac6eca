// Internal helpers of loss/: deterministic row sums and 1-D launches (not part of the public API).
#pragma once

#include <string>

#include "runtime/context.h"
#include "runtime/tensor.h"

namespace endodepth::loss_detail {

constexpr std::size_t kLocal = 64;  // fixed 1-D work-group size of every loss/geometry kernel
constexpr int kRowsPartials = 256;  // must equal ROWS_PARTIALS in kernels/loss.cl

// out[r] = sum_i rows[r * n + i] for a [R, n] buffer, in two fixed-order passes (kernels/loss.cl). Returns
// [R].
Tensor rowSums(const Tensor& rows, int R, int n);

// Queues kernel `name` of kernels/<file> over n work-items (local size kLocal).
template <typename... Args>
void launch1d(const char* file, const char* name, std::int64_t n, const Args&... args) {
  auto& ctx = Context::global();
  cl::Kernel k = ctx.kernel(file, name);
  const auto global = roundUp(static_cast<std::size_t>(n > 0 ? n : 1), kLocal);
  ctx.launch(name, k, cl::NDRange(global), cl::NDRange(kLocal), args...);
}

// Queues a single-work-item kernel.
template <typename... Args>
void launchSingle(const char* file, const char* name, const Args&... args) {
  auto& ctx = Context::global();
  cl::Kernel k = ctx.kernel(file, name);
  ctx.launch(name, k, cl::NDRange(1), cl::NDRange(1), args...);
}

// A scalar tensor holding 0, shared per process (stands in for an upstream gradient that was not given).
const Tensor& zeroScalar();

}  // namespace endodepth::loss_detail
