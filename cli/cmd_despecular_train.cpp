// `endodepth despecular-train`: trains the two-stage specularity network (specular/net.h) on a synthetic folder
// written by `endodepth synth`, then compares it with the classical path on the held-out pairs
// (train/specular_trainer.h has the recipe and the run folder), or with --eval only evaluates given weights.
#include <fmt/core.h>

#include <string>

#include "cli/common.h"
#include "runtime/context.h"
#include "runtime/error.h"
#include "train/specular_trainer.h"

namespace endodepth::cli {
namespace {

struct DespecularTrainFlags {
  DeviceFlags dev;
  std::string data, out, resume;
  std::string crop = "128x128";  // HxW
  std::string eval_weights;      // --eval: no training, evaluate these weights on every pair of --data
  train::SpecularTrainConfig cfg;
};

void printFigures(const train::SpecularFigures& f) {
  fmt::print(
      "held-out {} views (full size): detection IoU classical {:.3f}, net {:.3f}; PSNR inside the highlight "
      "masks: "
      "input {:.2f} dB, classical {:.2f} dB, net {:.2f} dB; time per view classical {:.3f} s, net {:.3f} s\n",
      f.views, f.iou_classical, f.iou_net, f.psnr_input, f.psnr_classical, f.psnr_net, f.seconds_classical,
      f.seconds_net);
}

void runDespecularTrain(DespecularTrainFlags& o) {
  std::tie(o.cfg.crop_h, o.cfg.crop_w) = parseHxW(o.crop, "--crop");
  if (o.out.empty() && o.resume.empty()) throw Error("despecular-train: --out is required (or --resume RUN)");
  o.cfg.data = o.data;
  o.cfg.out = o.out;
  o.cfg.resume = o.resume;
  if (!o.eval_weights.empty()) {
    if (o.out.empty()) throw Error("despecular-train --eval: --out is required (metrics.json goes there)");
    applyDeviceFlags(o.dev);
    printFigures(train::evaluateSpecularWeights(o.cfg, o.eval_weights).heldout);
    return;
  }
  o.cfg.validate();
  applyDeviceFlags(o.dev);
  const train::SpecularTrainResult r = train::trainSpecularNet(o.cfg);
  if (r.finished) printFigures(r.heldout);
  printProfileIfEnabled(o.dev);
}

}  // namespace

void registerDespecularTrain(CLI::App& app) {
  static DespecularTrainFlags o;
  auto* cmd =
      app.add_subcommand("despecular-train",
                         "Train the two-stage specularity network on an `endodepth synth` folder and compare "
                         "it with the classical path on held-out pairs");
  cmd->add_option("--data", o.data, "Synthetic folder (endodepth synth --out ...)")->required();
  cmd->add_option("--out", o.out,
                  "Run folder: weights.safetensors, ckpt_<step>.safetensors, log.csv, metrics.json");
  cmd->add_option("--resume", o.resume,
                  "Continue the run in this folder (its newest checkpoint that loads; bad ones are skipped "
                  "with a warning) or from this checkpoint, bit-exactly");
  cmd->add_option("--steps", o.cfg.steps, "Optimizer steps of the whole run (the cosine decay spans them)")
      ->check(Positive)
      ->capture_default_str();
  cmd->add_option("--stop-after", o.cfg.stop_after,
                  "Stop this process after step N (checkpointed); continue later with --resume");
  cmd->add_option("--crop", o.crop, "Random training crop HxW (multiples of 2^depth)")->capture_default_str();
  cmd->add_option("--batch", o.cfg.batch, "Crops per step")->check(Positive)->capture_default_str();
  cmd->add_option("--lr", o.cfg.lr, "AdamW learning rate (cosine decay to 5%)")
      ->check(Positive)
      ->capture_default_str();
  cmd->add_option("--weight-decay", o.cfg.weight_decay, "AdamW weight decay")->capture_default_str();
  cmd->add_option("--clip", o.cfg.clip, "Gradient-norm clipping")->check(Positive)->capture_default_str();
  cmd->add_option("--val-fraction", o.cfg.val_fraction, "Fraction of the pairs held out (the last ones)")
      ->check(CLI::Range(0.0, 0.9))
      ->capture_default_str();
  cmd->add_option("--max-samples", o.cfg.max_samples, "Use only the first N pairs (0 = all)")
      ->capture_default_str();
  cmd->add_option("--checkpoint-every", o.cfg.checkpoint_every,
                  "Steps between checkpoints (0 = only at the end)")
      ->capture_default_str();
  cmd->add_option("--log-every", o.cfg.log_every, "Steps between progress lines")
      ->check(Positive)
      ->capture_default_str();
  cmd->add_option("--eval", o.eval_weights,
                  "No training: evaluate these weights against the classical path on every pair of --data "
                  "(metrics.json in --out)");
  cmd->add_option("--seed", o.cfg.seed, "Random seed (initialisation, crops)")->capture_default_str();
  cmd->add_option("--base-channels", o.cfg.net.base_channels, "Network width")->capture_default_str();
  cmd->add_option("--max-channels", o.cfg.net.max_channels, "Network width cap")->capture_default_str();
  cmd->add_option("--depth", o.cfg.net.depth, "U-Net levels")->capture_default_str();
  cmd->add_option("--l1-weight", o.cfg.loss.l1, "Weight of the L1 image loss")->capture_default_str();
  cmd->add_option("--positive-weight", o.cfg.loss.positive_weight, "BCE weight of highlight pixels")
      ->capture_default_str();
  addDeviceFlags(*cmd, o.dev);
  cmd->callback([] { runDespecularTrain(o); });
}

}  // namespace endodepth::cli
