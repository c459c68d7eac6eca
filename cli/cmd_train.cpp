// `endodepth train`: trains STTR-light with STTR's losses plus the weighted OP loss (train/trainer.h does the work;
// docs/training.md describes the recipe, the flags and the run folder).
#include <fmt/core.h>

#include <cstdlib>

#include "cli/common.h"
#include "cli/sttr_cli.h"
#include "runtime/error.h"
#include "train/trainer.h"

namespace endodepth::cli {
namespace {

struct TrainFlags {
  DeviceFlags dev;
  train::TrainConfig cfg;
  std::string data, val, out, init, resume;
  std::string crop = "256x512";
  std::string loss = "rr:1,l1_raw:1,l1:1,occ_be:1";
  bool no_augment = false;
};

std::int64_t envStep(const char* name) {
  const char* v = std::getenv(name);
  if (v == nullptr || *v == 0) return 0;
  char* end = nullptr;
  const long long s = std::strtoll(v, &end, 10);
  if (end == v || *end != 0 || s < 0) throw Error(fmt::format("{}={}: not a step number", name, v));
  return s;
}

void runTrainCommand(TrainFlags& f) {
  train::TrainConfig& c = f.cfg;
  checkModelName(c.model);
  c.data = f.data;
  c.val_data = f.val;
  c.out = f.out;
  c.init = f.init;
  c.resume = f.resume;
  const auto [h, w] = parseHxW(f.crop, "--crop");
  c.crop_h = h;
  c.crop_w = w;
  c.augment = !f.no_augment;
  c.loss.parseSttrWeights(f.loss);
  c.debug_nan_step = envStep("ENDODEPTH_DEBUG_NAN_STEP");
  c.validate();  // flag errors before the device starts
  applyDeviceFlags(f.dev);
  train::runTraining(c);
  printProfileIfEnabled(f.dev);
}

}  // namespace

void registerTrain(CLI::App& app) {
  static TrainFlags f;
  train::TrainConfig& c = f.cfg;
  auto* cmd = app.add_subcommand(
      "train",
      "Train STTR-light (STTR's losses + the weighted Oriented Point loss) with AdamW, gradient clipping and "
      "STTR's augmentations; checkpoints, log.csv and curves.png in --out (docs/training.md)");
  cmd->add_option(
         "--dataset", c.dataset,
         "Dataset kind: synthetic (a folder written by `endodepth synth`), scared, hamlyn, sceneflow, "
         "middlebury, folder or auto")
      ->capture_default_str();
  cmd->add_option("--data", f.data, "Training dataset folder")->required();
  addModelFlag(*cmd, c.model);
  cmd->add_option(
      "--out", f.out,
      "Run folder: ckpt_<step>.safetensors, best.safetensors, final.safetensors, log.csv, curves.png "
      "(default with --resume: the checkpoint's folder)");
  cmd->add_option("--init", f.init,
                  "Start from these weights (a weight file or checkpoint; else seeded init)");
  cmd->add_option("--resume", f.resume,
                  "Continue a run exactly: a run folder (its newest checkpoint that verifies; bad ones are "
                  "skipped with a warning) or a checkpoint file");
  auto* steps = cmd->add_option("--steps", c.steps,
                                "Total optimizer steps of the run (a resumed run counts "
                                "the steps before the interruption)");
  auto* epochs = cmd->add_option("--epochs", c.epochs,
                                 "Total epochs (one epoch = ceil(training samples / batch) steps)");
  steps->excludes(epochs);
  cmd->add_option("--crop", f.crop,
                  "Random training crop HxW (>= 128x128, clamped to the image; 0x0 = whole)")
      ->capture_default_str();
  cmd->add_option("--batch", c.batch, "Samples per step (of one crop size)")->capture_default_str();
  cmd->add_flag("--no-augment", f.no_augment,
                "No photometric / right-view jitter augmentation (the random crop stays)");
  cmd->add_option("--lr", c.lr, "AdamW learning rate")->capture_default_str();
  cmd->add_option("--weight-decay", c.weight_decay, "AdamW weight decay")->capture_default_str();
  cmd->add_option("--clip", c.clip, "Gradient-norm clipping")->capture_default_str();
  cmd->add_option("--lr-backbone", c.lr_backbone,
                  "Learning rate of the backbone (backbone.*; default: --lr), decayed as --lr");
  cmd->add_option("--lr-regression", c.lr_regression,
                  "Learning rate of the regression head (regression_head.*; default: --lr), decayed as --lr");
  cmd->add_option("--lr-decay", c.lr_decay, "Exponential learning-rate decay per epoch (1 = none)")
      ->capture_default_str();
  cmd->add_option("--op-weight", c.loss.op_weight, "Weight w of the OP loss (0 = STTR's losses only)")
      ->capture_default_str();
  cmd->add_option("--alpha1", c.loss.op.alpha1, "OP loss: weight of the point-to-point term")
      ->capture_default_str();
  cmd->add_option("--alpha2", c.loss.op.alpha2, "OP loss: weight of the normal term")->capture_default_str();
  cmd->add_option("--beta", c.loss.op.beta, "OP loss: weight of the normal smoothness term")
      ->capture_default_str();
  cmd->add_option("--loss", f.loss, "STTR loss weights name:weight (rr, l1_raw, l1, occ_be)")
      ->capture_default_str();
  addDespecularFlags(*cmd, c.despecular);
  cmd->add_option("--seed", c.seed, "Seed of the initialisation, the sampling order, crops and augmentations")
      ->capture_default_str();
  cmd->add_option("--val", f.val, "Validation dataset folder (same --dataset kind)");
  cmd->add_option("--val-split", c.val_split, "Fraction of --data held out for validation (its last samples)")
      ->capture_default_str();
  cmd->add_option("--val-every", c.val_every, "Validate every N steps (0 = at the end only)")
      ->capture_default_str();
  cmd->add_option("--val-max", c.val_max_samples, "Validate on at most N samples (0 = all)")
      ->capture_default_str();
  cmd->add_option("--max-depth", c.max_depth,
                  "Validation depth cap in mm (< 0: 150 for scared, 300 for hamlyn, none otherwise)")
      ->capture_default_str();
  cmd->add_option("--log-every", c.log_every, "Steps between log.csv rows")->capture_default_str();
  cmd->add_option("--checkpoint-every", c.checkpoint_every,
                  "Steps between checkpoints (also at every validation and the last step)")
      ->capture_default_str();
  cmd->add_option("--keep", c.keep_last, "Checkpoints kept (besides best.safetensors)")
      ->capture_default_str();
  cmd->add_option("--cache", c.cache_samples, "Decoded samples kept in memory")->capture_default_str();
  cmd->add_flag("--quiet", c.quiet, "No progress output (warnings and errors still go to stderr)");
  addDeviceFlags(*cmd, f.dev);
  cmd->footer(
      "Testing only: ENDODEPTH_DEBUG_NAN_STEP=N makes the loss of step N NaN (to exercise the non-finite "
      "stop).");
  cmd->callback([] { runTrainCommand(f); });
}

}  // namespace endodepth::cli
