// `endodepth devices`: what OpenCL sees.
#include <fmt/core.h>

#include "cli/common.h"
#include "runtime/device.h"

namespace endodepth::cli {

void registerDevices(CLI::App& app) {
  auto* cmd =
      app.add_subcommand("devices", "List the OpenCL platforms and devices, and which one would be chosen");
  static std::string spec;  // lives as long as the app; each subcommand is registered once
  cmd->add_option("--device", spec,
                  "Also show which device this choice selects (cpu, gpu, pocl, nvidia or P:D)");
  cmd->callback([] {
    const auto devices = listDevices();
    const std::string eff = effectiveDeviceSpec(spec);
    const DeviceInfo& chosen = selectFrom(devices, eff);  // a bad choice fails before anything is printed
    fmt::print("{}", formatDeviceTable(devices));
    fmt::print("selected: [{}] {}{}\n", chosen.id(), chosen.name,
               eff.empty() ? " (default: first GPU, else first device)" : fmt::format(" (device '{}')", eff));
  });
}

}  // namespace endodepth::cli
