// Resizing with PyTorch's F.interpolate semantics.
//
// Bilinear, align_corners = False: ratio = in / out (fp32); for output index o the source coordinate is
// r = max(ratio * (o + 0.5) - 0.5, 0), i0 = floor(r), i1 = i0 + (i0 < in - 1), l1 = r - i0, l0 = 1 - l1
// (an unchanged size copies). Nearest (mode 'nearest'): i = min(floor(o * ratio), in - 1), with PyTorch's special
// cases out == in (copy) and out == 2 in (o >> 1).
// Backward kernels gather per input pixel over the outputs that read it (fixed order, no atomics).
// Row segments (cnn_common.h): forward over the N * C * Ho output rows, backward over the N * C * H input rows.
#include "common.h"
#include "cnn_common.h"

inline void bilinear_src(const float ratio, const int o, const int in, const int out, int* i0, int* i1, float* l0,
                         float* l1) {
  if (in == out) {
    *i0 = o;
    *i1 = o;
    *l0 = 1.0f;
    *l1 = 0.0f;
    return;
  }
  float r = ratio * ((float)o + 0.5f) - 0.5f;
  r = r < 0.0f ? 0.0f : r;
  const int a = (int)r;
  *i0 = a;
  *i1 = a + (a < in - 1 ? 1 : 0);
  const float l = r - (float)a;
  *l1 = l;
  *l0 = 1.0f - l;
}

// The outputs [*lo, *hi] that can read input i (a superset; bilinear_src decides).
inline void bilinear_range(const float ratio, const int i, const int in, const int out, int* lo, int* hi) {
  if (in == out) {
    *lo = i;
    *hi = i;
    return;
  }
  const int a = (int)floor(((float)i - 0.5f) / ratio - 0.5f) - 1;
  const int b = (int)ceil(((float)i + 1.5f) / ratio - 0.5f) + 1;
  *lo = (i == 0 || a < 0) ? 0 : a;
  *hi = (i == in - 1 || b > out - 1) ? out - 1 : b;
}

__kernel void bilinear_fwd(__global const float* x, const int H, const int W, const int Ho, const int Wo,
                           const float rh, const float rw, __global float* y, const int rows) {
  int b, e;
  const int q = seg_row((int)get_global_id(0), rows, Wo, &b, &e);
  if (q < 0) return;
  const int oy = q % Ho;
  const int nc = q / Ho;
  int y0, y1;
  float a0, a1;
  bilinear_src(rh, oy, H, Ho, &y0, &y1, &a0, &a1);
  __global const float* r0 = x + ((long)nc * H + y0) * W;
  __global const float* r1 = x + ((long)nc * H + y1) * W;
  for (int ox = b; ox < e; ++ox) {
    int x0, x1;
    float b0, b1;
    bilinear_src(rw, ox, W, Wo, &x0, &x1, &b0, &b1);
    y[(long)q * Wo + ox] = a0 * (b0 * r0[x0] + b1 * r0[x1]) + a1 * (b0 * r1[x0] + b1 * r1[x1]);
  }
}

// The backward is separable and runs in two gathers: along x into tmp [N * C, Ho, W], then along y into dx. Each
// work-item owns a segment of CNN_SEG inputs and accumulates them in a private array, visiting the outputs that
// read the segment once, in ascending order (so every input's sum has a fixed order, as in PyTorch's loop).
// Pass 1, over the N * C * Ho rows of tmp: tmp[q][ix] = sum over ox of wx(ox, ix) g[q][ox].
__kernel void bilinear_bwd_x(__global const float* g, const int W, const int Wo, const float rw, __global float* tmp,
                             const int rows) {
  int b, e;
  const int q = seg_row((int)get_global_id(0), rows, W, &b, &e);
  if (q < 0) return;
  float acc[CNN_SEG];
  for (int i = 0; i < CNN_SEG; ++i) acc[i] = 0.0f;
  int lo, hi, unused_lo, unused_hi;  // the outputs reading inputs b .. e - 1
  bilinear_range(rw, b, W, Wo, &lo, &unused_hi);
  bilinear_range(rw, e - 1, W, Wo, &unused_lo, &hi);
  __global const float* gp = g + (long)q * Wo;
  for (int ox = lo; ox <= hi; ++ox) {
    int x0, x1;
    float l0, l1;
    bilinear_src(rw, ox, W, Wo, &x0, &x1, &l0, &l1);
    const float v = gp[ox];
    if (x0 >= b && x0 < e) acc[x0 - b] = fma(l0, v, acc[x0 - b]);
    if (x1 >= b && x1 < e) acc[x1 - b] = fma(l1, v, acc[x1 - b]);
  }
  for (int ix = b; ix < e; ++ix) tmp[(long)q * W + ix] = acc[ix - b];
}

