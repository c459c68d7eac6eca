// Average pooling with kernel = stride = k, no padding, floor mode (PyTorch AvgPool2d(k, k)):
// Ho = H / k, Wo = W / k; rows and columns beyond Ho * k / Wo * k are dropped (their gradient is 0).
// Row segments (cnn_common.h): 1-D launches, local 64.
#include "common.h"
#include "cnn_common.h"

// Over the N * C * Ho output rows.
__kernel void avgpool_fwd(__global const float* x, const int H, const int W, const int k, const int Ho,
                          const int Wo, __global float* y, const int rows) {
  int b, e;
  const int q = seg_row((int)get_global_id(0), rows, Wo, &b, &e);
  if (q < 0) return;
  const int oy = q % Ho;
  const int nc = q / Ho;
  __global const float* xp = x + ((long)nc * H + oy * k) * W;
  const float div = (float)(k * k);
  for (int ox = b; ox < e; ++ox) {
    float acc = 0.0f;
    for (int a = 0; a < k; ++a)
      for (int c = 0; c < k; ++c) acc += xp[a * W + ox * k + c];
    y[(long)q * Wo + ox] = acc / div;
  }
}

// dx = beta * dx + g[oy][ox] / k^2 inside the pooled area, 0 outside. Over the N * C * H input rows.
__kernel void avgpool_bwd(__global const float* g, const int H, const int W, const int k, const int Ho,
                          const int Wo, const float beta, __global float* dx, const int rows) {
  int b, e;
  const int q = seg_row((int)get_global_id(0), rows, W, &b, &e);
  if (q < 0) return;
  const int iy = q % H;
  const int nc = q / H;
  const int oy = iy / k;
  __global const float* gp = g + ((long)nc * Ho + oy) * Wo;
  const float div = (float)(k * k);
  for (int ix = b; ix < e; ++ix) {
    const int ox = ix / k;
    const float v = (oy < Ho && ox < Wo) ? gp[ox] / div : 0.0f;
    ACCUMULATE(dx[(long)q * W + ix], beta, v);
  }
}
