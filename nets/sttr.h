// STTR-light (docs/design.md, "STTR-light"), the model of the official PyTorch code (mli0603/stereo-transformer,
// branch sttr-light) assembled from the kernel library, with the official state_dict names and shapes
// (2,333,347 parameters) so that a converted official checkpoint loads as it is. docs/sttr.md describes it.
//
//   backbone      SPP backbone (module/feat_extractor_backbone.py): features at 1/4, 1/8 and 1/16
//   tokenizer     dense-block expanding path (module/feat_extractor_tokenizer.py): 128 channels at 1/4
//   transformer   6 x (self, cross) relative-position attention layers (module/transformer.py)
//   regression_head  optimal transport, argmax-window regression, nearest upsampling and the context
//                 adjustment layer (module/regression_head.py, module/context_adjustment_layer.py)
//
// Left and right images go through backbone and tokenizer stacked on the batch axis (BatchNorm statistics
// are pooled over both views). Any image size of at least 128 x 128 works (as the official code); the
// low-res grid is ceil(H / 4) x ceil(W / 4).
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "nets/layers.h"
#include "nets/module.h"
#include "runtime/ops_attention.h"
#include "runtime/tensor.h"

namespace endodepth::nets {

inline constexpr int kSttrMinSize = 128;
inline constexpr std::int64_t kSttrParameterCount = 2333347;

// A module that only groups children under names (nn.Sequential / nn.ModuleList / nn.ModuleDict in the
// official state_dict names).
class ModuleGroup : public Module {
 public:
  template <typename M>
  M& add(const std::string& name, std::unique_ptr<M> child) {
    return registerModule(name, std::move(child));
  }
};

// weight_norm(nn.Conv2d(in, out, k, padding)) with the official names weight_g [out, 1, 1, 1], weight_v
// [out, in, k, k] and bias [out].
class WeightNormConv2d : public Module {
 public:
  WeightNormConv2d(Initializer& init, int in, int out, int kernel, int padding);
  Tensor forward(const Tensor& x) const;
  // relu(forward(x)) as one fused op (conv2dRelu: same bits, the pre-activation not kept).
  Tensor forwardRelu(const Tensor& x) const;
  Tensor weight_g, weight_v, bias;
  int padding;
};

// torchvision BasicBlock: conv3x3 (stride) - BN - ReLU - conv3x3 - BN, plus the identity or a 1x1 strided
// conv + BN downsample, then ReLU.
class BasicBlock : public Module {
 public:
  BasicBlock(Initializer& init, int in, int planes, int stride);
  Tensor forward(const Tensor& x) const;

 private:
  Conv2d* conv1_;
  BatchNorm2d* bn1_;
  Conv2d* conv2_;
  BatchNorm2d* bn2_;
  Conv2d* ds_conv_ = nullptr;
  BatchNorm2d* ds_bn_ = nullptr;
};

class SppBackbone : public Module {
 public:
  explicit SppBackbone(Initializer& init);
  // x [2N, 3, H, W] (left then right) -> {1/4: 64 ch, 1/8: 128 ch, 1/16: 128 ch}
  std::vector<Tensor> forward(const Tensor& x) const;

 private:
  std::vector<Conv2d*> in_convs_;
  std::vector<BatchNorm2d*> in_bns_;
  std::vector<BasicBlock*> res1_, res2_;
  std::vector<Conv2d*> branch_conv_;
  std::vector<BatchNorm2d*> branch_bn_;
};

// torchvision _DenseBlock(4 layers, bn_size 4, growth 16): returns the concatenation of the input and the 4
// new feature maps.
class DenseBlock : public Module {
 public:
  DenseBlock(Initializer& init, int in, int layers = 4, int growth = 16, int bn_size = 4);
  Tensor forward(const Tensor& x) const;

