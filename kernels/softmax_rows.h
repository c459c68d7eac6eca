// Row-wise softmax helpers shared by softmax.cl and attention.cl.
#ifndef ENDODEPTH_SOFTMAX_ROWS_H
#define ENDODEPTH_SOFTMAX_ROWS_H

// y = softmax(x + mask) over one row of n (mask may be 0 = none). A row that is entirely -inf gives zeros
// (PyTorch would give NaN; such rows never occur in STTR, whose mask keeps j <= i).
inline void softmax_row(__global const float* x, __global const float* mask, __global float* y, const int n) {
  float m = -INFINITY;
  for (int j = 0; j < n; ++j) m = fmax(m, mask ? x[j] + mask[j] : x[j]);
  if (m == -INFINITY) {
    for (int j = 0; j < n; ++j) y[j] = 0.0f;
    return;
  }
  float s = 0.0f;
  for (int j = 0; j < n; ++j) {
    const float e = exp((mask ? x[j] + mask[j] : x[j]) - m);
    y[j] = e;
    s += e;
  }
  for (int j = 0; j < n; ++j) y[j] = y[j] / s;
}

// sum_j y[j] * g[j]
inline float row_dot(__global const float* y, __global const float* g, const int n) {
  float d = 0.0f;
  for (int j = 0; j < n; ++j) d = fma(y[j], g[j], d);
  return d;
}

#endif
