#include "cli/common.h"

#include <fmt/core.h>

#include <cstdio>

#include "runtime/error.h"

#include "runtime/context.h"

namespace endodepth::cli {

void addDeviceFlags(CLI::App& app, DeviceFlags& flags) {
  app.add_option(
      "--device", flags.device,
      "OpenCL device: cpu, gpu, pocl, nvidia or P:D (see `endodepth devices`); default: $ENDODEPTH_DEVICE, "
      "else the first GPU, else the first device");
  app.add_flag("--profile", flags.profile, "Print per-kernel device times (from OpenCL events) at the end");
}

void applyDeviceFlags(const DeviceFlags& flags) {
  Context::configure(ContextOptions{flags.device, flags.profile});
}

void printProfileIfEnabled(const DeviceFlags& flags) {
  if (!flags.profile) return;
  auto& ctx = Context::global();
  ctx.finish();
  fmt::print(stderr, "\nper-kernel profile on {}:\n{}", ctx.device().name, ctx.profiler().report());
}

std::pair<int, int> parseHxW(const std::string& text, const std::string& flag) {
  int h = 0, w = 0;
  char x = 0, extra = 0;
  if (std::sscanf(text.c_str(), "%d%c%d%c", &h, &x, &w, &extra) != 3 || (x != 'x' && x != 'X') || h < 0 ||
      w < 0) {
    throw Error(fmt::format("{} must look like HxW (e.g. 256x512), got '{}'", flag, text));
  }
  return {h, w};
}

}  // namespace endodepth::cli
