// Softmax and logsumexp: kernels/softmax.cl.
#include "runtime/ops_softmax.h"

#include <fmt/format.h>

#include "runtime/autograd.h"
#include "runtime/context.h"
#include "runtime/error.h"
#include "runtime/ops.h"

namespace endodepth {
namespace {

constexpr const char* kFile = "softmax.cl";
constexpr std::size_t kLocal = 64;

}  // namespace

Tensor softmax(const Tensor& x, const Tensor& mask) {
  if (!x.defined()) throw Error("softmax: x is undefined");
  if (x.ndim() < 1) throw Error("softmax: x must have at least one dimension");
  const int n = detail::toInt(x.size(-1), "softmax");
  const int rows = n == 0 ? 0 : detail::toInt(x.numel() / n, "softmax");
  int mask_rows = 1;
  if (mask.defined()) {
    const Shape& xs = x.shape();
    const Shape& ms = mask.shape();
    const bool trailing =
        ms.size() >= 1 && ms.size() <= xs.size() && std::equal(ms.begin(), ms.end(), xs.end() - ms.size());
    if (!trailing) {
      throw Error(fmt::format("softmax: mask {} must equal the trailing dimensions of x {}", mask.shapeStr(),
                              x.shapeStr()));
    }
    mask_rows = detail::toInt(mask.numel() / std::max(n, 1), "softmax");
  }
  Tensor y = Tensor::empty(x.shape());
  launch1d({kFile, "softmax_fwd"}, rows, kLocal, x.buffer(), mask.defined() ? mask.buffer() : x.buffer(),
           mask.defined() ? 1 : 0, std::max(mask_rows, 1), y.buffer(), rows, n);
  if (needsGrad({x})) {
    record("softmax", {x}, {y}, [x, y, rows, n](const std::vector<Tensor>& g) {
      GradSlot s = gradSlot(x);
      launch1d({kFile, "softmax_bwd"}, rows, kLocal, y.buffer(), g[0].buffer(), s.beta, s.grad.buffer(), rows,
               n);
    });
  }
  return y;
}

Tensor logsumexp(const Tensor& x, int axis) {
  if (!x.defined()) throw Error("logsumexp: x is undefined");
  const int nd = x.ndim();
  const int ax = axis < 0 ? axis + nd : axis;
  if (nd < 1 || ax < 0 || ax >= nd) {
    throw Error(fmt::format("logsumexp: axis {} out of range for x {}", axis, x.shapeStr()));
  }
  std::int64_t outer = 1, inner = 1;
  for (int i = 0; i < ax; ++i) outer *= x.size(i);
  for (int i = ax + 1; i < nd; ++i) inner *= x.size(i);
  const int n = detail::toInt(x.size(ax), "logsumexp");
  const int o = detail::toInt(outer, "logsumexp"), in = detail::toInt(inner, "logsumexp");
  Shape out_shape = x.shape();
  out_shape.erase(out_shape.begin() + ax);
  Tensor y = Tensor::empty(out_shape);
  launch1d({kFile, "logsumexp_fwd"}, outer * inner, kLocal, x.buffer(), y.buffer(), o, n, in);
  if (needsGrad({x})) {
    record("logsumexp", {x}, {y}, [x, y, o, n, in](const std::vector<Tensor>& g) {
      GradSlot s = gradSlot(x);
      launch1d({kFile, "logsumexp_bwd"}, static_cast<std::int64_t>(o) * n * in, kLocal, x.buffer(),
               y.buffer(), g[0].buffer(), s.beta, s.grad.buffer(), o, n, in);
    });
  }
  return y;
}

}  // namespace endodepth
