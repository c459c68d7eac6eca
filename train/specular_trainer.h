// The specularity network's trainer behind `endodepth despecular-train`: crops of a synthetic folder (images with
// and without the specular term and their highlight masks, as `endodepth synth` writes them), AdamW with a cosine
// learning-rate decay to 5 %, the detection BCE + restoration L1 losses (specular/net.h), then the held-out
// comparison with the classical path. docs/specular.md describes the recipe and the run folder.
//
//   train::SpecularTrainConfig cfg;
//   cfg.data = "synth"; cfg.out = "runs/spec"; cfg.steps = 3000;
//   const train::SpecularTrainResult r = train::trainSpecularNet(cfg);   // after Context::configure
//
// The run folder holds weights.safetensors (the final network with its config, for `despecular --method net`),
// ckpt_<step>.safetensors (weights + AdamW state + RNG state, the last `keep_last`; resumable bit for bit),
// log.csv and metrics.json (held-out IoU and PSNR inside the highlight masks for input / classical / net).
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "specular/net.h"

namespace endodepth::train {

struct SpecularTrainConfig {
  std::filesystem::path data;    // a folder written by `endodepth synth`
  std::filesystem::path out;     // the run folder
  std::filesystem::path resume;  // a run folder (its newest checkpoint that loads) or a checkpoint file
  std::int64_t steps = 2000;  // total optimizer steps (a resumed run stops where the uninterrupted one would)
  std::int64_t stop_after =
      0;  // > 0: this process stops after that step (checkpointed); continue with resume
  int crop_h = 128, crop_w = 128;  // random crops, multiples of 2^net.depth
  int batch = 4;
  float lr = 1e-3f;
  float weight_decay = 1e-4f;
  float clip = 1.0f;
  double val_fraction = 0.1;   // the last pairs, held out
  int checkpoint_every = 250;  // 0 = only at the end
  int keep_last = 2;
  int log_every = 25;
  int max_samples = 0;  // 0 = all pairs
  std::uint64_t seed = 1;
  specular::SpecularNetConfig net;
  specular::SpecularLossWeights loss;
  double progress_interval_s = 2.0;
  bool quiet = false;

  void validate() const;  // throws endodepth::Error naming the flag
};

// One view of a synthetic pair: the image, the same view without the specular term, and its highlight mask.
struct SpecularView {
  cv::Mat img, clean, mask;
};

// Held-out figures of the network against the classical path (pooled over the views).
struct SpecularFigures {
  double iou_classical = 0, iou_net = 0;
  double psnr_input = 0, psnr_classical = 0, psnr_net = 0;  // inside the highlight masks, dB
  double seconds_classical = 0, seconds_net = 0;            // per view
  std::size_t views = 0;
};

// Both views of pairs [begin, end) of a synthetic folder; errors name the folder and the sample.
std::vector<SpecularView> loadSpecularViews(const std::filesystem::path& data, std::size_t begin,
                                            std::size_t end);
SpecularFigures evaluateSpecular(const std::vector<SpecularView>& views, const specular::SpecularNet& net);

struct SpecularTrainResult {
  std::int64_t start_step = 0, final_step = 0;
  bool finished = false;  // false when stop_after ended the process before `steps`
  std::size_t train_views = 0;
  double train_seconds = 0;  // this process's training time
  std::filesystem::path weights, last_checkpoint, log_csv;
  SpecularFigures heldout;
};

// Trains, writes the run folder (metrics.json included) and returns the held-out figures. With stop_after, the
// process ends after that step's checkpoint (no weights.safetensors, no figures) and a later call with `resume`
// continues the same schedule (the cosine decay spans `steps`).
SpecularTrainResult trainSpecularNet(const SpecularTrainConfig& config);
// No training: evaluates `weights` against the classical path on every pair of config.data (the first
// max_samples when set) and writes config.out/metrics.json.
SpecularTrainResult evaluateSpecularWeights(const SpecularTrainConfig& config,
                                            const std::filesystem::path& weights);

}  // namespace endodepth::train
