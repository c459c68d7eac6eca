// The STTR-light trainer behind `endodepth train` (and `ablation`, `demo`): a plain config in, a run folder and a
// summary out. docs/training.md describes the recipe, the augmentations and the run folder.
//
//   train::TrainConfig cfg;
//   cfg.data = "synth"; cfg.out = "runs/a"; cfg.steps = 1000; cfg.crop_h = 256; cfg.crop_w = 512;
//   cfg.loss.op_weight = 0.05f;
//   const train::TrainResult r = train::runTraining(cfg);   // after applyDeviceFlags(...)
//
// The run folder holds ckpt_<step>.safetensors (the last `keep_last`; weights + AdamW state + step + RNG state,
// with a checksum verified on load, written to a temporary file and renamed), best.safetensors (lowest validation MAE), final.safetensors (the
// weights at the last step, official names, as saveSttrWeights writes them), log.csv and curves.png. Every
// checkpoint is also a weight file for `infer` / `eval` (loadSttrWeights ignores the optimizer state).
//
// Reproducibility: one RNG (std::mt19937_64 seeded by `seed`) draws the sampling order, the crops and the
// augmentations; its state, the epoch order and the position in it are stored in every checkpoint, so a run
// stopped at step k and resumed gives the uninterrupted run's weights bit for bit (same device). `steps` counts
// the run's total optimizer steps (a resumed run with the same value stops where the uninterrupted run would).
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <limits>
#include <memory>
#include <random>
#include <string>
#include <utility>

#include "data/datasets.h"
#include "runtime/error.h"
#include "specular/stage.h"
#include "train/augment.h"
#include "train/distributed.h"
#include "train/objective.h"

namespace endodepth::train {

struct TrainConfig {
  // --- data
  std::string dataset = "folder";  // scared|hamlyn|sceneflow|middlebury|folder|auto; "synthetic" = folder
  std::filesystem::path data;      // training dataset root
  data::DatasetOptions dataset_options;
  std::filesystem::path val_data;  // optional validation dataset (same kind)
  double val_split = 0.0;          // fraction of `data` held out for validation (its last samples), [0, 0.9]
  int val_every = 0;               // validate every N steps (0: only at the end); needs a validation set
  bool val_at_end = true;          // also validate at the last step (off for callers that evaluate the same
                                   // frames right after training, e.g. `ablation`)
  int val_max_samples = 0;         // use at most N validation samples (0: all)
  bool val_fill = false;           // fill occluded pixels first, as `eval --fill-occluded` (full coverage)
  float max_depth = -1.0f;  // validation depth cap in mm (< 0: 150 for scared, 300 for hamlyn, else none)
  int cache_samples = 64;   // keep up to N decoded (and despecularised) samples in memory
  specular::StageConfig despecular;  // applied to both views of every sample (train and validation)

  // --- model and run folder
  std::string model = "sttr-light";
  std::filesystem::path out;   // run folder (may be empty with `resume`: the checkpoint's folder)
  std::filesystem::path init;  // start from these weights (weight file or checkpoint); else initSttrWeights
  // A run folder (its checkpoints newest first: those that fail to load - truncated, checksum mismatch,
  // non-finite values - are skipped with a warning on stderr) or a checkpoint file.
  std::filesystem::path resume;

  // --- schedule: exactly one of steps / epochs (one epoch = ceil(train samples / batch) steps)
  std::int64_t steps = 0;
  int epochs = 0;
  int batch = 1;  // the global batch: with N ranks, each takes batch / N samples of it
  // Samples per forward pass (gradient accumulation): 0 = the rank's whole share (batch / N) at once. A batch
  // of B in micro-batches of m is the mean of the B / m micro-batches' losses, each with its own BatchNorm
  // statistics: the semantics of N = B / m ranks (docs/distributed.md).
  int micro_batch = 0;

  // --- data parallelism (docs/distributed.md): the processes of the run (null = this process alone)
  std::shared_ptr<Comm> comm;
  int check_weights_every = 0;  // compare the ranks' weight checksums every N steps (0 = never)

  // --- augmentation (STTR's training transform; docs/training.md)
  int crop_h = 256, crop_w = 512;  // random crop (clamped to the image; 0 = the whole image), >= 128
  bool augment = true;  // right-only shift/rotation jitter, RGB shift, noise or brightness/contrast

