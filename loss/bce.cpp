// Binary cross-entropy and L1 terms: kernels/bce.cl; the means reuse runtime/ops.h's deterministic mean().
#include "loss/bce.h"

#include <fmt/format.h>

#include "runtime/autograd.h"
#include "runtime/ops.h"
#include "runtime/ops_cnn_common.h"

namespace endodepth {
namespace {

constexpr const char* kFile = "bce.cl";

void requireSame(const char* op, const Tensor& a, const Tensor& b, const char* an, const char* bn) {
  cnn::requireDefined(op, a, an);
  cnn::requireDefined(op, b, bn);
  if (a.shape() != b.shape()) {
    throw Error(fmt::format("{}: {} {} and {} {} differ in shape", op, an, a.shapeStr(), bn, b.shapeStr()));
  }
}

}  // namespace

Tensor binaryCrossEntropyElementwise(const Tensor& p, const Tensor& t, const Tensor& weight) {
  constexpr const char* op = "binaryCrossEntropy";
  requireSame(op, p, t, "probabilities", "targets");
  const bool has_w = weight.defined();
  if (has_w) requireSame(op, p, weight, "probabilities", "weight");
  if (t.requiresGrad() || (has_w && weight.requiresGrad())) {
    throw Error(fmt::format("{}: targets and weight are constants (they must not require grad)", op));
  }
  const int n = cnn::toInt(p.numel(), op);
  const Tensor w = has_w ? weight : t;  // not read when has_w == 0
  const int hw = has_w ? 1 : 0;
  Tensor y = Tensor::empty(p.shape());
  launch1d({kFile, "bce_fwd"}, n, cnn::kLocal, p.buffer(), t.buffer(), w.buffer(), hw, y.buffer(), n);
  if (needsGrad({p})) {
    record(op, {p}, {y}, [p, t, w, hw, n](const std::vector<Tensor>& g) {
      GradSlot s = gradSlot(p);
      launch1d({kFile, "bce_bwd"}, n, cnn::kLocal, g[0].buffer(), p.buffer(), t.buffer(), w.buffer(), hw,
               s.beta, s.grad.buffer(), n);
    });
  }
  return y;
}

Tensor binaryCrossEntropy(const Tensor& p, const Tensor& t, const Tensor& weight) {
  return mean(binaryCrossEntropyElementwise(p, t, weight));
}

Tensor absDiff(const Tensor& a, const Tensor& b) {
  constexpr const char* op = "absDiff";
  requireSame(op, a, b, "a", "b");
  const int n = cnn::toInt(a.numel(), op);
  Tensor y = Tensor::empty(a.shape());
  launch1d({kFile, "abs_diff_fwd"}, n, cnn::kLocal, a.buffer(), b.buffer(), y.buffer(), n);
  if (needsGrad({a, b})) {
    record(op, {a, b}, {y}, [a, b, n](const std::vector<Tensor>& g) {
      if (a.requiresGrad()) {
        GradSlot s = gradSlot(a);
        launch1d({kFile, "abs_diff_bwd"}, n, cnn::kLocal, g[0].buffer(), a.buffer(), b.buffer(), 1.0f, s.beta,
                 s.grad.buffer(), n);
      }
      if (b.requiresGrad()) {
        GradSlot s = gradSlot(b);
        launch1d({kFile, "abs_diff_bwd"}, n, cnn::kLocal, g[0].buffer(), a.buffer(), b.buffer(), -1.0f,
                 s.beta, s.grad.buffer(), n);
      }
    });
  }
  return y;
}

Tensor l1Loss(const Tensor& a, const Tensor& b) {
  return mean(absDiff(a, b));
}

}  // namespace endodepth
