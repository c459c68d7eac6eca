// The learned specularity-removal network: two stages after Fu et al. 2021 (a highlight detection network, then
// a removal network conditioned on its mask), each a pix2pix-style U-Net of 4x4 stride-2 convolutions and 4x4
// stride-2 transposed convolutions (padding 1) with skip connections, LeakyReLU(0.2) in the encoder, ReLU in the
// decoder, nets::BatchNorm2d (batch statistics, as every BatchNorm of this project).
//
//   image x [N, 3, H, W] in [-1, 1]  (RGB / 127.5 - 1; H and W multiples of 2^depth)
//   mask  m = sigmoid(detector(x))                  [N, 1, H, W], highlight probability
//   raw   r = tanh(remover(concat(x, m)))           [N, 3, H, W], highlight-free image
//   restored = x + m (r - x)                         the network's output: r inside highlights, x elsewhere
//
// The final blend keeps the pixels the detector considers clean exactly as they were (stereo matching wants
// them untouched) and lets the removal stage spend its capacity inside the highlights. Losses (specularLoss):
// BCE of m against the generator's highlight mask (positives weighted) + L1 of `restored` against the clean
// image. Training: cli/cmd_despecular_train.cpp; documentation: docs/specular.md.
#pragma once

#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "nets/layers.h"
#include "nets/module.h"

namespace endodepth::specular {

struct SpecularNetConfig {
  int base_channels = 16;  // channels after the first down-step; doubled per level up to max_channels
  int max_channels = 64;
  int depth = 5;  // down-steps per U-Net (input sides must be multiples of 2^depth)

  void validate() const;  // throws endodepth::Error
};

// One U-Net: `in` channels -> `out` channels at the same resolution, pre-activation (the caller applies sigmoid
// or tanh). Parameters: down<i>.conv.weight (+ .bias on the first level), down<i>.bn.*, up<i>.conv.*, up<i>.bn.*.
class SpecularUNet : public nets::Module {
 public:
  SpecularUNet(nets::Initializer& init, int in, int out, const SpecularNetConfig& config);
  Tensor forward(const Tensor& x) const;

 private:
  struct Level {
    nets::Conv2d* down = nullptr;
    nets::BatchNorm2d* down_bn = nullptr;  // null on the outermost and innermost levels
    nets::ConvTranspose2d* up = nullptr;
    nets::BatchNorm2d* up_bn = nullptr;  // null on the outermost level
  };
  std::vector<Level> levels_;
};

class SpecularNet : public nets::Module {
 public:
  explicit SpecularNet(std::uint64_t seed = 1, const SpecularNetConfig& config = {});

  struct Output {
    Tensor mask;      // [N, 1, H, W] in (0, 1)
    Tensor raw;       // [N, 3, H, W] in (-1, 1): the removal stage's image
    Tensor restored;  // [N, 3, H, W]: x + mask (raw - x)
  };
  // x: [N, 3, H, W] in [-1, 1], H and W multiples of multiple(). Throws naming the shape otherwise.
  Output forward(const Tensor& x) const;

  const SpecularNetConfig& config() const { return config_; }
  int multiple() const { return 1 << config_.depth; }
  // Metadata stored with the weights (the config), read back by loadSpecularNet.
  std::map<std::string, std::string> metadata() const;

  SpecularUNet& detector;
  SpecularUNet& remover;

 private:
  SpecularNetConfig config_;
};

// Builds the network described by a weight file's metadata (written by nets::saveWeights(net, path, net.metadata()))
// and loads the weights. Throws endodepth::Error naming the file when it is missing, not a specularity network,
// or its tensors do not match.
std::unique_ptr<SpecularNet> loadSpecularNet(const std::filesystem::path& path);
// The shipped network (models/specular-net.safetensors, found by findShippedModel): what `net` uses without a
// weights file. Throws endodepth::Error naming the search path when it is missing.
inline constexpr const char* kShippedSpecularWeights = "specular-net.safetensors";
std::filesystem::path shippedSpecularWeights();

struct SpecularLossWeights {
  float bce = 1.0f;              // mask BCE
  float l1 = 10.0f;              // L1 of the restored image (images in [-1, 1])
  float positive_weight = 4.0f;  // BCE weight of highlight pixels (they are a few percent of an image)
};

struct SpecularLoss {
  Tensor total, bce, l1;  // scalars []
};

// gt_mask [N, 1, H, W] in {0, 1}; clean [N, 3, H, W] in [-1, 1] (the image rendered without the specular term).
SpecularLoss specularLoss(const SpecularNet::Output& out, const Tensor& gt_mask, const Tensor& clean,
                          const SpecularLossWeights& weights = {});

}  // namespace endodepth::specular
