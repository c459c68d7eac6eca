#include "nets/layers.h"

#include "runtime/ops_layernorm.h"
#include "runtime/ops_linear.h"
#include "runtime/ops_norm.h"

namespace endodepth::nets {

Conv2d::Conv2d(Initializer& init, int in, int out, int kernel, int stride_, int padding_, bool has_bias)
    : stride(stride_), padding(padding_) {
  const std::int64_t fan_in = static_cast<std::int64_t>(in) * kernel * kernel;
  weight = registerParameter("weight", {out, in, kernel, kernel},
                             init.kaimingUniformDefault(static_cast<std::int64_t>(out) * fan_in, fan_in));
  if (has_bias) bias = registerParameter("bias", {out}, init.kaimingUniformDefault(out, fan_in));
}

Tensor Conv2d::forward(const Tensor& x) const {
  return conv2d(x, weight, bias, stride, padding);
}

ConvTranspose2d::ConvTranspose2d(Initializer& init, int in, int out, int kernel, int stride_, int padding_,
                                 bool has_bias)
    : stride(stride_), padding(padding_) {
  // PyTorch computes fan_in from weight.size(1) * k * k, i.e. the output channels of a transposed convolution.
  const std::int64_t fan_in = static_cast<std::int64_t>(out) * kernel * kernel;
  weight = registerParameter("weight", {in, out, kernel, kernel},
                             init.kaimingUniformDefault(static_cast<std::int64_t>(in) * fan_in, fan_in));
  if (has_bias) bias = registerParameter("bias", {out}, init.kaimingUniformDefault(out, fan_in));
}

Tensor ConvTranspose2d::forward(const Tensor& x) const {
  return convTranspose2d(x, weight, bias, stride, padding);
}

BatchNorm2d::BatchNorm2d(Initializer& init, int channels, float eps_) : eps(eps_) {
  weight = registerParameter("weight", {channels}, init.constant(channels, 1.0f));
  bias = registerParameter("bias", {channels}, init.constant(channels, 0.0f));
}

Tensor BatchNorm2d::forward(const Tensor& x) const {
  return batchNorm2d(x, weight, bias, eps);
}

Tensor BatchNorm2d::forwardRelu(const Tensor& x) const {
  return batchNorm2dRelu(x, weight, bias, eps);
}

Linear::Linear(Initializer& init, int in, int out, bool has_bias) {
  weight = registerParameter("weight", {out, in},
                             init.kaimingUniformDefault(static_cast<std::int64_t>(out) * in, in));
  if (has_bias) bias = registerParameter("bias", {out}, init.kaimingUniformDefault(out, in));
}

Tensor Linear::forward(const Tensor& x) const {
  return linear(x, weight, bias);
}

LayerNorm::LayerNorm(Initializer& init, int features, float eps_) : eps(eps_) {
  weight = registerParameter("weight", {features}, init.constant(features, 1.0f));
  bias = registerParameter("bias", {features}, init.constant(features, 0.0f));
}

Tensor LayerNorm::forward(const Tensor& x) const {
  return layerNorm(x, weight, bias, eps);
}

}  // namespace endodepth::nets
