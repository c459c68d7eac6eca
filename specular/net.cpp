// The two-stage specularity network (specular/net.h).
#include "specular/net.h"

#include <fmt/format.h>

#include <algorithm>

#include "loss/bce.h"
#include "runtime/autograd.h"
#include "runtime/error.h"
#include "runtime/kernel_source.h"
#include "runtime/ops.h"
#include "runtime/ops_activation.h"
#include "runtime/ops_tensor.h"
#include "runtime/safetensors.h"

namespace endodepth::specular {

void SpecularNetConfig::validate() const {
  if (base_channels < 1 || max_channels < base_channels) {
    throw Error(fmt::format("specular network: need 1 <= base_channels <= max_channels, got {} and {}",
                            base_channels, max_channels));
  }
  if (depth < 2 || depth > 8)
    throw Error(fmt::format("specular network: depth must be in [2, 8], got {}", depth));
}

SpecularUNet::SpecularUNet(nets::Initializer& init, int in, int out, const SpecularNetConfig& c) {
  c.validate();
  std::vector<int> ch(static_cast<std::size_t>(c.depth));
  for (int i = 0; i < c.depth; ++i)
    ch[static_cast<std::size_t>(i)] = std::min(c.base_channels << i, c.max_channels);
  levels_.resize(static_cast<std::size_t>(c.depth));
  for (int i = 0; i < c.depth; ++i) {
    auto& L = levels_[static_cast<std::size_t>(i)];
    const bool outer = i == 0, inner = i == c.depth - 1;
    const int cin = outer ? in : ch[static_cast<std::size_t>(i - 1)];
    const int cme = ch[static_cast<std::size_t>(i)];
    const std::string d = fmt::format("down{}", i), u = fmt::format("up{}", i);
    // Down: conv 4x4 s2 p1 (bias only where no BatchNorm follows), BatchNorm except outermost / innermost.
    L.down =
        &registerModule(d + ".conv", std::make_unique<nets::Conv2d>(init, cin, cme, 4, 2, 1, outer || inner));
    if (!outer && !inner)
      L.down_bn = &registerModule(d + ".bn", std::make_unique<nets::BatchNorm2d>(init, cme));
    // Up: conv-transpose 4x4 s2 p1 from this level's features (inner: its own, else concat with the skip).
    const int uin = inner ? cme : 2 * cme;
    const int uout = outer ? out : cin;
    L.up = &registerModule(u + ".conv",
                           std::make_unique<nets::ConvTranspose2d>(init, uin, uout, 4, 2, 1, outer));
    if (!outer) L.up_bn = &registerModule(u + ".bn", std::make_unique<nets::BatchNorm2d>(init, uout));
  }
}

Tensor SpecularUNet::forward(const Tensor& x) const {
  const int D = static_cast<int>(levels_.size());
  std::vector<Tensor> enc(static_cast<std::size_t>(D));
  Tensor h = x;
  for (int i = 0; i < D; ++i) {
    const auto& L = levels_[static_cast<std::size_t>(i)];
    Tensor a = i == 0 ? h : leakyRelu(h, 0.2f);
    a = L.down->forward(a);
    if (L.down_bn != nullptr) a = L.down_bn->forward(a);
    enc[static_cast<std::size_t>(i)] = a;
    h = a;
  }
  for (int i = D - 1; i >= 0; --i) {
    const auto& L = levels_[static_cast<std::size_t>(i)];
    Tensor a = L.up->forward(relu(h));
    if (L.up_bn != nullptr) a = L.up_bn->forward(a);
    h = i > 0 ? concat({a, enc[static_cast<std::size_t>(i - 1)]}, 1) : a;
  }
  return h;
}

namespace {
std::unique_ptr<SpecularUNet> makeUNet(std::uint64_t seed, int in, int out, const SpecularNetConfig& c) {
  nets::Initializer init(seed);
  return std::make_unique<SpecularUNet>(init, in, out, c);
}
}  // namespace

SpecularNet::SpecularNet(std::uint64_t seed, const SpecularNetConfig& config)
    : detector(registerModule("detector", makeUNet(seed * 2 + 1, 3, 1, config))),
      remover(registerModule("remover", makeUNet(seed * 2 + 2, 4, 3, config))),
      config_(config) {}

SpecularNet::Output SpecularNet::forward(const Tensor& x) const {
  const int m = multiple();
  if (!x.defined() || x.ndim() != 4 || x.size(1) != 3 || x.size(2) % m != 0 || x.size(3) % m != 0 ||
      x.size(2) == 0 || x.size(3) == 0) {
    throw Error(
        fmt::format("specular network: input must be [N, 3, H, W] with H and W multiples of {}, got {}", m,
                    x.defined() ? x.shapeStr() : "undefined"));
  }
  Output o;
  o.mask = sigmoid(detector.forward(x));
  o.raw = endodepth::tanh(remover.forward(concat({x, o.mask}, 1)));
  const Tensor m3 = concat({o.mask, o.mask, o.mask}, 1);
  o.restored = add(x, mul(m3, add(o.raw, scale(x, -1.0f))));
  return o;
}

std::map<std::string, std::string> SpecularNet::metadata() const {
  return {{"model", "endodepth.specular"},
          {"base_channels", std::to_string(config_.base_channels)},
          {"max_channels", std::to_string(config_.max_channels)},
          {"depth", std::to_string(config_.depth)}};
}

std::unique_ptr<SpecularNet> loadSpecularNet(const std::filesystem::path& path) {
  if (!std::filesystem::exists(path)) {
    throw Error(fmt::format("specular weights {}: no such file", path.string()));
  }
  const SafetensorsFile f = readSafetensors(path);
  const auto it = f.metadata.find("model");
  if (it == f.metadata.end() || it->second != "endodepth.specular") {
    throw Error(fmt::format("specular weights {}: not a specularity network (metadata model = \"{}\")",
                            path.string(), it == f.metadata.end() ? "" : it->second));
  }
  SpecularNetConfig c;
  auto num = [&](const char* key, int& v) {
    const auto k = f.metadata.find(key);
    if (k == f.metadata.end()) return;
    try {
      v = std::stoi(k->second);
    } catch (const std::exception&) {
      throw Error(
          fmt::format("specular weights {}: bad metadata {} = \"{}\"", path.string(), key, k->second));
    }
  };
  num("base_channels", c.base_channels);
  num("max_channels", c.max_channels);
  num("depth", c.depth);
  auto net = std::make_unique<SpecularNet>(1, c);
  net->loadStateDict(f);
  return net;
}

SpecularLoss specularLoss(const SpecularNet::Output& out, const Tensor& gt_mask, const Tensor& clean,
                          const SpecularLossWeights& w) {
  if (!gt_mask.defined() || gt_mask.shape() != out.mask.shape()) {
    throw Error(fmt::format("specularLoss: highlight mask {} must have the mask's shape {}",
                            gt_mask.defined() ? gt_mask.shapeStr() : "undefined", out.mask.shapeStr()));
  }
  if (!clean.defined() || clean.shape() != out.restored.shape()) {
    throw Error(fmt::format("specularLoss: clean image {} must have the output's shape {}",
                            clean.defined() ? clean.shapeStr() : "undefined", out.restored.shapeStr()));
  }
  SpecularLoss l;
  Tensor weight;
  if (w.positive_weight != 1.0f) {
    NoGradGuard ng;
    // 1 + (pw - 1) t
    weight = add(Tensor::full(gt_mask.shape(), 1.0f), scale(gt_mask, w.positive_weight - 1.0f));
  }
  l.bce = binaryCrossEntropy(out.mask, gt_mask, weight);
  l.l1 = l1Loss(out.restored, clean);
  l.total = add(scale(l.bce, w.bce), scale(l.l1, w.l1));
  return l;
}

std::filesystem::path shippedSpecularWeights() {
  try {
    return findShippedModel(kShippedSpecularWeights);
  } catch (const Error& e) {
    throw Error(fmt::format(
        "{}\npass --weights / --despecular-weights FILE, or train one with despecular-train", e.what()));
  }
}

}  // namespace endodepth::specular
