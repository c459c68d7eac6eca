// BatchNorm2d: kernels/norm.cl. Statistics and backward sums use one work-group per channel (fixed order).
#include "runtime/ops_norm.h"

#include "runtime/autograd.h"
#include "runtime/ops_cnn_common.h"

namespace endodepth {
namespace {
constexpr const char* kFile = "norm.cl";

Tensor batchNormImpl(const Tensor& x, const Tensor& weight, const Tensor& bias, float eps, bool relu) {
  const char* op = relu ? "batchNorm2dRelu" : "batchNorm2d";
  cnn::requireDefined(op, x, "input");
  if (x.ndim() < 2) throw Error(fmt::format("batchNorm2d: input must be [N, C, ...], got {}", x.shapeStr()));
  if (weight.defined() != bias.defined()) {
    throw Error("batchNorm2d: weight and bias must both be given (affine) or both be undefined");
  }
  const int N = cnn::toInt(x.size(0), op), C = cnn::toInt(x.size(1), op);
  const int HW = C == 0 || N == 0 ? 0 : cnn::toInt(x.numel() / (static_cast<std::int64_t>(N) * C), op);
  if (static_cast<std::int64_t>(N) * HW < 2) {  // as PyTorch in training mode: batch statistics need 2 values
    throw Error(
        fmt::format("batchNorm2d: expected more than 1 value per channel, got input {}", x.shapeStr()));
  }
  const bool affine = weight.defined();
  for (const Tensor* t : {&weight, &bias}) {
    if (affine && (t->ndim() != 1 || t->size(0) != C)) {
      throw Error(fmt::format("batchNorm2d: weight and bias must be [{}] for input {}, got {}", C,
                              x.shapeStr(), t->shapeStr()));
    }
  }
  Tensor mean = Tensor::empty({C});
  Tensor invstd = Tensor::empty({C});
  cnn::launchPerChannel(kFile, "bn_stats", C, x.buffer(), N, C, HW, eps, mean.buffer(), invstd.buffer());
  Tensor y = Tensor::empty(x.shape());
  const cl::Buffer& wb = affine ? weight.buffer() : mean.buffer();  // unused placeholders when not affine
  const cl::Buffer& bb = affine ? bias.buffer() : mean.buffer();
  const std::int64_t rows = std::int64_t{N} * C;
  cnn::launchRows(kFile, "bn_fwd", rows, HW, x.buffer(), mean.buffer(), invstd.buffer(), wb, bb,
                  affine ? 1 : 0, relu ? 1 : 0, C, HW, y.buffer());
  std::vector<Tensor> inputs{x};
  if (affine) {
    inputs.push_back(weight);
    inputs.push_back(bias);
  }
  if (needsGrad(inputs)) {
    record(op, inputs, {y},
           [x, weight, bias, mean, invstd, affine, relu, N, C, HW, rows](const std::vector<Tensor>& g) {
             const Tensor& dy = g[0];
             const bool want_w = affine && weight.requiresGrad(), want_b = affine && bias.requiresGrad();
             GradSlot sw, sb;
             if (want_w) sw = gradSlot(weight);
             if (want_b) sb = gradSlot(bias);
             Tensor sums = Tensor::empty({2, C});
             const cl::Buffer& w = affine ? weight.buffer() : mean.buffer();
             const cl::Buffer& b = affine ? bias.buffer() : mean.buffer();
             cnn::launchPerChannel(kFile, "bn_bwd_reduce", C, dy.buffer(), x.buffer(), mean.buffer(),
                                   invstd.buffer(), w, b, affine ? 1 : 0, relu ? 1 : 0, N, C, HW,
                                   sums.buffer(), want_w ? 1 : 0, sw.beta,
                                   want_w ? sw.grad.buffer() : sums.buffer(), want_b ? 1 : 0, sb.beta,
                                   want_b ? sb.grad.buffer() : sums.buffer());
             if (x.requiresGrad()) {
               GradSlot sx = gradSlot(x);
               cnn::launchRows(kFile, "bn_bwd_input", rows, HW, dy.buffer(), x.buffer(), mean.buffer(),
                               invstd.buffer(), w, b, affine ? 1 : 0, relu ? 1 : 0, sums.buffer(), N, C, HW,
                               sx.beta, sx.grad.buffer());
             }
           });
  }
  return y;
}

}  // namespace

Tensor batchNorm2d(const Tensor& x, const Tensor& weight, const Tensor& bias, float eps) {
  return batchNormImpl(x, weight, bias, eps, false);
}

Tensor batchNorm2dRelu(const Tensor& x, const Tensor& weight, const Tensor& bias, float eps) {
  return batchNormImpl(x, weight, bias, eps, true);
}

}  // namespace endodepth