 private:
  std::vector<BatchNorm2d*> norm1_, norm2_;
  std::vector<Conv2d*> conv1_, conv2_;
};

class Tokenizer : public Module {
 public:
  explicit Tokenizer(Initializer& init);
  // features from SppBackbone::forward -> [2N, 128, ceil(H/4), ceil(W/4)]
  Tensor forward(const std::vector<Tensor>& features) const;

 private:
  DenseBlock* bottle_neck_;
  std::vector<ConvTranspose2d*> up_;
  std::vector<DenseBlock*> dense_;
};

// nn.MultiheadAttention's parameters (in_proj_weight, in_proj_bias, out_proj.weight, out_proj.bias).
class MultiheadAttentionRelativeModule : public Module {
 public:
  MultiheadAttentionRelativeModule(Initializer& init, int channels);
  RelAttentionWeights weights() const;
  Tensor in_proj_weight, in_proj_bias;
  Linear* out_proj;
};

class Transformer : public Module {
 public:
  explicit Transformer(Initializer& init, int channels = 128, int heads = 4, int layers = 6);
  // left, right [N h, w, C] (epipolar rows as sequences), pos [2w - 1, C] -> raw logits of the last cross
  // layer summed over heads, [N h, w, w] (-inf where right index > left index).
  Tensor forward(const Tensor& left, const Tensor& right, const Tensor& pos) const;

 private:
  int heads_, layers_;
  std::vector<MultiheadAttentionRelativeModule*> self_attn_, cross_attn_;
  std::vector<LayerNorm*> self_norm1_, cross_norm1_, cross_norm2_;
};

struct SttrOutput {
  Tensor disp;      // [N, H, W] full-resolution disparity after the context adjustment layer (px)
  Tensor occ;       // [N, H, W] occlusion probability
  Tensor disp_low;  // [N, h, w] low-res disparity (scaled to full-res pixels)
  Tensor occ_low;   // [N, h, w] low-res occlusion (1 - window mass)
  Tensor attn_ot;   // [N, h, w + 1, w + 1] optimal-transport matching probabilities with dustbins
};

class ContextAdjustmentLayer : public Module {
 public:
  explicit ContextAdjustmentLayer(Initializer& init, int blocks = 8, int features = 16, int expansion = 4);
  // disp_norm, occ_norm [N, 1, H, W], img [N, 3, H, W] -> {disp_norm + residual, occlusion}
  std::pair<Tensor, Tensor> forward(const Tensor& disp_norm, const Tensor& occ_norm, const Tensor& img) const;

