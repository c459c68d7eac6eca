// Affine maps by device scalars: kernels/scalar_affine.cl; the scalar gradients reduce with sum()
// (deterministic).
#include "runtime/ops_scalar_affine.h"

#include <fmt/format.h>

#include "runtime/autograd.h"
#include "runtime/context.h"
#include "runtime/error.h"
#include "runtime/ops.h"

namespace endodepth {
namespace {

constexpr const char* kFile = "scalar_affine.cl";
constexpr std::size_t kLocal = 64;

Tensor scalarAffine(const char* op, const Tensor& x, const Tensor& m, const Tensor& s, int mode) {
  if (!x.defined() || !m.defined() || !s.defined())
    throw Error(fmt::format("{}: an operand is undefined", op));
  if (m.numel() != 1 || s.numel() != 1) {
    throw Error(
        fmt::format("{}: m and s must have one element, got {} and {}", op, m.shapeStr(), s.shapeStr()));
  }
  const int n = detail::toInt(x.numel(), op);
  Tensor y = Tensor::empty(x.shape());
  launch1d({kFile, "scalar_affine_fwd"}, n, kLocal, x.buffer(), m.buffer(), s.buffer(), y.buffer(), n, mode);
  if (needsGrad({x, m, s})) {
    record(op, {x, m, s}, {y}, [x, m, s, y, n, mode](const std::vector<Tensor>& g) {
      if (!g[0].defined()) return;
      if (x.requiresGrad()) {
        GradSlot gs = gradSlot(x);
        launch1d({kFile, "scalar_affine_bwd_x"}, n, kLocal, g[0].buffer(), s.buffer(), gs.beta,
                 gs.grad.buffer(), n, mode);
      }
      if (!m.requiresGrad() && !s.requiresGrad()) return;
      // Recording is off inside backward functions.
      const Tensor sg = sum(g[0]);
      const Tensor sq = sum(mul(g[0], mode == 0 ? y : x));
      GradSlot gm = m.requiresGrad() ? gradSlot(m) : GradSlot{sg, -1.0f};
      GradSlot gsd = s.requiresGrad() ? gradSlot(s) : GradSlot{sq, -1.0f};
      launch1d({kFile, "scalar_affine_bwd_scalars"}, 1, 1, sg.buffer(), sq.buffer(), s.buffer(), gm.beta,
               gm.grad.buffer(), gsd.beta, gsd.grad.buffer(), mode);
    });
  }
  return y;
}

}  // namespace

Tensor scalarNormalize(const Tensor& x, const Tensor& m, const Tensor& s) {
  return scalarAffine("scalarNormalize", x, m, s, 0);
}

Tensor scalarDenormalize(const Tensor& x, const Tensor& m, const Tensor& s) {
  return scalarAffine("scalarDenormalize", x, m, s, 1);
}

}  // namespace endodepth
