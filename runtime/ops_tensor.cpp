// Concat / narrow / crop: kernels/tensor.cl. Every op is a window of a 4-D view [N, C, H, W] of the big
// tensor.
#include "runtime/ops_tensor.h"

#include <fmt/format.h>

#include <algorithm>

#include "runtime/autograd.h"
#include "runtime/ops_cnn_common.h"

namespace endodepth {
namespace {

constexpr const char* kFile = "tensor.cl";

// A window [n, c, h, w] at (c0, y0, x0) of a big tensor viewed as [n, C, H, W].
struct Window {
  int C = 1, H = 1, W = 1;  // the big tensor's view (N is shared)
  int c0 = 0, y0 = 0, x0 = 0;
  int c = 1, h = 1, w = 1;  // the window's extent
};

int normDim(const char* op, int dim, int ndim) {
  const int d = dim < 0 ? dim + ndim : dim;
  if (d < 0 || d >= ndim)
    throw Error(fmt::format("{}: dimension {} out of range for a {}-D tensor", op, dim, ndim));
  return d;
}

// Views x as [outer, shape[d], 1, inner].
void axisView(const Shape& s, int d, std::int64_t& outer, std::int64_t& inner) {
  outer = 1;
  inner = 1;
  for (int i = 0; i < d; ++i) outer *= s[static_cast<std::size_t>(i)];
  for (std::size_t i = static_cast<std::size_t>(d) + 1; i < s.size(); ++i) inner *= s[i];
}

void windowGet(const Tensor& big, const Window& w, float beta, const Tensor& small, const char* op) {
  cnn::toInt(small.numel(), op);
  cnn::launchRows(kFile, "window_get", small.numel() / std::max(1, w.w), w.w, big.buffer(), w.C, w.H, w.W,
                  w.c0, w.y0, w.x0, w.c, w.h, w.w, beta, small.buffer());
}

// Records the backward of "small = window of big" (narrow, crop).
Tensor windowOp(const char* op, const Tensor& x, const Window& w, const Shape& out_shape) {
  Tensor y = Tensor::empty(out_shape);
  windowGet(x, w, 0.0f, y, op);
  if (needsGrad({x})) {
    record(op, {x}, {y}, [x = x.gradHandle(), w, op](const std::vector<Tensor>& g) {
      GradSlot s = gradSlot(x);
      cnn::toInt(x.numel(), op);
      cnn::launchRows(kFile, "window_scatter_bwd", x.numel() / std::max(1, w.W), w.W, g[0].buffer(), w.C, w.H,
                      w.W, w.c0, w.y0, w.x0, w.c, w.h, w.w, s.beta, s.grad.buffer());
    });
  }
  return y;
}

}  // namespace

Tensor concat(const std::vector<Tensor>& xs, int dim) {
  constexpr const char* op = "concat";
  if (xs.empty()) throw Error("concat: no operands");
  for (std::size_t i = 0; i < xs.size(); ++i) {
    if (!xs[i].defined()) throw Error(fmt::format("concat: operand {} is undefined", i));
  }
  const Shape& s0 = xs[0].shape();
  const int d = normDim(op, dim, xs[0].ndim());
  std::int64_t total_axis = 0;
  for (std::size_t i = 0; i < xs.size(); ++i) {
    const Shape& s = xs[i].shape();
    bool ok = s.size() == s0.size();
    for (std::size_t j = 0; ok && j < s.size(); ++j) ok = static_cast<int>(j) == d || s[j] == s0[j];
    if (!ok) {
      throw Error(fmt::format("concat: operand {} has shape {}, incompatible with {} along dimension {}", i,
                              xs[i].shapeStr(), xs[0].shapeStr(), d));
    }
    total_axis += s[static_cast<std::size_t>(d)];
  }
  Shape out_shape = s0;
  out_shape[static_cast<std::size_t>(d)] = total_axis;
  std::int64_t outer = 0, inner = 0;
  axisView(s0, d, outer, inner);
  Tensor y = Tensor::empty(out_shape);
  std::vector<Window> wins;
  int offset = 0;
  for (const Tensor& x : xs) {
    Window w;
    w.C = cnn::toInt(total_axis, op);
    w.W = cnn::toInt(inner, op);
    w.c0 = offset;
    w.c = cnn::toInt(x.size(d), op);
    w.w = w.W;
    offset += w.c;
    wins.push_back(w);
    cnn::toInt(x.numel(), op);
    cnn::launchRows(kFile, "window_put", x.numel() / std::max(1, w.w), w.w, x.buffer(), w.C, w.H, w.W, w.c0,
                    w.y0, w.x0, w.c, w.h, w.w, y.buffer());
  }
  if (needsGrad(xs)) {
    record(op, xs, {y}, [xs = gradHandles(xs), wins](const std::vector<Tensor>& g) {
      for (std::size_t i = 0; i < xs.size(); ++i) {
        if (!xs[i].requiresGrad()) continue;
        GradSlot s = gradSlot(xs[i]);
        windowGet(g[0], wins[i], s.beta, s.grad, "concat");
      }
    });
  }
  return y;
}

Tensor narrow(const Tensor& x, int dim, std::int64_t start, std::int64_t length) {
  constexpr const char* op = "narrow";
  cnn::requireDefined(op, x, "x");
  const int d = normDim(op, dim, x.ndim());
  const std::int64_t n = x.size(d);
  if (start < 0 || length < 0 || start + length > n) {
    throw Error(fmt::format("narrow: range [{}, {}) outside dimension {} of size {} (shape {})", start,
                            start + length, d, n, x.shapeStr()));
  }
  std::int64_t outer = 0, inner = 0;
  axisView(x.shape(), d, outer, inner);
  Window w;
  w.C = cnn::toInt(n, op);
  w.W = cnn::toInt(inner, op);
  w.c0 = cnn::toInt(start, op);
  w.c = cnn::toInt(length, op);
  w.w = w.W;
  Shape out_shape = x.shape();
  out_shape[static_cast<std::size_t>(d)] = length;
  return windowOp(op, x, w, out_shape);
}

Tensor sliceChannels(const Tensor& x, std::int64_t start, std::int64_t count) {
  cnn::require4d("sliceChannels", x, "x");
  return narrow(x, 1, start, count);
}

Tensor crop2d(const Tensor& x, std::int64_t top, std::int64_t left, std::int64_t h, std::int64_t w) {
  constexpr const char* op = "crop2d";
  cnn::require4d(op, x, "x");
  const std::int64_t H = x.size(2), W = x.size(3);
  if (top < 0 || left < 0 || h < 0 || w < 0 || top + h > H || left + w > W) {
    throw Error(fmt::format("crop2d: window {}x{} at ({}, {}) does not fit the {}x{} planes of {}", h, w, top,
                            left, H, W, x.shapeStr()));
  }
  Window win;
  win.C = cnn::toInt(x.size(1), op);
  win.H = cnn::toInt(H, op);
  win.W = cnn::toInt(W, op);
  win.y0 = cnn::toInt(top, op);
  win.x0 = cnn::toInt(left, op);
  win.c = win.C;
  win.h = cnn::toInt(h, op);
  win.w = cnn::toInt(w, op);
  return windowOp(op, x, win, {x.size(0), x.size(1), h, w});
}

Tensor centerCrop2d(const Tensor& x, std::int64_t h, std::int64_t w) {
  cnn::require4d("centerCrop2d", x, "x");
  if (h > x.size(2) || w > x.size(3) || h < 0 || w < 0) {
    throw Error(fmt::format("centerCrop2d: target {}x{} larger than the planes of {}", h, w, x.shapeStr()));
  }
  return crop2d(x, (x.size(2) - h) / 2, (x.size(3) - w) / 2, h, w);
}

}  // namespace endodepth
