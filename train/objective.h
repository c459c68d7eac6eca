// The STTR-light training objective on dataset samples, shared by `train`, `ablation`, `demo`, `grad` and the
// whole-step benchmarks (and their tests):
//
//   SttrBatch b = makeSttrBatch({sample});             // host Sample(s) -> device tensors (one size)
//   SttrObjective obj = sttrObjective(model, b, cfg);  // training-mode forward, STTR losses + w * L_OP
//   obj.total.backward();                              // then clipGradNorm + AdamW::step
//
// L_OP is computed on depth from the predicted full-resolution disparity (after the context adjustment layer),
// Z = fx * B / max(disp + doffs, disp_min) (docs/design.md, "Depth from disparity"), against the sample's GT depth
// with the sample's intrinsics (a crop shifts cx, cy: each sample of a batch has its own; the OP loss of a batch is
// the mean of the samples' OP losses). Inference and per-frame metrics are in eval/predict.h.
#pragma once

#include <cstdint>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "data/calib.h"
#include "data/datasets.h"
#include "loss/depth.h"
#include "loss/geometry.h"
#include "loss/metrics.h"
#include "loss/oploss.h"
#include "loss/sttr_loss.h"
#include "nets/sttr.h"

namespace endodepth::train {

// Device tensors of N samples of one size.
struct SttrBatch {
  int n = 0, height = 0, width = 0;
  Tensor left, right;           // [N, 3, H, W] normalised as the official loader (sttrNormalizeImages)
  Tensor gt_disp;               // [N, H, W] px, 0 = invalid
  Tensor gt_depth;              // [N, H, W] mm, 0 = invalid
  Tensor occ_mask;              // [N, H, W] 1 = left pixel occluded (all 0 when the dataset has no occlusion)
  Tensor occ_mask_right;        // undefined (our datasets carry no right-view occlusion)
  std::vector<StereoRig> rigs;  // per sample: fx, baseline, doffs
  std::vector<Intrinsics> intrinsics;      // per sample: fx, fy, cx, cy
  std::vector<std::int64_t> valid_pixels;  // per sample: GT pixels
  std::vector<std::string> names;
};

// Samples must have GT (Sample::hasGt) and equal sizes (errors name the sample).
SttrBatch makeSttrBatch(const std::vector<data::Sample>& samples);

// Training's buffer pool policy, for as long as the object lives: cached buffers stay within max(32 MiB, 1/16) of
// the high water of bytes in use (BufferPool::setCacheSlack), so the buffers of sizes the backward pass no longer
// asks for are not kept next to the new ones (256x512: 1.57 instead of 1.77 GB held for a 1.49 GB peak;
// docs/performance.md). Held by runTraining and by the training step of `bench`. When the last one ends, the pool
// goes back to keeping every buffer, the inference setting (its steps reallocate otherwise), so what runs after a
// training in the same process (`demo` and `ablation` evaluate) is not slowed by it. Not thread-safe (like the
// global context).
class TrainingPoolBound {
 public:
  TrainingPoolBound();
  ~TrainingPoolBound();
  TrainingPoolBound(const TrainingPoolBound&) = delete;
  TrainingPoolBound& operator=(const TrainingPoolBound&) = delete;
};

// Which losses and with what weights. The four STTR losses are `sttr.w_*` (official weights 1); the OP loss adds
// op_weight * (alpha1 * L_p2p + alpha2 * L_n2n) (the paper: 0.05, 1, 1, beta 0.1).
struct SttrLossConfig {
  SttrLossOptions sttr;
  float op_weight = 0.0f;
  OPLossOptions op;
  float disp_min = 1e-2f;  // the disparity clamp of the depth conversion, px

  // "rr:1,l1_raw:1,l1:1,occ_be:1" (any subset; unnamed terms keep their weight); throws naming the bad term.
  void parseSttrWeights(const std::string& spec);
  std::string sttrWeightsString() const;
};

// The inputs of STTR's losses: the model's outputs and the GT of the batch (occ_mask_right may be undefined).
SttrLossInputs sttrLossInputs(const nets::SttrOutput& out, const Tensor& gt_disp, const Tensor& occ_mask,
                              const Tensor& occ_mask_right = {});

struct SttrObjective {
  nets::SttrOutput out;
  SttrLosses sttr;      // rr, l1_raw, l1, occ_be, total (weighted), counts
  Tensor op, p2p, n2n;  // batch means (undefined when op_weight == 0 and !always_op)
  Tensor total;         // sttr.total + op_weight * op: the value to minimise
};

// The training-mode forward (the model's train()/eval() state is the caller's) with the GT occlusion mask, the
// STTR losses and, when cfg.op_weight > 0 or `always_op`, the OP loss (recorded on the tape so it can be logged
// even with weight 0).
// `on_stage` is passed to SttrLight::forward (a memory profile's marks; see nets/sttr.h).
SttrObjective sttrObjective(const nets::SttrLight& model, const SttrBatch& batch, const SttrLossConfig& cfg,
                            bool always_op = false, const nets::SttrLight::StageHook& on_stage = {});

}  // namespace endodepth::train
