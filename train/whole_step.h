// Whole STTR-light steps for benchmarking, shared by `endodepth bench` (cli/cmd_bench.cpp) and endodepth_bench
// (benchmarks/bench_sttr.cpp), so that both time exactly the same thing:
//
//   SttrBenchStep s(SttrBenchStep::Kind::kTrain, 256, 512);  // random weights, one synthetic pair
//   s.run();                                                  // one step; returns when the device is done
//
// A training step is what `endodepth train` does per batch (train/objective.h): zero the gradients,
// training-mode forward with the GT occlusion mask, the four STTR losses (weights 1) + op_weight * L_OP
// (0.05), backward, gradient-norm clipping at 0.1, an AdamW step (lr 1e-5, weight decay 1e-4), clearing the tape, and reading the
// loss back (the one host synchronisation a training loop makes to log it). An inference step is eval::predictSttr:
// eval-mode forward without a tape and the read-back of the disparity and occlusion maps.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "data/synth.h"
#include "eval/predict.h"
#include "nets/sttr.h"
#include "runtime/autograd.h"
#include "runtime/context.h"
#include "runtime/ops.h"
#include "runtime/ops_attention.h"
#include "runtime/ops_layout.h"
#include "runtime/ops_tensor.h"
#include "runtime/optim.h"
#include "train/objective.h"

namespace endodepth::train {

// Synthetic pair `index` of seed `seed` at H x W (data/synth.h) as a training sample with GT.
inline data::Sample synthBenchSample(int height, int width, std::uint64_t seed = 1, std::size_t index = 0) {
  data::SynthParams p;
  p.kind = data::SynthKind::Endo;  // the generator the benchmark's timings were measured on
  p.height = height;
  p.width = width;
  p.validate();
  data::SynthPair s = data::renderSynthPair(p, seed, index);
  data::Sample out;
  out.name = "synth/" + data::synthStem(index);
  out.left = std::move(s.left);
  out.right = std::move(s.right);
  out.depth_mm = std::move(s.depth_mm);
  out.disparity_px = std::move(s.disparity_px);
  out.valid = std::move(s.valid);
  out.occlusion = std::move(s.occlusion);
  out.camera = p.camera();
  return out;
}

class SttrBenchStep {
 public:
  enum class Kind { kTrain, kInfer };

  // `memory`: the chunking of an inference step (eval::predictSttr).
  SttrBenchStep(Kind kind, int height, int width, float op_weight = 0.05f, std::uint64_t seed = 1,
                nets::SttrInferOptions memory = {})
      : kind_(kind), sample_(synthBenchSample(height, width, seed)), memory_(memory) {
    nets::Initializer init(seed);
    model_ = std::make_unique<nets::SttrLight>(init);
    nets::initSttrWeights(*model_, seed);
    cfg_.op_weight = op_weight;
    if (kind_ == Kind::kTrain) {
      pool_bound_.emplace();
      model_->train();
      batch_ = makeSttrBatch({sample_});
      AdamWOptions o;
      o.lr = 1e-5f;
      o.weight_decay = 1e-4f;
      opt_ = std::make_unique<AdamW>(model_->parameters(), o);
    } else {
      model_->eval();
    }
    Context::global().finish();
  }

  // One whole step; the device is idle when it returns. Returns the training loss (train) or the mean
  // predicted disparity (infer), for sanity checks.
  float run() {
    if (kind_ == Kind::kTrain) {
      opt_->zeroGrad();
      float loss = 0.0f;
      {
        const SttrObjective obj = sttrObjective(*model_, batch_, cfg_);
        obj.total.backward();
        opt_->step(clipGradNorm(opt_->params(), 0.1f));
        clearTape();
        loss = obj.total.item();
      }
      Context::global().finish();
      return loss;
    }
    const eval::SttrPrediction p =
        eval::predictSttr(*model_, sample_.left, sample_.right, sample_.camera, memory_);
    infer_stats_ = p.memory;
    Context::global().finish();
    double sum = 0.0;
    for (int y = 0; y < p.disparity.rows; ++y) {
      const float* d = p.disparity.ptr<float>(y);
      for (int x = 0; x < p.disparity.cols; ++x) sum += d[x];
    }
    return static_cast<float>(sum / static_cast<double>(p.disparity.total()));
  }

