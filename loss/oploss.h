// The Oriented Point loss of docs/design.md, "Losses" (kernels/geometry.cl; derivation in docs/oploss.md).
//
//   L_p2p = mean over valid u of |P^(u) - P(u)|_1   (valid: GT finite and > 0)
//   L_n2n = mean over normal-valid u of (1 - <n^(u), n(u)>) + beta * S
//           (normal-valid: all 9 GT neighbours valid)
//   S     = mean over adjacent normal-valid pairs (u, u') of (1 - <n^(u), n^(u')>)
//   L_OP  = alpha1 * L_p2p + alpha2 * L_n2n
// Over a batch the means pool every image's pixels (one set of intrinsics). An empty set gives 0 and no
// gradient. The gradient flows to `pred` only (the GT is a constant), analytically, with no atomics.
#pragma once

#include "loss/geometry.h"
#include "runtime/tensor.h"

namespace endodepth {

struct OPLossOptions {
  float alpha1 = 1.0f;
  float alpha2 = 1.0f;
  float beta = 0.1f;
};

struct OPLoss {
  Tensor op, p2p, n2n;  // scalars [], differentiable w.r.t. pred (one tape node for the three)
  // [5] on the device, not differentiable: valid_pixels, valid_normals, smoothness pairs, the alignment mean
  // (first n2n term) and the smoothness mean S.
  Tensor stats;
};

// pred and gt: depth maps of the same shape ([H, W], [B, H, W] or [B, 1, H, W]), mm.
OPLoss opLoss(const Tensor& pred, const Tensor& gt, const Intrinsics& K, const OPLossOptions& options = {});

// Host copy of stats (synchronises).
struct OPLossStats {
  std::int64_t valid_pixels = 0, valid_normals = 0, pairs = 0;
  double alignment = 0, smoothness = 0;
};
OPLossStats opLossStats(const OPLoss& loss);

}  // namespace endodepth
