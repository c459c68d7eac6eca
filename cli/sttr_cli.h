// Helpers shared by the STTR-light commands (infer, grad, init-weights): reading a stereo pair, building the
// model.
#pragma once

#include <CLI/CLI.hpp>
#include <memory>
#include <opencv2/core.hpp>
#include <string>

#include "nets/sttr.h"

namespace endodepth::cli {

struct StereoPair {
  cv::Mat left, right;  // CV_8UC3 RGB
};

// Reads two 8-bit RGB / RGBA / grey images (PNG, JPG, ...) and checks STTR-light's size rules (equal sizes,
// at least 128 x 128); errors name the files.
StereoPair readSttrPair(const std::string& left, const std::string& right);
// The pair as normalised [1, 3, H, W] tensors.
std::pair<Tensor, Tensor> sttrInputs(const StereoPair& pair);
// Adds --model (only "sttr-light") to a subcommand.
void addModelFlag(CLI::App& cmd, std::string& model);
void checkModelName(const std::string& model);
// Adds --attention-probs recompute|keep (train, bench): whether the attention's backward recomputes its
// probabilities or keeps them from the forward (runtime/ops_attention.h, setAttentionRecompute).
void addAttentionProbsFlag(CLI::App& cmd, std::string& value);
void applyAttentionProbsFlag(const std::string& value);

}  // namespace endodepth::cli