  // Diagnostic (train only; `endodepth bench --memory-stages`): one training step whose forward reports
  // SttrLight::forward's stages (backbone, tokenizer, transformer, regression head) through its stage hook,
  // the buffer pool's bytes in use after each stage minus those before the step (what the tape and the live
  // outputs keep), then the peak during the losses + backward, and what is in use after the optimizer step.
  std::vector<std::pair<std::string, std::int64_t>> trainMemoryStages() {
    std::vector<std::pair<std::string, std::int64_t>> out;
    if (kind_ != Kind::kTrain) return out;
    auto& ctx = Context::global();
    auto& pool = *ctx.pool();
    opt_->zeroGrad();
    ctx.finish();
    const auto base = static_cast<std::int64_t>(pool.stats().bytes_in_use);
    const auto mark = [&](const char* name) {
      out.emplace_back(name, static_cast<std::int64_t>(pool.stats().bytes_in_use) - base);
    };
    pool.resetPeak();
    {
      Tensor total;
      {
        SttrObjective obj = sttrObjective(*model_, batch_, cfg_, false, mark);
        mark("losses");
        total = obj.total;
      }
      total.backward();
      ctx.finish();
      out.emplace_back("peak_forward_and_backward",
                       static_cast<std::int64_t>(pool.stats().peak_bytes_in_use) - base);
      mark("after_backward_grads");
      opt_->step(clipGradNorm(opt_->params(), 0.1f));
      clearTape();
    }
    ctx.finish();
    mark("after_step");
    return out;
  }

  // Diagnostic (infer only; `endodepth bench --what infer --memory-stages`): one eval-mode inference reporting,
  // per stage of SttrLight::infer (features, transformer, context_adjustment), the pool's peak bytes in use during
  // the stage and the bytes in use after it, both above those before the step (the model's parameters), as
  // "<stage>_peak" and "<stage>".
  std::vector<std::pair<std::string, std::int64_t>> inferMemoryStages() {
    std::vector<std::pair<std::string, std::int64_t>> out;
    if (kind_ != Kind::kInfer) return out;
    auto& ctx = Context::global();
    auto& pool = *ctx.pool();
    ctx.finish();
    const auto base = static_cast<std::int64_t>(pool.stats().bytes_in_use);
    pool.resetPeak();
    const auto mark = [&](const char* name) {
      ctx.finish();
      const PoolStats s = pool.stats();
      out.emplace_back(std::string(name) + "_peak", static_cast<std::int64_t>(s.peak_bytes_in_use) - base);
      out.emplace_back(name, static_cast<std::int64_t>(s.bytes_in_use) - base);
      pool.resetPeak();
    };
    {
      NoGradGuard no_grad;
      const int H = sample_.left.rows, W = sample_.left.cols;
      const Tensor l = nets::sttrNormalizeImages({eval::imageBytes(sample_.left)}, H, W);
      const Tensor r = nets::sttrNormalizeImages({eval::imageBytes(sample_.right)}, H, W);
      mark("inputs");
      const nets::SttrOutput o = model_->infer(l, r, memory_, nullptr, mark);
      (void)o.disp.toHost();
    }
    ctx.finish();
    return out;
  }

  Kind kind() const { return kind_; }
  const nets::SttrLight& model() const { return *model_; }
  const nets::SttrInferOptions& memory() const { return memory_; }
  const nets::SttrInferStats& lastInferStats() const { return infer_stats_; }

 private:
  std::optional<TrainingPoolBound> pool_bound_;  // training steps only; first in, last out
  Kind kind_;
  data::Sample sample_;
  std::unique_ptr<nets::SttrLight> model_;
  SttrBatch batch_;
  SttrLossConfig cfg_;
  std::unique_ptr<AdamW> opt_;
  nets::SttrInferOptions memory_;
  nets::SttrInferStats infer_stats_;
};

}  // namespace endodepth::train