 private:
  int blocks_;
  Conv2d* in_conv_;
  std::vector<WeightNormConv2d*> res_a_, res_b_;
  Conv2d* out_conv_;
  std::vector<WeightNormConv2d*> occ_wn_;
  Conv2d* occ_out_;
};

class RegressionHead : public Module {
 public:
  explicit RegressionHead(Initializer& init);
  // raw [N, h, w, w]; occ_mask_low [N, h, w] (non-zero = occluded) or undefined (inference rule: a window
  // mass below 0.1 is replaced by 1); left [N, 3, H, W] normalised.
  SttrOutput forward(const Tensor& raw, const Tensor& occ_mask_low, const Tensor& left) const;
  // forward() in its two halves. lowRes: optimal transport and regression, per row (attn_ot, disp_low, occ_low
  // of the output). fullRes: nearest upsampling of disp_low / occ_low [N, h, w] to left's size, normalisation by
  // the whole batch's statistics, the context adjustment layer and denormalisation -> {disp, occ} [N, H, W];
  // with 0 < tile_rows < H the layer runs per image over tiles of tile_rows rows plus kSttrCalHalo rows of
  // context each side (the same values: no output row sees a tile border).
  SttrOutput lowRes(const Tensor& raw, const Tensor& occ_mask_low) const;
  std::pair<Tensor, Tensor> fullRes(const Tensor& disp_low, const Tensor& occ_low, const Tensor& left,
                                    std::int64_t tile_rows = 0) const;
  Tensor phi;  // dustbin score, shape [] (as the official scalar parameter)
  ContextAdjustmentLayer* cal;
};

// Bounded-memory inference (SttrLight::infer). STTR's attention, optimal transport and disparity regression act
// on each epipolar row alone, and the context adjustment layer's 18 stacked 3 x 3 convolutions see 18 rows either
// side, so in eval mode the model can run
//   - the backbone and tokenizer on both views at once, as forward() (their BatchNorms use the statistics of the
//     whole batch, both views, always: nothing there is row-local),
//   - the transformer, optimal transport and regression over chunks of low-res rows,
//   - the context adjustment layer over tiles of full-res rows with an 18-row halo each side, after the tensor-wide
//     normalisation statistics of the whole upsampled disparity,
// and give what forward() gives. Chunk and tile sizes follow from a budget of device bytes: what the buffer pool
// has in use when the stage starts (the parameters, the inputs, the tokens) plus the estimates below times the
// chunk fill half of the budget left (the other half holds the cached buffers of the other stages, so that a
// run over many frames allocates nothing after the first). The backbone and tokenizer are not chunked; their peak grows with the image area (`endodepth bench
// --what infer --memory-stages` gives it per size, docs/performance.md).
inline constexpr std::size_t kSttrDefaultInferBudget = std::size_t{1536} << 20;  // 1.5 GiB
inline constexpr int kSttrCalHalo =
    18;  // rows of context each side of a CAL tile (its 3 x 3 convolution depth)

struct SttrInferOptions {
  // Device bytes the whole inference may have in use (parameters included); 0 = no chunking (one chunk and one
  // tile: forward()'s memory). During infer() the buffer pool also caches at most this much
  // (BufferPool::setCacheLimit), so the process holds at most about the budget from the driver.
  std::size_t memory_budget = kSttrDefaultInferBudget;
  int chunk_rows = 0;  // low-res rows per transformer chunk (> 0: fixed, overriding the budget)
  int tile_rows = 0;   // full-res rows per CAL tile before the halo (> 0: fixed, overriding the budget)
};

// Upper bounds of the device bytes per unit of chunk, pool size-class slack (25%) included: one low-res row of
// width w through the transformer (self-attention over both views' rows: 3 [heads, w, w] score maps each) and the
// optimal transport; one full-res row of width W through the context adjustment layer (about 215 live channels
// in a residual block, the padded copies of the direct convolutions included).
std::size_t sttrTransformerBytesPerRow(std::int64_t w);
std::size_t sttrCalBytesPerRow(std::int64_t W);

// What one infer() call did (for summaries and tests).
struct SttrInferStats {
  std::int64_t chunks = 0, chunk_rows = 0;  // transformer chunks and low-res rows per chunk
  std::int64_t tiles = 0, tile_rows = 0;  // CAL tiles per image and full-res rows per tile (without the halo)
};

class SttrLight : public Module {
 public:
  // Parameters get the official initialisation in distribution from `init`; use initSttrWeights() for the
  // reproducible seeded initialisation that tests/reference/gen_sttr.py shares.
  explicit SttrLight(Initializer& init);
  // left, right [N, 3, H, W] normalised (sttrNormalizeImages). occ_mask [N, H, W] (non-zero = the left pixel
  // is occluded; the official x.occ_mask) or undefined. With a mask the regression head uses the training
  // rule (norm = 1 only at occluded pixels); without one, in train() mode nothing is occluded (an all-zero
  // mask) and in eval() mode the official inference rule applies (norm < 0.1 -> 1).
  //
  // `on_stage`, when given, is called after each stage ("backbone", "tokenizer", "transformer",
  // "regression_head") once that stage's inputs that the next stages do not need are released, so a memory
  // profile sees what the tape and the live outputs keep (`endodepth bench --memory-stages`).
  using StageHook = std::function<void(const char* stage)>;
  SttrOutput forward(const Tensor& left, const Tensor& right, const Tensor& occ_mask = {},
                     const StageHook& on_stage = {}) const;
  // The eval-mode forward in bounded memory (SttrInferOptions): disp, occ, disp_low and occ_low as forward()
  // without a mask in eval() mode, bit for bit (tests/nets/test_sttr_infer.cpp); attn_ot stays undefined (it is
  // [N, h, w + 1, w + 1], what the chunks avoid holding). Records no tape. Throws in train() mode. Stages for
  // `on_stage`: "features" (backbone and tokenizer), "transformer" (every chunk through the
  // transformer, optimal transport and regression), "context_adjustment".
  SttrOutput infer(const Tensor& left, const Tensor& right, const SttrInferOptions& options = {},
                   SttrInferStats* stats = nullptr, const StageHook& on_stage = {}) const;

