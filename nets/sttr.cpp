// STTR-light modules (nets/sttr.h): the official architecture of branch sttr-light, layer by layer.
#include "nets/sttr.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <tuple>

#include "runtime/autograd.h"
#include "runtime/context.h"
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

SttrOutput RegressionHead::lowRes(const Tensor& raw, const Tensor& occ_mask_low) const {
  SttrOutput out;
  out.attn_ot = optimalTransport(raw, phi, 10);
  const DisparityRegression reg = disparityRegression(out.attn_ot, occ_mask_low, kScale, true);
  out.disp_low = reg.disparity;
  out.occ_low = reg.occlusion;
  return out;
}

std::pair<Tensor, Tensor> RegressionHead::fullRes(const Tensor& disp_low, const Tensor& occ_low,
                                                  const Tensor& left, std::int64_t tile_rows) const {
  const std::int64_t N = disp_low.size(0), h = disp_low.size(1), w = disp_low.size(2);
  const std::int64_t H = left.size(2), W = left.size(3);
  const Tensor d_up = resizeNearest(reshape(disp_low, {N, 1, h, w}), H, W);
  const Tensor o_up = resizeNearest(reshape(occ_low, {N, 1, h, w}), H, W);
  // normalise by the tensor-wide statistics (std + 1e-6), occlusion to [-1, 1]
  const Tensor m = mean(d_up);
  const Tensor s = add(stddev(d_up), Tensor::full({}, 1e-6f));
  const Tensor dn = scalarNormalize(d_up, m, s);
  const Tensor on = add(scale(o_up, 2.0f), Tensor::full(o_up.shape(), -1.0f));
  if (tile_rows <= 0 || tile_rows >= H) {
    const auto [d_adj, occ] = cal->forward(dn, on, left);
    return {reshape(scalarDenormalize(d_adj, m, s), {N, H, W}), reshape(occ, {N, H, W})};
  }
  // Tiles of rows [y0, y1) computed on [ya, yb) = the tile plus kSttrCalHalo rows each side (clipped at the
  // image): the zero padding at ya and yb reaches one row further per convolution, 18 rows at most.
  std::vector<Tensor> disp_n, occ_n;
  for (std::int64_t n = 0; n < N; ++n) {
    const auto one = [&](const Tensor& t) { return N == 1 ? t : narrow(t, 0, n, 1); };
    const Tensor dn1 = one(dn), on1 = one(on), img1 = one(left);
    std::vector<Tensor> disp_t, occ_t;
    for (std::int64_t y0 = 0; y0 < H; y0 += tile_rows) {
      const std::int64_t y1 = std::min(H, y0 + tile_rows);
      const std::int64_t ya = std::max<std::int64_t>(0, y0 - kSttrCalHalo);
      const std::int64_t yb = std::min(H, y1 + kSttrCalHalo);
      const auto rows = [&](const Tensor& t) { return narrow(t, 2, ya, yb - ya); };
      const auto [d_adj, occ] = cal->forward(rows(dn1), rows(on1), rows(img1));
      disp_t.push_back(scalarDenormalize(narrow(d_adj, 2, y0 - ya, y1 - y0), m, s));
      occ_t.push_back(narrow(occ, 2, y0 - ya, y1 - y0));
    }
    disp_n.push_back(concat(disp_t, 2));
    occ_n.push_back(concat(occ_t, 2));
  }
  const auto all = [&](const std::vector<Tensor>& ts) {
    return reshape(ts.size() == 1 ? ts[0] : concat(ts, 0), {N, H, W});
  };
  return {all(disp_n), all(occ_n)};
}

