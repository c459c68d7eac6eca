// Activations: kernels/activation.cl. Sigmoid and tanh differentiate from their output.
#include "runtime/ops_activation.h"

#include "runtime/autograd.h"
#include "runtime/ops_cnn_common.h"

namespace endodepth {
namespace {

constexpr const char* kFile = "activation.cl";

// y = f(x); the backward reads x (from_output false) or y.
Tensor unary(const char* op, const char* fwd, const char* bwd, const Tensor& x, bool from_output) {
  cnn::requireDefined(op, x, "x");
  const int n = cnn::toInt(x.numel(), op);
  Tensor y = Tensor::empty(x.shape());
  launch1d({kFile, fwd}, n, cnn::kLocal, x.buffer(), y.buffer(), n);
  if (needsGrad({x})) {
    // The output is held through a detached handle (same storage) so the node does not own itself.
    const Tensor saved = from_output ? y.detach() : x;
    record(op, {x}, {y}, [x, saved, bwd, n](const std::vector<Tensor>& g) {
      GradSlot s = gradSlot(x);
      launch1d({kFile, bwd}, n, cnn::kLocal, g[0].buffer(), saved.buffer(), s.beta, s.grad.buffer(), n);
    });
  }
  return y;
}

}  // namespace

Tensor leakyRelu(const Tensor& x, float slope) {
  cnn::requireDefined("leakyRelu", x, "x");
  const int n = cnn::toInt(x.numel(), "leakyRelu");
  Tensor y = Tensor::empty(x.shape());
  launch1d({kFile, "leaky_relu_fwd"}, n, cnn::kLocal, x.buffer(), slope, y.buffer(), n);
  if (needsGrad({x})) {
    // With slope >= 0 (and not NaN), y = x > 0 ? x : slope * x is > 0 exactly where x > 0, so the backward
    // reads the output (same mask, same gradient bits) and not x's contents (see relu); a negative or NaN slope
    // flips or poisons the sign, so the input is read then.
    const bool from_output = slope >= 0.0f;
    const Tensor saved = from_output ? y.detach() : x;
    record("leakyRelu", {x}, {y}, [x, saved, slope, n](const std::vector<Tensor>& g) {
      GradSlot s = gradSlot(x);
      launch1d({kFile, "leaky_relu_bwd"}, n, cnn::kLocal, g[0].buffer(), saved.buffer(), slope, s.beta,
               s.grad.buffer(), n);
    });
  }
  return y;
}

Tensor sigmoid(const Tensor& x) {
  return unary("sigmoid", "sigmoid_fwd", "sigmoid_bwd", x, true);
}

Tensor tanh(const Tensor& x) {
  return unary("tanh", "tanh_fwd", "tanh_bwd", x, true);
}

}  // namespace endodepth
