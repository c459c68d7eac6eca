// `endodepth train`: trains STTR-light with STTR's losses plus the weighted OP loss (train/trainer.h does the work;
// docs/training.md describes the recipe, the flags and the run folder).
#include <fmt/core.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <string>
#include <vector>

#include "cli/common.h"
#include "cli/sttr_cli.h"
#include "runtime/context.h"
#include "runtime/device.h"
#include "runtime/error.h"
#include "train/distributed.h"
#include "train/trainer.h"

namespace endodepth::cli {
namespace {

struct TrainFlags {
  DeviceFlags dev;
  std::string rank_devices;  // data parallel: one device spec per rank, comma-separated
  train::TrainConfig cfg;
  std::string data, val, out, init, resume;
  std::string crop = "256x512";
  std::string attention_probs = "recompute";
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

std::vector<std::string> splitList(const std::string& text) {
  std::vector<std::string> out;
  std::size_t start = 0;
  while (start <= text.size()) {
    const std::size_t end = std::min(text.find(',', start), text.size());
    out.push_back(text.substr(start, end - start));
    start = end + 1;
  }
  return out;
}

// The device of this rank: its entry of --rank-devices, or the local rank modulo the devices --device matches
// (several ranks may share a device).
DeviceFlags rankDevice(const TrainFlags& f, const train::Comm& comm) {
  DeviceFlags d = f.dev;
  if (!f.rank_devices.empty()) {
    const std::vector<std::string> specs = splitList(f.rank_devices);
    if (static_cast<int>(specs.size()) < comm.size()) {
      throw Error(fmt::format("--rank-devices {}: names {} device(s) for {} ranks (one per rank)",
                              f.rank_devices, specs.size(), comm.size()));
    }
    d.device = specs[static_cast<std::size_t>(comm.rank())];
    try {
      selectFrom(listDevices(), d.device);
    } catch (const Error& e) {
      throw Error(fmt::format("--rank-devices {} (rank {}): {}", f.rank_devices, comm.rank(), e.what()));
    }
  } else if (comm.distributed()) {
    const std::vector<DeviceInfo> m = matchingDevices(listDevices(), effectiveDeviceSpec(f.dev.device));
    d.device = m[static_cast<std::size_t>(comm.localRank()) % m.size()].id();
  }
  return d;
}

void trainOnRanks(TrainFlags& f, const std::shared_ptr<train::Comm>& comm);

void runTrainCommand(TrainFlags& f) {
  applyAttentionProbsFlag(f.attention_probs);
  const std::shared_ptr<train::Comm> comm = train::worldComm();
  if (!comm->distributed()) {
    trainOnRanks(f, comm);
    return;
  }
  try {
    trainOnRanks(f, comm);
  } catch (const std::exception& e) {
    // Raised on every rank together (train::agree, or a non-finite value seen through a reduction): rank 0
    // reports it, and every rank waits for the others' clean-up before exiting with status 1 (Open MPI ends
    // the job as soon as one rank exits with an error).
    const bool together = dynamic_cast<const train::CollectiveError*>(&e) != nullptr ||
                          dynamic_cast<const train::NonFiniteError*>(&e) != nullptr;
    if (together) {
      if (comm->rank() == 0) {
        std::fflush(stdout);
        fmt::print(stderr, "endodepth: error: {}\n", e.what());
        std::fflush(stderr);
      }
      try {
        comm->barrier();
      } catch (...) {
      }
      train::shutdownWorld();
      throw QuietExit{1};
    }
    // This rank alone: the others would wait for it in the next reduction, so the whole job ends now.
    std::fflush(stdout);
    fmt::print(stderr, "endodepth: error (rank {} of {}): {}; stopping every rank\n", comm->rank(),
               comm->size(), e.what());
    std::fflush(stderr);
    if (Context::created()) {
      try {
        Context::global().finish();
      } catch (...) {
      }
    }
    comm->abort(1);
  }
  comm->barrier();
  train::shutdownWorld();
}

void trainOnRanks(TrainFlags& f, const std::shared_ptr<train::Comm>& comm) {
  train::TrainConfig& c = f.cfg;
  c.comm = comm;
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
  c.debug_nan_rank = static_cast<int>(envStep("ENDODEPTH_DEBUG_NAN_RANK")) - 1;
  c.debug_fail_step = envStep("ENDODEPTH_DEBUG_FAIL_STEP");
  // Flag and device errors before training; under MPI every rank learns of any rank's (train::agree).
  std::string error;
  DeviceFlags dev;
  try {
    c.validate();
    dev = rankDevice(f, *comm);
    applyDeviceFlags(dev);
  } catch (const Error& e) {
    if (!comm->distributed()) throw;
    error = e.what();
  }
  train::agree(*comm, error);
  train::runTraining(c);
  printProfileIfEnabled(dev);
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
  cmd->add_option("--batch", c.batch,
                  "Samples per step (of one crop size); under MPI the global batch, a multiple of the ranks")
      ->capture_default_str();
  cmd->add_option(
         "--micro-batch", c.micro_batch,
         "Samples per forward pass, gradients accumulated (0 = a rank's whole share); a batch of B in "
         "micro-batches of m trains as B/m ranks would")
      ->capture_default_str();
  addAttentionProbsFlag(*cmd, f.attention_probs);
  cmd->add_option("--rank-devices", f.rank_devices,
                  "Under MPI: one device per rank, comma-separated (e.g. 0:0,0:1; default: local rank modulo "
                  "the devices --device matches)");
  cmd->add_option("--check-weights-every", c.check_weights_every,
                  "Under MPI: compare the ranks' weight checksums every N steps (0 = only at the start)")
      ->capture_default_str();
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
  cmd->add_flag("--val-fill", c.val_fill,
                "Validate at full coverage: occluded pixels filled as `eval --fill-occluded` does (the best "
                "checkpoint is then chosen on the model card's test metrics)");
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
      "Data parallel: `mpirun -np N endodepth train ...` (docs/distributed.md). Testing only: "
      "ENDODEPTH_DEBUG_NAN_STEP=N makes the loss of step N NaN (to exercise the non-finite stop), on rank "
      "ENDODEPTH_DEBUG_NAN_RANK=R+1 only when set; ENDODEPTH_DEBUG_FAIL_STEP=N throws an error there "
      "instead.");
  cmd->callback([] { runTrainCommand(f); });
}

}  // namespace endodepth::cli