  // --- optimisation
  float lr = 1e-5f;
  // The official parameter groups: backbone.* and regression_head.* with their own rates (< 0: lr), every
  // group decayed by the same factor.
  float lr_backbone = -1.0f;
  float lr_regression = -1.0f;
  float weight_decay = 1e-4f;
  float clip = 0.1f;      // gradient-norm clipping
  double lr_decay = 1.0;  // exponential decay per epoch: lr * lr_decay^epoch (1 = constant)
  // STTR loss weights (all 1), OP weight / alphas / beta: the paper's fine-tuning, w = 0.05, 1, 1, 0.1
  SttrLossConfig loss{.op_weight = 0.05f};
  std::uint64_t seed = 1;

  // --- logging and checkpoints
  int log_every = 1;           // log.csv row every N steps (validation steps always get a row)
  int checkpoint_every = 500;  // checkpoint every N steps (and at every validation and the last step)
  int keep_last = 3;           // checkpoints kept besides best.safetensors
  double progress_interval_s = 2.0;
  bool quiet = false;  // no progress output (warnings still go to stderr; the files are still written)

  // Testing only: make the loss of this step NaN (0 = never) on rank `debug_nan_rank` (-1 = every rank);
  // `endodepth train` reads ENDODEPTH_DEBUG_NAN_STEP and ENDODEPTH_DEBUG_NAN_RANK.
  std::int64_t debug_nan_step = 0;
  int debug_nan_rank = -1;
  // Testing only: throw an error on that rank (debug_nan_rank) at this step (0 = never), as a device failure
  // would; `endodepth train` reads ENDODEPTH_DEBUG_FAIL_STEP.
  std::int64_t debug_fail_step = 0;

  // Called after every optimizer step (e.g. the demo's own display).
  struct StepReport {
    std::int64_t step = 0, total = 0;
    double loss = 0, rr = 0, l1_raw = 0, l1 = 0, occ_be = 0, op = 0, p2p = 0, n2n = 0;
    double grad_norm = 0, lr = 0, seconds = 0;
  };
  std::function<void(const StepReport&)> on_step;

  // Throws endodepth::Error naming the flag and what is wrong.
  void validate() const;
};

struct ValResult {
  std::size_t frames = 0;  // validation samples with GT that were evaluated
  double mae_mm = std::numeric_limits<double>::quiet_NaN();
  double rmse_mm = std::numeric_limits<double>::quiet_NaN();
  double epe_px = std::numeric_limits<double>::quiet_NaN();
  double bad3 = std::numeric_limits<double>::quiet_NaN();  // share of pixels with a disparity error > 3 px
  bool valid() const { return frames > 0; }
};

struct TrainResult {
  std::int64_t start_step = 0;   // the step the run started from (0, or the resumed checkpoint's)
  std::int64_t final_step = 0;   // optimizer steps done in total
  std::int64_t total_steps = 0;  // the run's target
  std::int64_t skipped = 0;      // samples skipped for lack of valid GT (whole run, across resumes)
  double last_loss = std::numeric_limits<double>::quiet_NaN();  // total loss of the last step of this process
  double seconds_per_step = std::numeric_limits<double>::quiet_NaN();  // mean over this process's steps
  double allreduce_seconds_per_step = 0;      // ... of it reducing gradients over the ranks (0 alone)
  double mpi_allreduce_seconds_per_step = 0;  // ... of that in MPI_Allreduce
  double rank_wait_seconds_per_step = 0;      // ... of that waiting for the slowest rank
  ValResult final_val;                        // at the last step (when there is a validation set)
  ValResult best_val;                         // the best validation MAE seen so far (also across resumes)
  std::int64_t best_step = -1;                // its step
  std::filesystem::path run_dir, last_checkpoint, best_checkpoint, final_weights, log_csv, curves_png;
};

// A non-finite loss or gradient norm: training stopped before the optimizer step, the weights never saw it,
// and the run folder's checkpoints are those of the last good steps.
class NonFiniteError : public Error {
 public:
  NonFiniteError(const std::string& msg, std::int64_t step, std::string sample)
      : Error(msg), step_(step), sample_(std::move(sample)) {}
  std::int64_t step() const { return step_; }
  const std::string& sample() const { return sample_; }

 private:
  std::int64_t step_;
  std::string sample_;
};

// Trains (Context::configure first). Throws endodepth::Error on bad input (naming the flag or file) and
// NonFiniteError when a step's loss or gradient is not finite.
TrainResult runTraining(const TrainConfig& config);

}  // namespace endodepth::train
