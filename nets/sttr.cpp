// STTR-light modules (nets/sttr.h): the official architecture of branch sttr-light, layer by layer.
#include "nets/sttr.h"

#include <fmt/format.h>

#include <cmath>

#include "runtime/error.h"
#include "runtime/ops.h"
#include "runtime/ops_activation.h"
#include "runtime/ops_attention.h"
#include "runtime/ops_layout.h"
#include "runtime/ops_pool.h"
#include "runtime/ops_regression.h"
#include "runtime/ops_resize.h"
#include "runtime/ops_scalar_affine.h"
#include "runtime/ops_sinkhorn.h"
#include "runtime/ops_stats.h"
#include "runtime/ops_tensor.h"

namespace endodepth::nets {
namespace {

constexpr int kChannels = 128;
constexpr int kHeads = 4;
constexpr int kAttnLayers = 6;
constexpr float kScale = 4.0f;  // low-res to full-res disparity scale (fixed in STTR-light)

Tensor convBnRelu(const Conv2d& c, const BatchNorm2d& b, const Tensor& x) {
  return b.forwardRelu(c.forward(x));
}

}  // namespace

// --- weight-normalised convolution -------------------------------------------------------------------------

WeightNormConv2d::WeightNormConv2d(Initializer& init, int in, int out, int kernel, int padding_)
    : padding(padding_) {
  const std::int64_t fan_in = static_cast<std::int64_t>(in) * kernel * kernel;
  std::vector<float> v = init.kaimingUniformDefault(out * fan_in, fan_in);
  std::vector<float> g(static_cast<std::size_t>(out));
  for (int o = 0; o < out; ++o) {
    double s = 0;
    for (std::int64_t k = 0; k < fan_in; ++k) s += double(v[o * fan_in + k]) * v[o * fan_in + k];
    g[o] = static_cast<float>(std::sqrt(s));
  }
  weight_g = registerParameter("weight_g", {out, 1, 1, 1}, g);
  weight_v = registerParameter("weight_v", {out, in, kernel, kernel}, v);
  bias = registerParameter("bias", {out}, init.kaimingUniformDefault(out, fan_in));
}

Tensor WeightNormConv2d::forward(const Tensor& x) const {
  return conv2d(x, weightNorm(weight_v, weight_g), bias, 1, padding);
}

Tensor WeightNormConv2d::forwardRelu(const Tensor& x) const {
  return conv2dRelu(x, weightNorm(weight_v, weight_g), bias, 1, padding);
}

// --- backbone ----------------------------------------------------------------------------------------------

BasicBlock::BasicBlock(Initializer& init, int in, int planes, int stride) {
  conv1_ = &registerModule("conv1", std::make_unique<Conv2d>(init, in, planes, 3, stride, 1, false));
  bn1_ = &registerModule("bn1", std::make_unique<BatchNorm2d>(init, planes));
  conv2_ = &registerModule("conv2", std::make_unique<Conv2d>(init, planes, planes, 3, 1, 1, false));
  bn2_ = &registerModule("bn2", std::make_unique<BatchNorm2d>(init, planes));
  if (stride != 1 || in != planes) {
    auto& ds = registerModule("downsample", std::make_unique<ModuleGroup>());
    ds_conv_ = &ds.add("0", std::make_unique<Conv2d>(init, in, planes, 1, stride, 0, false));
    ds_bn_ = &ds.add("1", std::make_unique<BatchNorm2d>(init, planes));
  }
}

Tensor BasicBlock::forward(const Tensor& x) const {
  Tensor out = convBnRelu(*conv1_, *bn1_, x);
  out = bn2_->forward(conv2_->forward(out));
  const Tensor identity = ds_conv_ ? ds_bn_->forward(ds_conv_->forward(x)) : x;
  return addRelu(out, identity);
}

SppBackbone::SppBackbone(Initializer& init) {
  auto& in = registerModule("in_conv", std::make_unique<ModuleGroup>());
  const int chans[4] = {3, 16, 16, 32};
  for (int i = 0; i < 3; ++i) {
    in_convs_.push_back(
        &in.add(std::to_string(3 * i),
                std::make_unique<Conv2d>(init, chans[i], chans[i + 1], 3, i == 0 ? 2 : 1, 1, false)));
    in_bns_.push_back(&in.add(std::to_string(3 * i + 1), std::make_unique<BatchNorm2d>(init, chans[i + 1])));
  }
  auto makeLayer = [&](const char* name, int inplanes, int planes, std::vector<BasicBlock*>& blocks) {
    auto& g = registerModule(name, std::make_unique<ModuleGroup>());
    for (int b = 0; b < 3; ++b) {
      blocks.push_back(
          &g.add(std::to_string(b),
                 std::make_unique<BasicBlock>(init, b == 0 ? inplanes : planes, planes, b == 0 ? 2 : 1)));
    }
  };
  makeLayer("resblock_1", 32, 64, res1_);
  makeLayer("resblock_2", 64, 128, res2_);
  for (int b = 0; b < 4; ++b) {
    auto& g = registerModule(fmt::format("branch{}", b + 1), std::make_unique<ModuleGroup>());
    branch_conv_.push_back(&g.add("1", std::make_unique<Conv2d>(init, 128, 32, 1, 1, 0, false)));
    branch_bn_.push_back(&g.add("2", std::make_unique<BatchNorm2d>(init, 32)));
  }
}

std::vector<Tensor> SppBackbone::forward(const Tensor& x) const {
  const std::int64_t h = x.size(2), w = x.size(3);
  Tensor y = x;
  for (int i = 0; i < 3; ++i) y = convBnRelu(*in_convs_[i], *in_bns_[i], y);
  Tensor o1 = y;
  for (const BasicBlock* b : res1_) o1 = b->forward(o1);
  Tensor o2 = o1;
  for (const BasicBlock* b : res2_) o2 = b->forward(o2);
  const std::int64_t hs = (h + 15) / 16, ws = (w + 15) / 16;
  std::vector<Tensor> spp;
  const int pools[4] = {16, 8, 4, 2};
  for (int b = 0; b < 4; ++b) {
    const Tensor s = convBnRelu(*branch_conv_[b], *branch_bn_[b], avgPool2d(o2, pools[b]));
    spp.push_back(resizeBilinear(s, hs, ws));
  }
  return {o1, o2, concat(spp, 1)};
}

// --- tokenizer ---------------------------------------------------------------------------------------------

DenseBlock::DenseBlock(Initializer& init, int in, int layers, int growth, int bn_size) {
  for (int l = 0; l < layers; ++l) {
    auto& g = registerModule(fmt::format("denselayer{}", l + 1), std::make_unique<ModuleGroup>());
    const int c = in + l * growth;
    norm1_.push_back(&g.add("norm1", std::make_unique<BatchNorm2d>(init, c)));
    conv1_.push_back(&g.add("conv1", std::make_unique<Conv2d>(init, c, bn_size * growth, 1, 1, 0, false)));
    norm2_.push_back(&g.add("norm2", std::make_unique<BatchNorm2d>(init, bn_size * growth)));
    conv2_.push_back(
        &g.add("conv2", std::make_unique<Conv2d>(init, bn_size * growth, growth, 3, 1, 1, false)));
  }
}

Tensor DenseBlock::forward(const Tensor& x) const {
  std::vector<Tensor> feats{x};
  for (std::size_t l = 0; l < norm1_.size(); ++l) {
    const Tensor in = feats.size() == 1 ? x : concat(feats, 1);
    const Tensor b = conv1_[l]->forward(norm1_[l]->forwardRelu(in));
    feats.push_back(conv2_[l]->forward(norm2_[l]->forwardRelu(b)));
  }
  return concat(feats, 1);
}

Tokenizer::Tokenizer(Initializer& init) {
  bottle_neck_ = &registerModule("bottle_neck", std::make_unique<DenseBlock>(init, 128));
  auto& up = registerModule("up", std::make_unique<ModuleGroup>());
  auto& dense = registerModule("dense_block", std::make_unique<ModuleGroup>());
  const int skip[2] = {128, 64};
  for (int i = 0; i < 2; ++i) {
    auto& t = up.add(std::to_string(i), std::make_unique<ModuleGroup>());
    up_.push_back(&t.add("convTrans", std::make_unique<ConvTranspose2d>(init, 64, 64, 3, 2, 0, true)));
    dense_.push_back(&dense.add(std::to_string(i), std::make_unique<DenseBlock>(init, 64 + skip[i])));
  }
}

Tensor Tokenizer::forward(const std::vector<Tensor>& features) const {
  if (features.size() != 3) throw Error("Tokenizer: expected 3 feature maps");
  const std::vector<Tensor> f{features[2], features[1], features[0]};  // lowest resolution first
  Tensor out = bottle_neck_->forward(f[0]);
  out = narrow(out, 1, out.size(1) - 64, 64);  // only the new features
  for (int i = 0; i < 2; ++i) {
    const Tensor& skip = f[i + 1];
    Tensor up = centerCrop2d(up_[i]->forward(out), skip.size(2), skip.size(3));
    out = dense_[i]->forward(concat({up, skip}, 1));
    const std::int64_t keep = i == 1 ? kChannels : 64;
    out = narrow(out, 1, out.size(1) - keep, keep);
  }
  return out;
}

// --- transformer -------------------------------------------------------------------------------------------

MultiheadAttentionRelativeModule::MultiheadAttentionRelativeModule(Initializer& init, int c) {
  in_proj_weight = registerParameter("in_proj_weight", {3 * c, c},
                                     init.uniform(3 * c * c, std::sqrt(6.0f / static_cast<float>(4 * c))));
  in_proj_bias = registerParameter("in_proj_bias", {3 * c}, init.constant(3 * c, 0.0f));
  out_proj = &registerModule("out_proj", std::make_unique<Linear>(init, c, c));
  out_proj->bias.copyFromHost(init.constant(c, 0.0f));
}

RelAttentionWeights MultiheadAttentionRelativeModule::weights() const {
  return {in_proj_weight, in_proj_bias, out_proj->weight, out_proj->bias};
}

Transformer::Transformer(Initializer& init, int channels, int heads, int layers)
    : heads_(heads), layers_(layers) {
  auto& sg = registerModule("self_attn_layers", std::make_unique<ModuleGroup>());
  for (int l = 0; l < layers; ++l) {
    auto& g = sg.add(std::to_string(l), std::make_unique<ModuleGroup>());
    self_attn_.push_back(
        &g.add("self_attn", std::make_unique<MultiheadAttentionRelativeModule>(init, channels)));
    self_norm1_.push_back(&g.add("norm1", std::make_unique<LayerNorm>(init, channels)));
  }
  auto& cg = registerModule("cross_attn_layers", std::make_unique<ModuleGroup>());
  for (int l = 0; l < layers; ++l) {
    auto& g = cg.add(std::to_string(l), std::make_unique<ModuleGroup>());
    cross_attn_.push_back(
        &g.add("cross_attn", std::make_unique<MultiheadAttentionRelativeModule>(init, channels)));
    cross_norm1_.push_back(&g.add("norm1", std::make_unique<LayerNorm>(init, channels)));
    cross_norm2_.push_back(&g.add("norm2", std::make_unique<LayerNorm>(init, channels)));
  }
  // Unused in the forward pass (as in the official code) but part of its state_dict.
  registerModule("norm", std::make_unique<LayerNorm>(init, channels));
}

Tensor Transformer::forward(const Tensor& left, const Tensor& right, const Tensor& pos) const {
  if (left.shape() != right.shape() || left.ndim() != 3) {
    throw Error(fmt::format("Transformer: left {} and right {} must be equal [B, W, C]", left.shapeStr(),
                            right.shapeStr()));
  }
  const std::int64_t B = left.size(0);
  Tensor feat = concat({left, right}, 0);
  Tensor raw;
  for (int l = 0; l < layers_; ++l) {
    // self-attention, weights shared by both views
    const Tensor f2 = self_norm1_[l]->forward(feat);
    feat = add(
        feat,
        multiheadAttentionRelative(f2, f2, pos, self_attn_[l]->weights(), {heads_, false, false, false}).out);
    // cross-attention: right from left (flipped encoding), then left from the normalised updated right
    const bool last = l == layers_ - 1;
    Tensor fl = narrow(feat, 0, 0, B), fr = narrow(feat, 0, B, B);
    const Tensor nl = cross_norm1_[l]->forward(fl);
    const Tensor nr = cross_norm1_[l]->forward(fr);
    const RelAttentionWeights w = cross_attn_[l]->weights();
    fr = add(fr, multiheadAttentionRelative(nr, nl, pos, w, {heads_, true, false, false}).out);
    const Tensor nr2 = cross_norm2_[l]->forward(fr);
    const RelAttentionResult res = multiheadAttentionRelative(nl, nr2, pos, w, {heads_, false, last, last});
    if (last) {
      raw = res.raw;  // the updated features of the last layer are not used further
    } else {
      fl = add(fl, res.out);
      feat = concat({fl, fr}, 0);
    }
  }
  return raw;
}

// --- regression head and context adjustment layer ----------------------------------------------------------

ContextAdjustmentLayer::ContextAdjustmentLayer(Initializer& init, int blocks, int features, int expansion)
    : blocks_(blocks) {
  in_conv_ = &registerModule("in_conv", std::make_unique<Conv2d>(init, 4, features, 3, 1, 1, true));
  auto& layers = registerModule("layers", std::make_unique<ModuleGroup>());
  for (int b = 0; b < blocks; ++b) {
    auto& blk = layers.add(std::to_string(b), std::make_unique<ModuleGroup>());
    auto& m = blk.add("module", std::make_unique<ModuleGroup>());
    res_a_.push_back(
        &m.add("0", std::make_unique<WeightNormConv2d>(init, features + 1, features * expansion, 3, 1)));
    res_b_.push_back(
        &m.add("2", std::make_unique<WeightNormConv2d>(init, features * expansion, features, 3, 1)));
  }
  out_conv_ = &registerModule("out_conv", std::make_unique<Conv2d>(init, features, 1, 3, 1, 1, true));
  auto& occ = registerModule("occ_head", std::make_unique<ModuleGroup>());
  occ_wn_.push_back(&occ.add("0", std::make_unique<WeightNormConv2d>(init, 4, features, 3, 1)));
  occ_wn_.push_back(&occ.add("1", std::make_unique<WeightNormConv2d>(init, features, features, 3, 1)));
  occ_wn_.push_back(&occ.add("3", std::make_unique<WeightNormConv2d>(init, features, features, 3, 1)));
  occ_wn_.push_back(&occ.add("4", std::make_unique<WeightNormConv2d>(init, features, features, 3, 1)));
  occ_out_ = &occ.add("6", std::make_unique<Conv2d>(init, features, 1, 3, 1, 1, true));
}

std::pair<Tensor, Tensor> ContextAdjustmentLayer::forward(const Tensor& disp_norm, const Tensor& occ_norm,
                                                          const Tensor& img) const {
  Tensor feat = in_conv_->forward(concat({disp_norm, img}, 1));
  for (int b = 0; b < blocks_; ++b) {
    feat = add(feat, res_b_[b]->forward(res_a_[b]->forwardRelu(concat({disp_norm, feat}, 1))));
  }
  const Tensor disp = add(disp_norm, out_conv_->forward(feat));
  Tensor o = occ_wn_[1]->forwardRelu(occ_wn_[0]->forward(concat({occ_norm, img}, 1)));
  o = occ_wn_[3]->forwardRelu(occ_wn_[2]->forward(o));
  const Tensor occ = sigmoid(occ_out_->forward(o));
  return {disp, occ};
}

RegressionHead::RegressionHead(Initializer& init) {
  phi = registerParameter("phi", {}, {0.0f});
  cal = &registerModule("cal", std::make_unique<ContextAdjustmentLayer>(init));
}

SttrOutput RegressionHead::forward(const Tensor& raw, const Tensor& occ_mask_low, const Tensor& left) const {
  const std::int64_t N = raw.size(0), h = raw.size(1), w = raw.size(2);
  const std::int64_t H = left.size(2), W = left.size(3);
  SttrOutput out;
  out.attn_ot = optimalTransport(raw, phi, 10);
  const DisparityRegression reg = disparityRegression(out.attn_ot, occ_mask_low, kScale, true);
  out.disp_low = reg.disparity;
  out.occ_low = reg.occlusion;
  const Tensor d_up = resizeNearest(reshape(reg.disparity, {N, 1, h, w}), H, W);
  const Tensor o_up = resizeNearest(reshape(reg.occlusion, {N, 1, h, w}), H, W);
  // normalise by the tensor-wide statistics (std + 1e-6), occlusion to [-1, 1]
  const Tensor m = mean(d_up);
  const Tensor s = add(stddev(d_up), Tensor::full({}, 1e-6f));
  const Tensor dn = scalarNormalize(d_up, m, s);
  const Tensor on = add(scale(o_up, 2.0f), Tensor::full(o_up.shape(), -1.0f));
  const auto [d_adj, occ] = cal->forward(dn, on, left);
  out.disp = reshape(scalarDenormalize(d_adj, m, s), {N, H, W});
  out.occ = reshape(occ, {N, H, W});
  return out;
}

// --- the model ---------------------------------------------------------------------------------------------

SttrLight::SttrLight(Initializer& init) {
  backbone = &registerModule("backbone", std::make_unique<SppBackbone>(init));
  tokenizer = &registerModule("tokenizer", std::make_unique<Tokenizer>(init));
  transformer =
      &registerModule("transformer", std::make_unique<Transformer>(init, kChannels, kHeads, kAttnLayers));
  regression_head = &registerModule("regression_head", std::make_unique<RegressionHead>(init));
}

void checkSttrInputSize(int left_h, int left_w, int right_h, int right_w) {
  if (left_h != right_h || left_w != right_w) {
    throw Error(
        fmt::format("STTR-light: the left ({}x{}) and right ({}x{}) images differ in size (width x height)",
                    left_w, left_h, right_w, right_h));
  }
  if (left_h < kSttrMinSize || left_w < kSttrMinSize) {
    throw Error(
        fmt::format("STTR-light: the images are {}x{} (width x height); at least {}x{} is needed (the "
                    "pyramid pooling averages 16 x 16 cells of the 1/8 feature map)",
                    left_w, left_h, kSttrMinSize, kSttrMinSize));
  }
}

SttrOutput SttrLight::forward(const Tensor& left, const Tensor& right, const Tensor& occ_mask,
                              const StageHook& on_stage) const {
  if (left.ndim() != 4 || left.size(1) != 3 || right.shape() != left.shape()) {
    throw Error(fmt::format("STTR-light: left {} and right {} must be equal [N, 3, H, W]", left.shapeStr(),
                            right.shapeStr()));
  }
  checkSttrInputSize(static_cast<int>(left.size(2)), static_cast<int>(left.size(3)),
                     static_cast<int>(right.size(2)), static_cast<int>(right.size(3)));
  const std::int64_t N = left.size(0), H = left.size(2), W = left.size(3);
  const std::int64_t h = (H + 3) / 4, w = (W + 3) / 4;
  Tensor occ_low;
  if (occ_mask.defined()) {
    if (occ_mask.shape() != Shape{N, H, W}) {
      throw Error(fmt::format("STTR-light: occlusion mask {} must be [N, H, W] = {}", occ_mask.shapeStr(),
                              shapeString({N, H, W})));
    }
    // x.occ_mask[:, ::4, ::4] (input data: subsampled on the host)
    const std::vector<float> full = occ_mask.toHost();
    std::vector<float> low(static_cast<std::size_t>(N * h * w));
    for (std::int64_t n = 0; n < N; ++n)
      for (std::int64_t y = 0; y < h; ++y)
        for (std::int64_t x = 0; x < w; ++x) low[(n * h + y) * w + x] = full[(n * H + 4 * y) * W + 4 * x];
    occ_low = Tensor::fromHost(low, {N, h, w});
  } else if (training()) {
    occ_low = Tensor::zeros({N, h, w});
  }
  const auto stage = [&](const char* name) {
    if (on_stage) on_stage(name);
  };
  std::vector<Tensor> feats = backbone->forward(concat({left, right}, 0));
  stage("backbone");
  Tensor tokens = tokenizer->forward(feats);  // [2N, C, h, w]
  feats.clear();
  if (tokens.size(2) != h || tokens.size(3) != w) {
    throw Error(
        fmt::format("STTR-light: internal: tokens {} for an image of {}x{}", tokens.shapeStr(), W, H));
  }
  stage("tokenizer");
  Tensor seq = reshape(permute(tokens, {0, 2, 3, 1}), {2 * N * h, w, kChannels});
  tokens = Tensor();
  Tensor raw = transformer->forward(narrow(seq, 0, 0, N * h), narrow(seq, 0, N * h, N * h),
                                    relativePositionEncoding(static_cast<int>(w), kChannels, 10000.0f));
  seq = Tensor();
  stage("transformer");
  SttrOutput out = regression_head->forward(reshape(raw, {N, h, w, w}), occ_low, left);
  raw = Tensor();
  stage("regression_head");
  return out;
}

std::vector<std::string> SttrLight::batchNormNames() const {
  // Every 1-D `.weight` outside the transformer is a BatchNorm2d's (the transformer's are LayerNorms; convs
  // have 4-D weights).
  std::vector<std::string> out;
  for (const auto& [name, t] : namedParameters()) {
    const std::string suffix = ".weight";
    if (t.ndim() == 1 && name.rfind("transformer.", 0) != 0 && name.size() > suffix.size() &&
        name.compare(name.size() - suffix.size(), suffix.size(), suffix) == 0) {
      out.push_back(name.substr(0, name.size() - suffix.size()));
    }
  }
  return out;
}

}  // namespace endodepth::nets
