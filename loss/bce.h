// Losses of the specularity networks (kernels/bce.cl): binary cross-entropy on probabilities for the highlight
// mask and the L1 distance for the restored image. Recorded on the tape.
#pragma once

#include "runtime/tensor.h"

namespace endodepth {

// Element-wise binary cross-entropy of probabilities `p` against targets `t` (same shape, any rank), as
// F.binary_cross_entropy(p, t, weight, reduction='none'): -w (t log p + (1 - t) log(1 - p)) with each log
// clamped at -100 (so p = 0 or 1 give finite values). `weight` is optional (undefined = 1), same shape.
// Differentiable with respect to p only (the backward is PyTorch's: g w (p - t) / max(p (1 - p), 1e-12));
// t and weight are constants.
Tensor binaryCrossEntropyElementwise(const Tensor& p, const Tensor& t, const Tensor& weight = Tensor());
// Mean of the above: F.binary_cross_entropy(p, t, weight) with reduction='mean'. A scalar [].
Tensor binaryCrossEntropy(const Tensor& p, const Tensor& t, const Tensor& weight = Tensor());

// |a - b| element-wise (same shape); gradient sign(a - b) (0 where equal, as torch.abs) to a and its negative
// to b.
Tensor absDiff(const Tensor& a, const Tensor& b);
// F.l1_loss(a, b) (reduction='mean'): mean of |a - b|. A scalar [].
Tensor l1Loss(const Tensor& a, const Tensor& b);

}  // namespace endodepth
