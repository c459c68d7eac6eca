// `endodepth init-weights --model sttr-light --seed S --out W.safetensors`: reproducible official-style
// random weights (nets/sttr.h initSttrWeights; the same values as tests/reference/gen_sttr.py's
// sttr_init(S)).
#include <fmt/core.h>

#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>

#include "cli/common.h"
#include "cli/sttr_cli.h"

namespace endodepth::cli {
namespace {

struct InitOptions {
  std::string model = "sttr-light", out;
  std::uint64_t seed = 0;
  DeviceFlags device;
};

void runInitWeights(const InitOptions& o) {
  checkModelName(o.model);
  applyDeviceFlags(o.device);
  nets::Initializer init(o.seed);
  nets::SttrLight model(init);
  nets::initSttrWeights(model, o.seed);
  nets::saveSttrWeights(model, o.out, {{"seed", std::to_string(o.seed)}});
  nlohmann::json j;
  j["model"] = o.model;
  j["seed"] = o.seed;
  j["parameters"] = model.parameterCount();
  j["tensors"] = model.namedParameters().size();
  j["out"] = o.out;
  fmt::print("{}\n", j.dump());
}

}  // namespace

void registerInitWeights(CLI::App& app) {
  static InitOptions o;
  auto* cmd = app.add_subcommand(
      "init-weights", "Seeded official-style random weights for a model (.safetensors, official names)");
  addModelFlag(*cmd, o.model);
  cmd->add_option("--seed", o.seed, "Seed of the counter-based generator")->capture_default_str();
  cmd->add_option("--out", o.out, "Output weight file (.safetensors)")->required();
  addDeviceFlags(*cmd, o.device);
  cmd->callback([] { runInitWeights(o); });
}

}  // namespace endodepth::cli
