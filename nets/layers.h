// Layer modules over the kernel library's ops, with PyTorch's parameter names, shapes and default
// initialisation (in distribution, from a seeded Initializer), so that a model's state dict matches the official one.
#pragma once

#include "nets/module.h"
#include "runtime/ops_conv.h"

namespace endodepth::nets {

// nn.Conv2d: weight [out, in, k, k], bias [out] (optional). Default init: kaiming_uniform(a = sqrt(5)) for the weight,
// U(-1/sqrt(fan_in), 1/sqrt(fan_in)) for the bias.
class Conv2d : public Module {
 public:
  Conv2d(Initializer& init, int in, int out, int kernel, int stride = 1, int padding = 0, bool bias = true);
  Tensor forward(const Tensor& x) const;
  Tensor weight, bias;
  int stride, padding;
};

// nn.ConvTranspose2d: weight [in, out, k, k], bias [out] (optional); fan_in as PyTorch computes it (out * k * k).
class ConvTranspose2d : public Module {
 public:
  ConvTranspose2d(Initializer& init, int in, int out, int kernel, int stride = 1, int padding = 0,
                  bool bias = true);
  Tensor forward(const Tensor& x) const;
  Tensor weight, bias;
  int stride, padding;
};

// nn.BatchNorm2d normalising with the current batch's statistics always (no running statistics, as STTR-light
// uses it): weight (1) and bias (0), eps 1e-5.
class BatchNorm2d : public Module {
 public:
  explicit BatchNorm2d(Initializer& init, int channels, float eps = 1e-5f);
  Tensor forward(const Tensor& x) const;
  // relu(forward(x)) as one fused op (batchNorm2dRelu: same bits, one tensor and two passes fewer).
  Tensor forwardRelu(const Tensor& x) const;
  Tensor weight, bias;
  float eps;
};

// nn.Linear: weight [out, in], bias [out]; y = x W^T + b over the last dimension.
class Linear : public Module {
 public:
  Linear(Initializer& init, int in, int out, bool bias = true);
  Tensor forward(const Tensor& x) const;
  Tensor weight, bias;
};

// nn.LayerNorm over the last dimension: weight (1), bias (0), eps 1e-5.
class LayerNorm : public Module {
 public:
  LayerNorm(Initializer& init, int features, float eps = 1e-5f);
  Tensor forward(const Tensor& x) const;
  Tensor weight, bias;
  float eps;
};

}  // namespace endodepth::nets
