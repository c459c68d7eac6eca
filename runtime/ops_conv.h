// Convolutions and weight norm: kernels/conv.cl around the GEMM of runtime/gemm.h (im2col + GEMM; 1x1
// stride-1 convolutions use the input directly). Tensors are NCHW; recorded on the tape.
#pragma once

#include "runtime/tensor.h"

namespace endodepth {

struct Conv2dGeometry {
  int stride_h = 1, stride_w = 1;
  int pad_h = 0, pad_w = 0;
  static Conv2dGeometry square(int stride, int pad) { return {stride, stride, pad, pad}; }
};

// PyTorch F.conv2d (groups 1, dilation 1): x [N, Cin, H, W], w [Cout, Cin, kh, kw], bias [Cout] or undefined.
// Output [N, Cout, (H + 2 pad_h - kh) / stride_h + 1, (W + 2 pad_w - kw) / stride_w + 1].
Tensor conv2d(const Tensor& x, const Tensor& w, const Tensor& bias, const Conv2dGeometry& g);
Tensor conv2d(const Tensor& x, const Tensor& w, const Tensor& bias = {}, int stride = 1, int padding = 0);
// relu(conv2d(...)) as one op: the same values and gradients bit for bit, without keeping the convolution's output
// before the ReLU (the ReLU runs in place; the backward masks the gradient with the output's sign).
Tensor conv2dRelu(const Tensor& x, const Tensor& w, const Tensor& bias = {}, int stride = 1, int padding = 0);

// PyTorch F.conv_transpose2d (groups 1, dilation 1, output_padding 0): x [N, Cin, H, W], w [Cin, Cout, kh,
// kw], bias [Cout] or undefined. Output [N, Cout, (H - 1) stride_h - 2 pad_h + kh, (W - 1) stride_w - 2 pad_w
// + kw]: k3 s2 p0 gives 2n + 1 (crop with centerCrop2d), k4 s2 p1 gives 2n.
Tensor convTranspose2d(const Tensor& x, const Tensor& w, const Tensor& bias, const Conv2dGeometry& g);
Tensor convTranspose2d(const Tensor& x, const Tensor& w, const Tensor& bias = {}, int stride = 1,
                       int padding = 0);

// Weight norm with PyTorch's weight_norm(dim = 0) semantics: w = g * v / |v| per output channel (dimension
// 0), the norm over all other dimensions. v [O, ...], g [O, 1, ..., 1] (or any shape with O elements).
// Output: v's shape.
Tensor weightNorm(const Tensor& v, const Tensor& g);

}  // namespace endodepth
