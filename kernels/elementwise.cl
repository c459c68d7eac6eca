// Element-wise ops over contiguous fp32 buffers of n elements, forward and backward side by side.
// Launched 1-D with a fixed local size (64); every kernel guards i < n.
#include "common.h"

__kernel void fill(__global float* y, const int n, const float value) {
  const int i = get_global_id(0);
  if (i < n) y[i] = value;
}

// y = alpha * x + beta * y   (beta == 0: y is overwritten). Also the backward of add and scale.
__kernel void axpby(const float alpha, __global const float* x, const float beta, __global float* y, const int n) {
  const int i = get_global_id(0);
  if (i < n) ACCUMULATE(y[i], beta, alpha * x[i]);
}

__kernel void add_fwd(__global const float* a, __global const float* b, __global float* y, const int n) {
  const int i = get_global_id(0);
  if (i < n) y[i] = a[i] + b[i];
}

// y = relu(a + b) (a residual block's end); the backward is relu_bwd into both inputs.
__kernel void add_relu_fwd(__global const float* a, __global const float* b, __global float* y, const int n) {
  const int i = get_global_id(0);
  if (i < n) y[i] = fmax(a[i] + b[i], 0.0f);
}

__kernel void mul_fwd(__global const float* a, __global const float* b, __global float* y, const int n) {
  const int i = get_global_id(0);
  if (i < n) y[i] = a[i] * b[i];
}

// da = beta * da + g * b   (the gradient of a*b with respect to a; swap a and b for the other operand)
__kernel void mul_bwd(__global const float* g, __global const float* b, const float beta, __global float* da,
                      const int n) {
  const int i = get_global_id(0);
  if (i < n) ACCUMULATE(da[i], beta, g[i] * b[i]);
}

__kernel void scale_fwd(__global const float* x, const float s, __global float* y, const int n) {
  const int i = get_global_id(0);
  if (i < n) y[i] = s * x[i];
}

__kernel void relu_fwd(__global const float* x, __global float* y, const int n) {
  const int i = get_global_id(0);
  if (i < n) y[i] = fmax(x[i], 0.0f);
}

// dx = beta * dx + g * (y > 0)   (PyTorch's convention: the gradient at exactly 0 is 0). y is relu's output
// (the input gives the same mask: fmax(x, 0) > 0 exactly where x > 0).
__kernel void relu_bwd(__global const float* g, __global const float* y, const float beta, __global float* dx,
                       const int n) {
  const int i = get_global_id(0);
  if (i < n) ACCUMULATE(dx[i], beta, y[i] > 0.0f ? g[i] : 0.0f);
}
