// Optimizer steps, one work-item per parameter element.
#include "common.h"

// AdamW exactly as torch.optim.AdamW (amsgrad off):
//   p <- p * (1 - lr * wd)
//   m <- b1 * m + (1 - b1) * g ;  v <- b2 * v + (1 - b2) * g^2
//   p <- p - (lr / bc1) * m / (sqrt(v) / sqrt(bc2) + eps),   bc1 = 1 - b1^t, bc2 = 1 - b2^t
// `gscale` multiplies the gradient first (gradient clipping); it is read from a device buffer so that clipping needs
// no host synchronisation.
__kernel void adamw_step(__global float* p, __global const float* g, __global float* m, __global float* v,
                         const int n, const float lr, const float b1, const float b2, const float eps,
                         const float wd, const float bc1, const float sqrt_bc2, __global const float* gscale) {
  const int i = get_global_id(0);
  if (i >= n) return;
  const float gi = g[i] * gscale[0];
  float pi = p[i] * (1.0f - lr * wd);
  const float mi = b1 * m[i] + (1.0f - b1) * gi;
  const float vi = b2 * v[i] + (1.0f - b2) * gi * gi;
  m[i] = mi;
  v[i] = vi;
  const float denom = sqrt(vi) / sqrt_bc2 + eps;
  pi = pi - (lr / bc1) * (mi / denom);
  p[i] = pi;
}

// Gradient-norm clipping coefficient from the total squared norm: scale = min(1, max_norm / (sqrt(sq) + 1e-6)),
// as torch.nn.utils.clip_grad_norm_. Writes the norm too. One work-item.
__kernel void clip_coef(__global const float* sq, const float max_norm, __global float* scale,
                        __global float* norm) {
  if (get_global_id(0) != 0) return;
  const float total = sqrt(sq[0]);
  norm[0] = total;
  scale[0] = fmin(1.0f, max_norm / (total + 1e-6f));
}