  SppBackbone* backbone;
  Tokenizer* tokenizer;
  Transformer* transformer;
  RegressionHead* regression_head;

  // Names of the BatchNorm2d modules (for the official num_batches_tracked buffers).
  std::vector<std::string> batchNormNames() const;
};

// Checks the input size (equal views, at least 128 x 128) and throws naming the problem.
void checkSttrInputSize(int left_h, int left_w, int right_h, int right_w);

// RGB 8-bit interleaved images (H x W x 3 each, rows top-down) -> [N, 3, H, W]: RGB / 255, minus the ImageNet
// mean (0.485, 0.456, 0.406), divided by the std (0.229, 0.224, 0.225), as the official data loader.
Tensor sttrNormalizeImages(const std::vector<std::vector<std::uint8_t>>& rgb, int height, int width);

// The reproducible, official-style initialisation (docs/sttr.md): for every parameter, values from a
// counter-based generator keyed by `seed` and the parameter's name, following the official
// _reset_parameters: kaiming_normal (fan_out, relu) for nn.Conv2d weights with zero biases; BatchNorm /
// LayerNorm weight 1 bias 0; weight-normalised convs keep PyTorch's default U(+-1/sqrt(fan_in)) for
// weight_v, weight_g = |weight_v| and bias 0; conv-transpose U(+-1/sqrt(fan_in)) with fan_in = out k k;
// in_proj xavier_uniform, in_proj_bias 0, out_proj.weight U(+-1/sqrt(C)), out_proj.bias 0; phi 0.
void initSttrWeights(SttrLight& model, std::uint64_t seed);
// The generator: a standard normal or a U[0, 1) value for element `index` of the stream (seed, name).
double sttrInitUniform(std::uint64_t seed, const std::string& name, std::uint64_t index);
double sttrInitNormal(std::uint64_t seed, const std::string& name, std::uint64_t index);

// Loads a safetensors weight file (official names). Accepts and ignores exactly the official BatchNorm
// `<bn>.num_batches_tracked` buffers; every other missing, unexpected or mis-shaped tensor is an error
// naming it. The file's checksum is verified when it has one; non-finite values and gradient files (`endodepth
// grad`) are refused.
void loadSttrWeights(SttrLight& model, const std::filesystem::path& path);
// The shipped weights (models/sttr-light-endo.safetensors, found by findShippedModel), what infer and eval use
// without --weights. Throws endodepth::Error naming the search path when they are missing.
inline constexpr const char* kShippedSttrWeights = "sttr-light-endo.safetensors";
std::filesystem::path shippedSttrWeights();
// A model holding the weights of `path` (loadSttrWeights).
std::unique_ptr<SttrLight> loadSttrModel(const std::filesystem::path& path);
// Saves the parameters (F32) plus an I64 `num_batches_tracked` = 0 per BatchNorm, so that the file loads into
// the official PyTorch model with load_state_dict(strict=True). Atomic.
void saveSttrWeights(const SttrLight& model, const std::filesystem::path& path,
                     const std::map<std::string, std::string>& metadata = {});

}  // namespace endodepth::nets
