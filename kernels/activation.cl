// Activations beyond ReLU (which lives in elementwise.cl): LeakyReLU, sigmoid, tanh, forward and backward.
// 1-D over n elements, fixed local size 64, every kernel guards i < n. Backward kernels take beta (0 overwrites).
#include "common.h"

__kernel void leaky_relu_fwd(__global const float* x, const float slope, __global float* y, const int n) {
  const int i = get_global_id(0);
  if (i < n) y[i] = x[i] > 0.0f ? x[i] : slope * x[i];
}

// PyTorch's convention: the gradient at exactly 0 is the negative slope. v is the input, or the output when
// slope >= 0 (then y > 0 exactly where x > 0).
__kernel void leaky_relu_bwd(__global const float* g, __global const float* v, const float slope, const float beta,
                             __global float* dx, const int n) {
  const int i = get_global_id(0);
  if (i < n) ACCUMULATE(dx[i], beta, v[i] > 0.0f ? g[i] : slope * g[i]);
}

__kernel void sigmoid_fwd(__global const float* x, __global float* y, const int n) {
  const int i = get_global_id(0);
  if (i < n) y[i] = 1.0f / (1.0f + exp(-x[i]));
}

// From the output: dx = g * y * (1 - y).
__kernel void sigmoid_bwd(__global const float* g, __global const float* y, const float beta, __global float* dx,
                          const int n) {
  const int i = get_global_id(0);
  if (i < n) ACCUMULATE(dx[i], beta, g[i] * y[i] * (1.0f - y[i]));
}

__kernel void tanh_fwd(__global const float* x, __global float* y, const int n) {
  const int i = get_global_id(0);
  if (i < n) y[i] = tanh(x[i]);
}

// From the output: dx = g * (1 - y^2).
__kernel void tanh_bwd(__global const float* g, __global const float* y, const float beta, __global float* dx,
                       const int n) {
  const int i = get_global_id(0);
  if (i < n) ACCUMULATE(dx[i], beta, g[i] * (1.0f - y[i] * y[i]));
}
