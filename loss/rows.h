// Internal helpers of loss/: deterministic row sums and the local size of loss/'s 1-D launches (not part of the
// public API).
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

// A scalar tensor holding 0, shared per process (stands in for an upstream gradient that was not given).
const Tensor& zeroScalar();

}  // namespace endodepth::loss_detail
