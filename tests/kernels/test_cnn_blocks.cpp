// The CNN ops chained as STTR-light and the U-Net use them, against PyTorch (gen_cnn.py, float64): autograd
// through conv / BN / ReLU / avg-pool / bilinear / concat / conv-transpose / centre crop / sigmoid, and
// through conv k4 s2 / LeakyReLU / conv-transpose k4 s2 / tanh / weight-normalised conv. Every parameter's
// gradient is checked. Tolerance: 1e-4 relative + 1e-5 of the largest magnitude (a few fp32 layers deep).
#include <gtest/gtest.h>

#include "runtime/ops.h"
#include "runtime/ops_activation.h"
#include "runtime/ops_conv.h"
#include "runtime/ops_norm.h"
#include "runtime/ops_pool.h"
#include "runtime/ops_resize.h"
#include "runtime/ops_tensor.h"
#include "tests/kernels/cnn_fixture.h"

namespace endodepth {
namespace {

TEST(CnnBlocks, BackboneSppTokenizerStepMatchesPyTorch) {
  testing::checkAgainstPyTorch(
      "block_backbone", {"x", "w1", "bn1w", "bn1b", "w2", "bn2w", "bn2b", "w3", "b3"},
      [](const std::vector<Tensor>& t) {
        const Tensor y1 = relu(batchNorm2d(conv2d(t[0], t[1], {}, 2, 1), t[2], t[3]));
        const Tensor br = relu(batchNorm2d(conv2d(avgPool2d(y1, 4), t[4]), t[5], t[6]));
        const Tensor up = resizeBilinear(br, y1.size(2), y1.size(3));
        const Tensor tr = convTranspose2d(concat({y1, up}, 1), t[7], t[8], 2, 0);
        return sigmoid(centerCrop2d(tr, 2 * y1.size(2), 2 * y1.size(3)));
      },
      1e-4, 1e-5);
}

TEST(CnnBlocks, UnetStepAndWeightNormConvMatchPyTorch) {
  testing::checkAgainstPyTorch(
      "block_unet", {"x", "w1", "bnw", "bnb", "w2", "b2", "v", "gain", "b3"},
      [](const std::vector<Tensor>& t) {
        const Tensor d = leakyRelu(batchNorm2d(conv2d(t[0], t[1], {}, 2, 1), t[2], t[3]), 0.2f);
        const Tensor u = endodepth::tanh(convTranspose2d(d, t[4], t[5], 2, 1));
        return relu(conv2d(concat({u, t[0]}, 1), weightNorm(t[6], t[7]), t[8], 1, 1));
      },
      1e-4, 1e-5);
}

}  // namespace
}  // namespace endodepth
