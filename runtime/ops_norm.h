// BatchNorm2d with batch statistics: kernels/norm.cl. Recorded on the tape.
#pragma once

#include "runtime/tensor.h"

namespace endodepth {

// PyTorch BatchNorm2d in training mode, without running statistics (STTR-light normalises with the current
// batch's statistics in training and inference): per channel over N, H, W, mean and biased variance,
// y = (x - mean) / sqrt(var + eps) * weight + bias. x [N, C, H, W] (or [N, C]); weight and bias [C], both
// defined (affine) or both undefined; at least 2 values per channel (as PyTorch in training mode). The
// backward is exact (through the statistics).
Tensor batchNorm2d(const Tensor& x, const Tensor& weight, const Tensor& bias, float eps = 1e-5f);

// relu(batchNorm2d(x, weight, bias, eps)) as one op: the same values and gradients bit for bit, without the
// normalised tensor before the ReLU (one pass less each way, and nothing but the output kept for the backward,
// which recomputes the ReLU's mask from x and the statistics).
Tensor batchNorm2dRelu(const Tensor& x, const Tensor& weight, const Tensor& bias, float eps = 1e-5f);

}  // namespace endodepth
