// Activations beyond ReLU (runtime/ops.h): kernels/activation.cl. Any shape; recorded on the tape.
#pragma once

#include "runtime/tensor.h"

namespace endodepth {

// x > 0 ? x : slope * x (PyTorch LeakyReLU; the gradient at 0 is slope). The U-Net uses slope 0.2.
Tensor leakyRelu(const Tensor& x, float slope = 0.2f);
Tensor sigmoid(const Tensor& x);
Tensor tanh(const Tensor& x);

}  // namespace endodepth
