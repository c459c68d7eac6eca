// `endodepth export-weights --in FILE --out W.safetensors`: the STTR-light weights of a training checkpoint
// (or of any weight file) as a plain weight file: official names, no optimizer state, loadable in the official
// PyTorch model with load_state_dict(strict=True) (nets/sttr.h saveSttrWeights). This is how a run's
// best.safetensors, a checkpoint, becomes a weight file to ship.
#include <fmt/core.h>

#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <string>

#include "cli/common.h"
#include "cli/sttr_cli.h"
#include "data/fs.h"
#include "runtime/safetensors.h"

namespace endodepth::cli {
namespace {

struct ExportOptions {
  std::string in, out;
  DeviceFlags device;
};

void runExportWeights(const ExportOptions& o) {
  data::refuseOverwrite(o.out, "--out", {{o.in, "--in"}});
  applyDeviceFlags(o.device);
  const auto model = nets::loadSttrModel(o.in);  // verifies the checksum, refuses non-finite values
  std::map<std::string, std::string> meta{{"exported_from", std::filesystem::path(o.in).filename().string()}};
  const SafetensorsFile src = readSafetensors(o.in);
  if (const auto it = src.metadata.find("train.step"); it != src.metadata.end())
    meta["train.step"] = it->second;
  nets::saveSttrWeights(*model, o.out, meta);
  nlohmann::json j;
  j["in"] = o.in;
  j["out"] = o.out;
  j["parameters"] = model->parameterCount();
  j["tensors"] = model->namedParameters().size();
  if (meta.count("train.step")) j["train_step"] = meta["train.step"];
  fmt::print("{}\n", j.dump());
}

}  // namespace

void registerExportWeights(CLI::App& app) {
  static ExportOptions o;
  auto* cmd =
      app.add_subcommand("export-weights",
                         "The STTR-light weights of a checkpoint (or weight file) as a plain weight file "
                         "(.safetensors, official names, no optimizer state)");
  cmd->add_option("--in", o.in, "Checkpoint or weight file (.safetensors)")->required();
  cmd->add_option("--out", o.out, "Output weight file (.safetensors)")->required();
  addDeviceFlags(*cmd, o.device);
  cmd->callback([] { runExportWeights(o); });
}

}  // namespace endodepth::cli
