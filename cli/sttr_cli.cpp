#include "cli/sttr_cli.h"

#include <fmt/core.h>

#include "data/image_io.h"
#include "eval/predict.h"
#include "runtime/error.h"
#include "runtime/ops_attention.h"

namespace endodepth::cli {

StereoPair readSttrPair(const std::string& left, const std::string& right) {
  StereoPair p;
  p.left = data::readRgb8(left, "left image", true);
  p.right = data::readRgb8(right, "right image", true);
  if (p.left.size() != p.right.size()) {
    throw Error(
        fmt::format("--left {} is {}x{} but --right {} is {}x{} (width x height): the views must have "
                    "the same size",
                    left, p.left.cols, p.left.rows, right, p.right.cols, p.right.rows));
  }
  try {
    nets::checkSttrInputSize(p.left.rows, p.left.cols, p.right.rows, p.right.cols);
  } catch (const Error& e) {
    throw Error(fmt::format("--left {}: {}", left, e.what()));
  }
  return p;
}

std::pair<Tensor, Tensor> sttrInputs(const StereoPair& pair) {
  return {nets::sttrNormalizeImages({eval::imageBytes(pair.left)}, pair.left.rows, pair.left.cols),
          nets::sttrNormalizeImages({eval::imageBytes(pair.right)}, pair.right.rows, pair.right.cols)};
}

void addModelFlag(CLI::App& cmd, std::string& model) {
  cmd.add_option("--model", model, "Network (only sttr-light)")->capture_default_str();
}

void checkModelName(const std::string& model) {
  if (model != "sttr-light")
    throw Error(fmt::format("--model {}: unknown model (available: sttr-light)", model));
}

void addAttentionProbsFlag(CLI::App& cmd, std::string& value) {
  cmd.add_option("--attention-probs", value,
                 "What the attention's backward works from: recompute (the probabilities are recomputed, "
                 "0.40 GB less at 256x512) or keep (kept from the forward, ~10% faster; the same bits)")
      ->check(CLI::IsMember({"recompute", "keep"}))
      ->capture_default_str();
}

void applyAttentionProbsFlag(const std::string& value) {
  setAttentionRecompute(value != "keep");
}

}  // namespace endodepth::cli
