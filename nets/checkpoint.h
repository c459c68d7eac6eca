// Training checkpoints: weights + optimizer state + step + RNG state in one safetensors file, written atomically
// (temporary file + rename), so a process killed while writing leaves the previous checkpoint intact. A checkpoint
// is also a weight file: its parameters carry their plain names and the optimizer state lives under reserved
// "__optim__/" names that weight loading ignores.
//
// Integrity: every file carries a checksum of its tensors and metadata (runtime/safetensors.h, kChecksumKey),
// verified whenever it is read; a checkpoint holding NaN / Inf weights or optimizer moments is refused on load.
// Checkpoints written before checksums existed load unverified (with a note on stderr).
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "nets/module.h"
#include "runtime/optim.h"

namespace endodepth::nets {

struct TrainState {
  std::int64_t step = 0;     // optimizer steps taken so far
  std::string rng;           // the trainer's RNG state (text form), restored on resume
  double best_metric = 0.0;  // best validation metric so far (meaning up to the trainer)
  bool has_best = false;
  std::map<std::string, std::string> extra;  // anything else the trainer wants back (config, epoch, ...)
};

// `optimizer` must hold exactly `model`'s parameters in model.parameters() order (checked).
void saveCheckpoint(const std::filesystem::path& path, const Module& model, const AdamW& optimizer,
                    const TrainState& state);
// Restores weights, optimizer moments and step counts, and returns the train state. Errors name the file and
// what is missing or wrong (truncated, checksum mismatch, non-finite values, not a checkpoint); on an error the
// model and the optimizer are left as they were.
TrainState loadCheckpoint(const std::filesystem::path& path, Module& model, AdamW& optimizer);

// Checks a checkpoint without a model: readable, checksum (when it has one), the checkpoint format, train.step,
// and finite values in every floating-point tensor. Throws endodepth::Error naming the file and the problem.
void verifyCheckpoint(const std::filesystem::path& path);

// True when a weight file's metadata is that of a gradient file written by `endodepth grad` (same tensor names
// as weights, so it would otherwise load silently as weights).
bool looksLikeGradientFile(const std::map<std::string, std::string>& metadata);

// `--resume ARG`: ARG is a run folder (its checkpoints are tried newest first) or one checkpoint file. `load`
// loads one candidate into the caller's model and state and throws endodepth::Error when the file is bad.
struct ResumeChoice {
  std::filesystem::path checkpoint;                                    // the one loaded
  std::vector<std::pair<std::filesystem::path, std::string>> skipped;  // newer ones that failed, and why
};
// Throws, naming `flag` and ARG: a folder without checkpoints; a folder whose checkpoints all fail (each
// listed with its reason); a bad file (with, when its folder holds one, the newest checkpoint that loads).
ResumeChoice resumeNewestValid(const std::filesystem::path& arg,
                               const std::function<void(const std::filesystem::path&)>& load,
                               const std::string& flag = "--resume");

// A run folder's checkpoints: ckpt_<step>.safetensors, keeping the last `keep_last`, plus best.safetensors
// whenever save() is given a better (lower) metric.
class CheckpointKeeper {
 public:
  CheckpointKeeper(std::filesystem::path dir, int keep_last);
  // Writes the checkpoint for state.step, prunes old ones; a `metric` (lower is better) below state.best_metric
  // updates state and best.safetensors.
  std::filesystem::path save(const Module& model, const AdamW& optimizer, TrainState& state,
                             std::optional<double> metric = std::nullopt);
  // The checkpoint with the highest step in the folder, if any.
  std::optional<std::filesystem::path> latest() const;
  // The checkpoint with the highest step that passes verifyCheckpoint, if any.
  std::optional<std::filesystem::path> latestValid() const;
  std::vector<std::filesystem::path> list() const;  // by step, ascending

 private:
  std::filesystem::path dir_;
  int keep_last_;
};

}  // namespace endodepth::nets
