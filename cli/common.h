// Options shared by every subcommand, and the helpers the subcommands use.
#pragma once

#include <CLI/CLI.hpp>
#include <cstddef>
#include <opencv2/core.hpp>
#include <string>
#include <utility>

#include "nets/sttr.h"

namespace endodepth::specular {
struct StageConfig;
}

namespace endodepth::cli {

// Ends the command with `status` and no message (main() catches it): a rank of a data-parallel run whose error
// rank 0 reports.
struct QuietExit {
  int status = 1;
};

struct DeviceFlags {
  std::string device;    // --device; empty = ENDODEPTH_DEVICE or the default
  bool profile = false;  // --profile
};

// Adds --device and --profile to a subcommand.
void addDeviceFlags(CLI::App& app, DeviceFlags& flags);

// Configures the global device context from the flags and opens the device (call before the first tensor op and
// before writing outputs, so that a device that cannot be opened stops the command first).
void applyDeviceFlags(const DeviceFlags& flags);

// Prints the per-kernel profile table to stderr when --profile was given.
void printProfileIfEnabled(const DeviceFlags& flags);

// Adds --despecular none|classical|net and --despecular-weights FILE (cli/cmd_despecular.cpp).
void addDespecularFlags(CLI::App& app, specular::StageConfig& config);

// Validators with plain messages ("must be at least 1"), instead of CLI11's PositiveNumber / NonNegativeNumber,
// whose message prints the range up to the largest double.
extern const CLI::Validator Positive;     // a number > 0
extern const CLI::Validator NonNegative;  // a number >= 0

// Gives every option of unsigned type (CLI11 type name UINT...) in `app` and its subcommands the NonNegative check:
// CLI11 would otherwise read "--seed -1" as 2^64 - 1.
void checkUnsignedOptions(CLI::App& app);

// A byte count: a number with an optional binary unit, K, M, G or T (also KB / KiB ..., any case; 1.5G =
// 1.5 x 2^30), or plain bytes; "0" allowed. Throws naming `flag`.
std::size_t parseByteSize(const std::string& text, const std::string& flag);

// --memory-budget SIZE (nets::SttrInferOptions::memory_budget, default 1.5G; 0 = unchunked) into `text`; parse it
// with memoryBudgetOf.
void addMemoryBudgetFlag(CLI::App& app, std::string& text);
nets::SttrInferOptions memoryBudgetOf(const std::string& text);

// "R,G,B" with each in 0..255 -> the colour (RGB order); throws naming `flag`.
cv::Vec3b parseRgb(const std::string& text, const std::string& flag);

// "HxW" -> (h, w); throws naming `flag`.
std::pair<int, int> parseHxW(const std::string& text, const std::string& flag);

// Subcommand registration; each lives in its own cmd_*.cpp.
void registerDevices(CLI::App& app);
void registerSelftest(CLI::App& app);  // cli/cmd_selftest.cpp: the runtime exercised end to end
void registerDemo(CLI::App& app);      // cli/cmd_demo.cpp: synthetic data, training, evaluation
void registerAblation(CLI::App& app);  // cli/cmd_ablation.cpp: the paper's Table 1 ablation
void registerSynth(CLI::App& app);
void registerRectify(CLI::App& app);
void registerLoss(CLI::App& app);
void registerInfer(CLI::App& app);            // cli/cmd_infer.cpp
void registerGrad(CLI::App& app);             // cli/cmd_grad.cpp
void registerInitWeights(CLI::App& app);      // cli/cmd_init_weights.cpp
void registerExportWeights(CLI::App& app);    // cli/cmd_export_weights.cpp
void registerDespecular(CLI::App& app);       // cli/cmd_despecular.cpp
void registerDespecularTrain(CLI::App& app);  // cli/cmd_despecular_train.cpp
void registerTrain(CLI::App& app);            // cli/cmd_train.cpp
void registerEval(CLI::App& app);             // cli/cmd_eval.cpp
void registerBench(CLI::App& app);            // cli/cmd_bench.cpp
void registerVideo(CLI::App& app);            // cli/cmd_video.cpp
void registerRender(CLI::App& app);           // cli/cmd_render.cpp

}  // namespace endodepth::cli