// Pass 2, over the N * C * H rows of dx: dx[nc][iy][ix] = beta * dx + sum over oy of wy(oy, iy) tmp[nc][oy][ix].
__kernel void bilinear_bwd_y(__global const float* tmp, const int H, const int W, const int Ho, const float rh,
                             const float beta, __global float* dx, const int rows) {
  int b, e;
  const int q = seg_row((int)get_global_id(0), rows, W, &b, &e);
  if (q < 0) return;
  const int iy = q % H;
  const int nc = q / H;
  float acc[CNN_SEG];
  for (int i = 0; i < CNN_SEG; ++i) acc[i] = 0.0f;
  int lo, hi;
  bilinear_range(rh, iy, H, Ho, &lo, &hi);
  __global const float* tp = tmp + (long)nc * Ho * W;
  for (int oy = lo; oy <= hi; ++oy) {
    int y0, y1;
    float l0, l1;
    bilinear_src(rh, oy, H, Ho, &y0, &y1, &l0, &l1);
    __global const float* row = tp + oy * W;
    if (y0 == iy)
      for (int ix = b; ix < e; ++ix) acc[ix - b] = fma(l0, row[ix], acc[ix - b]);
    if (y1 == iy)
      for (int ix = b; ix < e; ++ix) acc[ix - b] = fma(l1, row[ix], acc[ix - b]);
  }
  for (int ix = b; ix < e; ++ix) ACCUMULATE(dx[(long)q * W + ix], beta, acc[ix - b]);
}

inline int nearest_src(const float ratio, const int o, const int in, const int out) {
  if (out == in) return o;
  if (out == 2 * in) return o >> 1;
  const int s = (int)floor((float)o * ratio);
  return s < in - 1 ? s : in - 1;
}

__kernel void nearest_fwd(__global const float* x, const int H, const int W, const int Ho, const int Wo,
                          const float rh, const float rw, __global float* y, const int rows) {
  int b, e;
  const int q = seg_row((int)get_global_id(0), rows, Wo, &b, &e);
  if (q < 0) return;
  const int oy = q % Ho;
  const int nc = q / Ho;
  __global const float* src = x + ((long)nc * H + nearest_src(rh, oy, H, Ho)) * W;
  for (int ox = b; ox < e; ++ox) y[(long)q * Wo + ox] = src[nearest_src(rw, ox, W, Wo)];
}

// The outputs [*lo, *hi] that can read input i under nearest (a superset; nearest_src decides).
inline void nearest_range(const float ratio, const int i, const int in, const int out, int* lo, int* hi) {
  const int a = (int)floor((float)i / ratio) - 2;
  const int b = (int)ceil((float)(i + 1) / ratio) + 2;
  *lo = a < 0 ? 0 : a;
  *hi = (i == in - 1 || b > out - 1) ? out - 1 : b;
}

__kernel void nearest_bwd(__global const float* g, const int H, const int W, const int Ho, const int Wo,
                          const float rh, const float rw, const float beta, __global float* dx, const int rows) {
  int b, e;
  const int q = seg_row((int)get_global_id(0), rows, W, &b, &e);
  if (q < 0) return;
  const int iy = q % H;
  const int nc = q / H;
  int ylo, yhi;
  nearest_range(rh, iy, H, Ho, &ylo, &yhi);
  __global const float* gp = g + (long)nc * Ho * Wo;
  for (int ix = b; ix < e; ++ix) {
    int xlo, xhi;
    nearest_range(rw, ix, W, Wo, &xlo, &xhi);
    float acc = 0.0f;
    for (int oy = ylo; oy <= yhi; ++oy) {
      if (nearest_src(rh, oy, H, Ho) != iy) continue;
      for (int ox = xlo; ox <= xhi; ++ox) {
        if (nearest_src(rw, ox, W, Wo) == ix) acc += gp[oy * Wo + ox];
      }
    }
    ACCUMULATE(dx[(long)q * W + ix], beta, acc);
  }
}