SttrOutput RegressionHead::forward(const Tensor& raw, const Tensor& occ_mask_low, const Tensor& left) const {
  SttrOutput out = lowRes(raw, occ_mask_low);
  std::tie(out.disp, out.occ) = fullRes(out.disp_low, out.occ_low, left);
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

namespace {

void checkSttrInputs(const Tensor& left, const Tensor& right) {
  if (left.ndim() != 4 || left.size(1) != 3 || right.shape() != left.shape()) {
    throw Error(fmt::format("STTR-light: left {} and right {} must be equal [N, 3, H, W]", left.shapeStr(),
                            right.shapeStr()));
  }
  checkSttrInputSize(static_cast<int>(left.size(2)), static_cast<int>(left.size(3)),
                     static_cast<int>(right.size(2)), static_cast<int>(right.size(3)));
}

// [N, C, h, w] tokens -> [N h, w, C] epipolar rows.
Tensor tokenRows(const Tensor& tokens) {
  return reshape(permute(tokens, {0, 2, 3, 1}), {tokens.size(0) * tokens.size(2), tokens.size(3), kChannels});
}

// Sets the pool's cache limit for a scope and restores the previous one.
class CacheLimitScope {
 public:
  CacheLimitScope(BufferPool& pool, std::size_t limit) : pool_(pool), previous_(pool.cacheLimit()) {
    if (limit > 0) pool_.setCacheLimit(std::min(limit, previous_));
  }
  ~CacheLimitScope() { pool_.setCacheLimit(previous_); }
  CacheLimitScope(const CacheLimitScope&) = delete;
  CacheLimitScope& operator=(const CacheLimitScope&) = delete;

 private:
  BufferPool& pool_;
  std::size_t previous_;
};

// Units of `per_unit` bytes that fit in half of what the budget leaves above the bytes in use now plus `extra`,
// within [lo, hi]. The other half keeps the other stages' buffers in the pool's cache: under the cap a chunk
// sized to all of it would evict them, and every frame would allocate its buffers anew (at 1280 x 1024 on PoCL,
// 40 s a frame against 37 s).
std::int64_t unitsInBudget(std::size_t budget, std::size_t per_unit, std::int64_t lo, std::int64_t hi,
                           std::size_t extra = 0) {
  const std::size_t in_use = Context::global().pool()->stats().bytes_in_use + extra;
  const std::size_t left = budget > in_use ? (budget - in_use) / 2 : 0;
  return std::clamp(static_cast<std::int64_t>(left / per_unit), lo, hi);
}

}  // namespace

std::size_t sttrTransformerBytesPerRow(std::int64_t w) {
  // Self-attention runs on both views' rows: 2 x 3 score maps of [heads, w, w]; the features in flight (the
  // rows, their norms, QKV, the outputs) are about 16 x [w, C] per row; optimal transport holds raw [w, w] and
  // its [w + 1, w + 1] result, below the self-attention's 24 w^2.
  const std::size_t floats = std::size_t{2 * 3 * kHeads} * w * w + std::size_t{16} * w * kChannels;
  return floats * sizeof(float) * 5 / 4;
}

std::size_t sttrCalBytesPerRow(std::int64_t W) {
  // A residual block: feat 16, its concatenation with the disparity 17 and that padded 17, the expansion 64 and
  // its padded copy 64, the block's output 16 and the sum 16, plus the normalised disparity, occlusion and image
  // 5: 215 channels, the padded rows up to 24 columns wider.
  return std::size_t{215} * static_cast<std::size_t>(W + 24) * sizeof(float) * 5 / 4;
}

SttrOutput SttrLight::infer(const Tensor& left, const Tensor& right, const SttrInferOptions& options,
                            SttrInferStats* stats, const StageHook& on_stage) const {
  if (training()) throw Error("STTR-light: infer() needs eval() mode (the official inference rule)");
  checkSttrInputs(left, right);
  if (options.chunk_rows < 0 || options.tile_rows < 0) {
    throw Error(fmt::format("STTR-light: chunk rows {} / tile rows {} must be >= 0", options.chunk_rows,
                            options.tile_rows));
  }
  NoGradGuard no_grad;
  CacheLimitScope cap(*Context::global().pool(), options.memory_budget);
  const auto stage = [&](const char* name) {
    if (on_stage) on_stage(name);
  };
  const std::int64_t N = left.size(0), H = left.size(2), W = left.size(3);
  const std::int64_t h = (H + 3) / 4, w = (W + 3) / 4, rows = N * h;
  // Both views at once: STTR-light's BatchNorms normalise with the statistics of both (nets/layers.h).
  Tensor tokens = tokenizer->forward(backbone->forward(concat({left, right}, 0)));  // [2N, C, h, w]
  if (tokens.size(2) != h || tokens.size(3) != w) {
    throw Error(
        fmt::format("STTR-light: internal: tokens {} for an image of {}x{}", tokens.shapeStr(), W, H));
  }
  Tensor seq = tokenRows(tokens);
  tokens = Tensor();
  Tensor seq_l = narrow(seq, 0, 0, rows), seq_r = narrow(seq, 0, rows, rows);
  seq = Tensor();
  stage("features");

  const std::size_t budget = options.memory_budget;
  const std::int64_t R = options.chunk_rows > 0 ? std::min<std::int64_t>(options.chunk_rows, rows)
                         : budget == 0          ? rows
                                       : unitsInBudget(budget, sttrTransformerBytesPerRow(w), 1, rows);
  const Tensor pos = relativePositionEncoding(static_cast<int>(w), kChannels, 10000.0f);
  std::vector<Tensor> disp_c, occ_c;
  for (std::int64_t r0 = 0; r0 < rows; r0 += R) {
    const std::int64_t len = std::min(R, rows - r0);
    const bool whole = len == rows;
    Tensor raw = transformer->forward(whole ? seq_l : narrow(seq_l, 0, r0, len),
                                      whole ? seq_r : narrow(seq_r, 0, r0, len), pos);
    const SttrOutput low = regression_head->lowRes(reshape(raw, {1, len, w, w}), Tensor());
    disp_c.push_back(low.disp_low);
    occ_c.push_back(low.occ_low);
  }
  seq_l = seq_r = Tensor();
  const auto lowMap = [&](const std::vector<Tensor>& c) {
    return reshape(c.size() == 1 ? c[0] : concat(c, 1), {N, h, w});
  };
  SttrOutput out;
  out.disp_low = lowMap(disp_c);
  out.occ_low = lowMap(occ_c);
  disp_c.clear();
  occ_c.clear();
  stage("transformer");

  // The whole-image maps next to the tiles: the upsampled disparity and occlusion, both normalised, and the
  // output tiles with their concatenation: 8 [N, H, W] maps.
  const std::size_t maps = std::size_t{8} * N * H * W * sizeof(float) * 5 / 4;
  const std::int64_t T = options.tile_rows > 0 ? std::min<std::int64_t>(options.tile_rows, H)
                         : budget == 0         ? H
                                       : std::max<std::int64_t>(unitsInBudget(budget, sttrCalBytesPerRow(W),
                                                                              0, H + 2 * kSttrCalHalo, maps) -
                                                                    2 * kSttrCalHalo,
                                                                std::min<std::int64_t>(H, 2 * kSttrCalHalo));
  std::tie(out.disp, out.occ) = regression_head->fullRes(out.disp_low, out.occ_low, left, T);
  stage("context_adjustment");
  if (stats != nullptr) {
    stats->chunk_rows = R;
    stats->chunks = (rows + R - 1) / R;
    stats->tile_rows = T;
    stats->tiles = (H + T - 1) / T;
  }
  return out;
}

SttrOutput SttrLight::forward(const Tensor& left, const Tensor& right, const Tensor& occ_mask,
                              const StageHook& on_stage) const {
  checkSttrInputs(left, right);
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
  Tensor seq = tokenRows(tokens);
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
