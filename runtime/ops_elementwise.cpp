// Element-wise ops: kernels/elementwise.cl.
#include <fmt/format.h>

#include "runtime/autograd.h"
#include "runtime/context.h"
#include "runtime/error.h"
#include "runtime/ops.h"

namespace endodepth {
namespace {

constexpr std::size_t kLocal =
    64;  // fixed 1-D work-group size of element-wise kernels (PoCL recompiles per size)
constexpr const char* kFile = "elementwise.cl";

void requireDefined(const char* op, const Tensor& t, const char* which) {
  if (!t.defined()) throw Error(fmt::format("{}: operand {} is undefined", op, which));
}

void requireSameShape(const char* op, const Tensor& a, const Tensor& b) {
  requireDefined(op, a, "a");
  requireDefined(op, b, "b");
  if (a.shape() != b.shape()) {
    throw Error(fmt::format("{}: operands have different shapes {} and {}", op, a.shapeStr(), b.shapeStr()));
  }
}

}  // namespace

namespace detail {
int toInt(std::int64_t v, const char* op) {
  if (v < 0 || v > 0x7fffffff)
    throw Error(fmt::format("{}: size {} does not fit the kernels' int range", op, v));
  return static_cast<int>(v);
}
}  // namespace detail

void fillInto(const Tensor& y, float value) {
  requireDefined("fill", y, "y");
  const int n = detail::toInt(y.numel(), "fill");
  launch1d({kFile, "fill"}, n, kLocal, y.buffer(), n, value);
}

void axpbyInto(float alpha, const Tensor& x, float beta, const Tensor& y) {
  requireSameShape("axpby", x, y);
  const int n = detail::toInt(x.numel(), "axpby");
  launch1d({kFile, "axpby"}, n, kLocal, alpha, x.buffer(), beta, y.buffer(), n);
}

Tensor add(const Tensor& a, const Tensor& b) {
  requireSameShape("add", a, b);
  const int n = detail::toInt(a.numel(), "add");
  Tensor y = Tensor::empty(a.shape());
  launch1d({kFile, "add_fwd"}, n, kLocal, a.buffer(), b.buffer(), y.buffer(), n);
  if (needsGrad({a, b})) {
    record("add", {a, b}, {y}, [a = a.gradHandle(), b = b.gradHandle()](const std::vector<Tensor>& g) {
      for (const Tensor& in : {a, b}) {
        if (!in.requiresGrad()) continue;
        GradSlot s = gradSlot(in);
        axpbyInto(1.0f, g[0], s.beta, s.grad);
      }
    });
  }
  return y;
}

Tensor addRelu(const Tensor& a, const Tensor& b) {
  requireSameShape("addRelu", a, b);
  const int n = detail::toInt(a.numel(), "addRelu");
  Tensor y = Tensor::empty(a.shape());
  launch1d({kFile, "add_relu_fwd"}, n, kLocal, a.buffer(), b.buffer(), y.buffer(), n);
  if (needsGrad({a, b})) {
    // As relu(add(a, b)): relu's mask from the output (see relu), accumulated straight into each input's gradient
    // (what add's backward would add, in the same single rounding).
    const Tensor y_saved = y.detach();
    record("addRelu", {a, b}, {y},
           [a = a.gradHandle(), b = b.gradHandle(), y_saved, n](const std::vector<Tensor>& g) {
             for (const Tensor& in : {a, b}) {
               if (!in.requiresGrad()) continue;
               GradSlot s = gradSlot(in);
               launch1d({kFile, "relu_bwd"}, n, kLocal, g[0].buffer(), y_saved.buffer(), s.beta,
                        s.grad.buffer(), n);
             }
           });
  }
  return y;
}

Tensor mul(const Tensor& a, const Tensor& b) {
  requireSameShape("mul", a, b);
  const int n = detail::toInt(a.numel(), "mul");
  Tensor y = Tensor::empty(a.shape());
  launch1d({kFile, "mul_fwd"}, n, kLocal, a.buffer(), b.buffer(), y.buffer(), n);
  if (needsGrad({a, b})) {
    record("mul", {a, b}, {y}, [a, b, n](const std::vector<Tensor>& g) {
      if (a.requiresGrad()) {
        GradSlot s = gradSlot(a);
        launch1d({kFile, "mul_bwd"}, n, kLocal, g[0].buffer(), b.buffer(), s.beta, s.grad.buffer(), n);
      }
      if (b.requiresGrad()) {
        GradSlot s = gradSlot(b);
        launch1d({kFile, "mul_bwd"}, n, kLocal, g[0].buffer(), a.buffer(), s.beta, s.grad.buffer(), n);
      }
    });
  }
  return y;
}

Tensor scale(const Tensor& x, float s) {
  requireDefined("scale", x, "x");
  const int n = detail::toInt(x.numel(), "scale");
  Tensor y = Tensor::empty(x.shape());
  launch1d({kFile, "scale_fwd"}, n, kLocal, x.buffer(), s, y.buffer(), n);
  if (needsGrad({x})) {
    record("scale", {x}, {y}, [x = x.gradHandle(), s](const std::vector<Tensor>& g) {
      GradSlot slot = gradSlot(x);
      axpbyInto(s, g[0], slot.beta, slot.grad);
    });
  }
  return y;
}

Tensor relu(const Tensor& x) {
  requireDefined("relu", x, "x");
  const int n = detail::toInt(x.numel(), "relu");
  Tensor y = Tensor::empty(x.shape());
  launch1d({kFile, "relu_fwd"}, n, kLocal, x.buffer(), y.buffer(), n);
  if (needsGrad({x})) {
    // The backward reads the output, not the input: y = fmax(x, 0) is > 0 exactly where x > 0 (NaN maps to 0,
    // -0 to +-0), so the mask and hence the gradient are the same bits, and x's contents are not needed after
    // the forward (the next op, typically a convolution, keeps y anyway): x is held as a gradient handle, so its
    // memory is freed once nothing else reads it. y is held through a detached tensor (same storage). No op
    // writes into another op's output, so y still holds the forward values when the backward runs.
    const Tensor y_saved = y.detach();
    record("relu", {x}, {y}, [x = x.gradHandle(), y_saved, n](const std::vector<Tensor>& g) {
      GradSlot s = gradSlot(x);
      launch1d({kFile, "relu_bwd"}, n, kLocal, g[0].buffer(), y_saved.buffer(), s.beta, s.grad.buffer(), n);
    });
  }
  return y;
}

}  // namespace endodepth
