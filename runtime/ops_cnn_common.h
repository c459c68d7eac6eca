// Internal helpers of the CNN op families (ops_conv, ops_norm, ops_pool, ops_resize, ops_activation,
// ops_tensor): operand checks that name the op, and the fixed local sizes of their launches (PoCL recompiles per
// local size).
#pragma once

#include <fmt/format.h>

#include <cstddef>
#include <cstdint>

#include "runtime/context.h"
#include "runtime/error.h"
#include "runtime/ops.h"
#include "runtime/tensor.h"

namespace endodepth::cnn {

// 1-D work-group size of every CNN kernel.
constexpr std::size_t kLocal = 64;
// Work-items per channel of the per-channel reductions (CNN_GROUP in kernels/cnn_common.h).
constexpr std::size_t kReduceLocal = 64;
// Elements per work-item of the row-segment kernels (CNN_SEG in kernels/cnn_common.h).
constexpr std::int64_t kSeg = 64;

inline void requireDefined(const char* op, const Tensor& t, const char* which) {
  if (!t.defined()) throw Error(fmt::format("{}: {} is undefined", op, which));
}

inline void require4d(const char* op, const Tensor& t, const char* which) {
  requireDefined(op, t, which);
  if (t.ndim() != 4) {
    throw Error(fmt::format("{}: {} must be 4-D [N, C, H, W], got {}", op, which, t.shapeStr()));
  }
}

inline int toInt(std::int64_t v, const char* op) {
  return detail::toInt(v, op);
}

inline std::size_t sz(std::int64_t v) {
  return static_cast<std::size_t>(v);
}

// A row-segment kernel (cnn_common.h): `rows` rows of `len` elements, each work-item taking kSeg consecutive
// elements of one row. `rows` is passed as the kernel's last argument.
template <typename... Args>
void launchRows(const char* file, const char* name, std::int64_t rows, std::int64_t len,
                const Args&... args) {
  const std::int64_t items = rows * ((len + kSeg - 1) / kSeg);
  toInt(items, name);
  launch1d({file, name}, items, kLocal, args..., toInt(rows, name));
}

// One work-group of kReduceLocal work-items per channel (channels groups).
template <typename... Args>
void launchPerChannel(const char* file, const char* name, int channels, const Args&... args) {
  launch1d({file, name}, std::int64_t{channels} * kReduceLocal, kReduceLocal, args...);
}

}  // namespace endodepth::cnn
