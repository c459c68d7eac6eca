// Options shared by every subcommand, and the helpers the subcommands use.
#pragma once

#include <CLI/CLI.hpp>
#include <string>

namespace endodepth::cli {

struct DeviceFlags {
  std::string device;    // --device; empty = ENDODEPTH_DEVICE or the default
  bool profile = false;  // --profile
};

// Adds --device and --profile to a subcommand.
void addDeviceFlags(CLI::App& app, DeviceFlags& flags);

// Configures the global device context from the flags (call before the first tensor op).
void applyDeviceFlags(const DeviceFlags& flags);

// Prints the per-kernel profile table to stderr when --profile was given.
void printProfileIfEnabled(const DeviceFlags& flags);

// Subcommand registration; each lives in its own cmd_*.cpp.
void registerDevices(CLI::App& app);
void registerSelftest(CLI::App& app);  // cli/cmd_selftest.cpp: the runtime exercised end to end
void registerDemo(CLI::App& app);      // cli/cmd_demo.cpp: synthetic data, training, evaluation (issue 8)
void registerAblation(CLI::App& app);  // cli/cmd_ablation.cpp: the paper's Table 1 ablation (issue 8)
void registerSynth(CLI::App& app);
void registerRectify(CLI::App& app);
void registerLoss(CLI::App& app);
void registerInfer(CLI::App& app);            // cli/cmd_infer.cpp (issue 9)
void registerGrad(CLI::App& app);             // cli/cmd_grad.cpp (issue 9)
void registerInitWeights(CLI::App& app);      // cli/cmd_init_weights.cpp (issue 9)
void registerDespecular(CLI::App& app);       // cli/cmd_despecular.cpp (issue 6)
void registerDespecularTrain(CLI::App& app);  // cli/cmd_despecular_train.cpp (issue 6)
void registerTrain(CLI::App& app);            // cli/cmd_train.cpp (issue 8)
void registerEval(CLI::App& app);             // cli/cmd_eval.cpp (issue 8)
void registerBench(CLI::App& app);            // cli/cmd_bench.cpp (issue 7)

}  // namespace endodepth::cli
