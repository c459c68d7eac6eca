// Host wrappers of the geometry kernels (kernels/geometry.cl).
#include "loss/geometry.h"

#include <fmt/format.h>

#include <cmath>

#include "loss/rows.h"
#include "runtime/autograd.h"
#include "runtime/error.h"
#include "runtime/ops.h"

namespace endodepth {
namespace {

using loss_detail::kLocal;
constexpr const char* kFile = "geometry.cl";

void requireDefined(const Tensor& t, const char* op, const char* which) {
  if (!t.defined()) throw Error(fmt::format("{}: {} is undefined", op, which));
}

// [B, C, H, W] or [C, H, W] -> (B*C, H, W).
void planeDims(const Tensor& x, const char* op, int& BC, int& H, int& W) {
  requireDefined(x, op, "the input");
  if (x.ndim() != 3 && x.ndim() != 4) {
    throw Error(fmt::format("{}: expected [B, C, H, W] or [C, H, W], got {}", op, x.shapeStr()));
  }
  H = detail::toInt(x.size(-2), op);
  W = detail::toInt(x.size(-1), op);
  BC = detail::toInt(x.numel() / std::max<std::int64_t>(1, x.size(-2) * x.size(-1)), op);
}

void requirePointShape(const Tensor& t, const char* op, const char* which) {
  requireDefined(t, op, which);
  if (t.ndim() != 4 || t.size(1) != 3) {
    throw Error(fmt::format("{}: {} must be [B, 3, H, W], got {}", op, which, t.shapeStr()));
  }
}

}  // namespace

void Intrinsics::validate(const std::string& what) const {
  auto bad = [&](const char* name, float v, bool positive) {
    if (!std::isfinite(v) || (positive && v <= 0.0f)) {
      throw Error(
          fmt::format("{}: {} must be {}, got {}", what, name, positive ? "finite and > 0" : "finite", v));
    }
  };
  bad("fx", fx, true);
  bad("fy", fy, true);
  bad("cx", cx, false);
  bad("cy", cy, false);
}

DepthDims depthDims(const Tensor& depth, const char* op) {
  requireDefined(depth, op, "the depth map");
  const Shape& s = depth.shape();
  DepthDims d;
  if (s.size() == 2) {
    d.B = 1;
  } else if (s.size() == 3) {
    d.B = detail::toInt(s[0], op);
  } else if (s.size() == 4 && s[1] == 1) {
    d.B = detail::toInt(s[0], op);
  } else {
    throw Error(fmt::format("{}: a depth map must be [H, W], [B, H, W] or [B, 1, H, W], got {}", op,
                            depth.shapeStr()));
  }
  d.H = detail::toInt(s[s.size() - 2], op);
  d.W = detail::toInt(s[s.size() - 1], op);
  // Point images [B, 3, H, W] are indexed with int.
  detail::toInt(static_cast<std::int64_t>(d.B) * d.H * d.W * 3, op);
  return d;
}

Tensor backproject(const Tensor& depth, const Intrinsics& K) {
  const char* op = "backproject";
  K.validate(op);
  const DepthDims d = depthDims(depth, op);
  Tensor P = Tensor::empty({d.B, 3, d.H, d.W});
  const std::int64_t n = static_cast<std::int64_t>(d.B) * d.H * d.W;
  launch1d({kFile, "backproject_fwd"}, n, kLocal, depth.buffer(), d.B, d.H, d.W, K.fx, K.fy, K.cx, K.cy,
           P.buffer());
  if (needsGrad({depth})) {
    record(op, {depth}, {P}, [depth, d, K, n](const std::vector<Tensor>& g) {
      GradSlot s = gradSlot(depth);
      launch1d({kFile, "backproject_bwd"}, n, kLocal, g[0].buffer(), d.B, d.H, d.W, K.fx, K.fy, K.cx, K.cy,
               s.beta, s.grad.buffer());
    });
  }
  return P;
}

SobelGradients sobel(const Tensor& x) {
  const char* op = "sobel";
  int BC = 0, H = 0, W = 0;
  planeDims(x, op, BC, H, W);
  Tensor gx = Tensor::empty(x.shape()), gy = Tensor::empty(x.shape());
  const std::int64_t n = static_cast<std::int64_t>(BC) * H * W;
  launch1d({kFile, "sobel_fwd"}, n, kLocal, x.buffer(), BC, H, W, gx.buffer(), gy.buffer());
  if (needsGrad({x})) {
    record(op, {x}, {gx, gy}, [x, BC, H, W, n](const std::vector<Tensor>& g) {
      GradSlot s = gradSlot(x);
      Tensor zx = g[0], zy = g[1];
      if (!zx.defined() || !zy.defined()) {
        Tensor z = Tensor::zeros(x.shape());
        if (!zx.defined()) zx = z;
        if (!zy.defined()) zy = z;
      }
      launch1d({kFile, "sobel_bwd"}, n, kLocal, zx.buffer(), zy.buffer(), BC, H, W, s.beta, s.grad.buffer());
    });
  }
  return {gx, gy};
}

Tensor normalsFromGradients(const Tensor& gx, const Tensor& gy) {
  const char* op = "normalsFromGradients";
  requirePointShape(gx, op, "gx");
  requirePointShape(gy, op, "gy");
  if (gx.shape() != gy.shape()) {
    throw Error(fmt::format("{}: gx {} and gy {} differ in shape", op, gx.shapeStr(), gy.shapeStr()));
  }
  const int B = detail::toInt(gx.size(0), op);
  const int HW = detail::toInt(gx.size(2) * gx.size(3), op);
  Tensor N = Tensor::empty(gx.shape());
  const std::int64_t n = static_cast<std::int64_t>(B) * HW;
  launch1d({kFile, "normal_fwd"}, n, kLocal, gx.buffer(), gy.buffer(), B, HW, N.buffer());
  if (needsGrad({gx, gy})) {
    record(op, {gx, gy}, {N}, [gx, gy, B, HW, n](const std::vector<Tensor>& g) {
      GradSlot sx, sy;
      const int wx = gx.requiresGrad() ? 1 : 0, wy = gy.requiresGrad() ? 1 : 0;
      if (wx) sx = gradSlot(gx);
      if (wy) sy = gradSlot(gy);
      // An input that needs no gradient still needs a buffer argument; the kernel does not touch it.
      const cl::Buffer& bx = wx ? sx.grad.buffer() : gx.buffer();
      const cl::Buffer& by = wy ? sy.grad.buffer() : gy.buffer();
      launch1d({kFile, "normal_bwd"}, n, kLocal, g[0].buffer(), gx.buffer(), gy.buffer(), B, HW, wx, sx.beta,
               bx, wy, sy.beta, by);
    });
  }
  return N;
}

Tensor depthNormals(const Tensor& depth, const Intrinsics& K) {
  const SobelGradients g = sobel(backproject(depth, K));
  return normalsFromGradients(g.gx, g.gy);
}

}  // namespace endodepth
