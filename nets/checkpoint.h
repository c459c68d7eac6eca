// Training checkpoints: weights + optimizer state + step + RNG state in one safetensors file, written atomically
// (temporary file + rename), so a process killed while writing leaves the previous checkpoint intact. A checkpoint
// is also a weight file: its parameters carry their plain names and the optimizer state lives under reserved
// "__optim__/" names that weight loading ignores.
#pragma once

#include <cstdint>
#include <filesystem>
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
// what is missing or wrong.
TrainState loadCheckpoint(const std::filesystem::path& path, Module& model, AdamW& optimizer);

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
  std::vector<std::filesystem::path> list() const;  // by step, ascending

 private:
  std::filesystem::path dir_;
  int keep_last_;
};

}  // namespace endodepth::nets
