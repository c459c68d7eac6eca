// Data movement: windows of a 4-D tensor [N, C, H, W] (concat, channel slice / narrow, spatial crop).
// A window is the sub-tensor [N, c, h, w] at offsets (c0, y0, x0) of the big tensor; narrow along any axis maps
// onto it as [outer, axis, 1, inner]. Row segments (cnn_common.h): 1-D launches, local 64.
#include "common.h"
#include "cnn_common.h"

// small = beta * small + big[window]   (slice / crop forward with beta 0; the backward of concat).
// Over the N * c * h rows of the window.
__kernel void window_get(__global const float* big, const int C, const int H, const int W, const int c0,
                         const int y0, const int x0, const int c, const int h, const int w, const float beta,
                         __global float* small, const int rows) {
  int b, e;
  const int q = seg_row((int)get_global_id(0), rows, w, &b, &e);
  if (q < 0) return;
  const int iy = q % h;
  const int ic = (q / h) % c;
  const int n = q / (h * c);
  __global const float* src = big + (((long)n * C + c0 + ic) * H + y0 + iy) * W + x0;
  __global float* dst = small + (long)q * w;
  for (int i = b; i < e; ++i) ACCUMULATE(dst[i], beta, src[i]);
}

// big[window] = small   (concat forward: each operand fills its window). Over the N * c * h rows of the window.
__kernel void window_put(__global const float* small, const int C, const int H, const int W, const int c0,
                         const int y0, const int x0, const int c, const int h, const int w, __global float* big,
                         const int rows) {
  int b, e;
  const int q = seg_row((int)get_global_id(0), rows, w, &b, &e);
  if (q < 0) return;
  const int iy = q % h;
  const int ic = (q / h) % c;
  const int n = q / (h * c);
  __global float* dst = big + (((long)n * C + c0 + ic) * H + y0 + iy) * W + x0;
  __global const float* src = small + (long)q * w;
  for (int i = b; i < e; ++i) dst[i] = src[i];
}

// dbig = beta * dbig + (small inside the window, 0 outside)   (slice / crop backward). Over the N * C * H rows of
// the big tensor.
__kernel void window_scatter_bwd(__global const float* small, const int C, const int H, const int W, const int c0,
                                 const int y0, const int x0, const int c, const int h, const int w,
                                 const float beta, __global float* dbig, const int rows) {
  int b, e;
  const int q = seg_row((int)get_global_id(0), rows, W, &b, &e);
  if (q < 0) return;
  const int by = q % H - y0;
  const int bc = (q / H) % C - c0;
  const int n = q / (H * C);
  __global float* dst = dbig + (long)q * W;
  const bool row_in = by >= 0 && by < h && bc >= 0 && bc < c;
  __global const float* src = small + (((long)n * c + (row_in ? bc : 0)) * h + (row_in ? by : 0)) * w;
  for (int i = b; i < e; ++i) {
    const float v = (row_in && i >= x0 && i < x0 + w) ? src[i - x0] : 0.0f;
    ACCUMULATE(dst[i], beta, v);
  }
}
