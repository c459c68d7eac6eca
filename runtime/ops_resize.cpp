// Bilinear and nearest resizing: kernels/resize.cl. The scale ratios in / out are computed here in fp32, as
// PyTorch does, and passed to the kernels.
#include "runtime/ops_resize.h"

#include "runtime/autograd.h"
#include "runtime/ops_cnn_common.h"

namespace endodepth {
namespace {

constexpr const char* kFile = "resize.cl";

// bwd == nullptr: the two-pass bilinear backward.
Tensor resize(const char* op, const char* fwd, const char* bwd, const Tensor& x, std::int64_t h,
              std::int64_t w) {
  cnn::require4d(op, x, "input");
  if (h < 1 || w < 1) throw Error(fmt::format("{}: output size {}x{} must be positive", op, h, w));
  if (x.size(2) < 1 || x.size(3) < 1) throw Error(fmt::format("{}: empty input planes {}", op, x.shapeStr()));
  const int NC = cnn::toInt(x.size(0) * x.size(1), op);
  const int H = cnn::toInt(x.size(2), op), W = cnn::toInt(x.size(3), op);
  const int Ho = cnn::toInt(h, op), Wo = cnn::toInt(w, op);
  cnn::toInt(static_cast<std::int64_t>(NC) * Ho * Wo, op);
  const float rh = static_cast<float>(H) / static_cast<float>(Ho);
  const float rw = static_cast<float>(W) / static_cast<float>(Wo);
  Tensor y = Tensor::empty({x.size(0), x.size(1), h, w});
  cnn::launchRows(kFile, fwd, std::int64_t{NC} * Ho, Wo, x.buffer(), H, W, Ho, Wo, rh, rw, y.buffer());
  if (needsGrad({x})) {
    record(op, {x}, {y}, [x = x.gradHandle(), bwd, NC, H, W, Ho, Wo, rh, rw](const std::vector<Tensor>& g) {
      GradSlot s = gradSlot(x);
      if (bwd == nullptr) {  // bilinear: separable, along x into [N * C, Ho, W], then along y
        const Tensor tmp = Tensor::empty({NC, Ho, W});
        cnn::launchRows(kFile, "bilinear_bwd_x", std::int64_t{NC} * Ho, W, g[0].buffer(), W, Wo, rw,
                        tmp.buffer());
        cnn::launchRows(kFile, "bilinear_bwd_y", std::int64_t{NC} * H, W, tmp.buffer(), H, W, Ho, rh, s.beta,
                        s.grad.buffer());
        return;
      }
      cnn::launchRows(kFile, bwd, std::int64_t{NC} * H, W, g[0].buffer(), H, W, Ho, Wo, rh, rw, s.beta,
                      s.grad.buffer());
    });
  }
  return y;
}

}  // namespace

Tensor resizeBilinear(const Tensor& x, std::int64_t h, std::int64_t w) {
  return resize("resizeBilinear", "bilinear_fwd", nullptr, x, h, w);
}

Tensor resizeNearest(const Tensor& x, std::int64_t h, std::int64_t w) {
  return resize("resizeNearest", "nearest_fwd", "nearest_bwd", x, h, w);
}

Tensor upsampleNearest(const Tensor& x, int factor) {
  cnn::require4d("upsampleNearest", x, "input");
  if (factor < 1) throw Error(fmt::format("upsampleNearest: factor {} must be positive", factor));
  return resize("upsampleNearest", "nearest_fwd", "nearest_bwd", x, x.size(2) * factor, x.size(3) * factor);
}

}  // namespace endodepth
