#include "cli/common.h"

#include <fmt/core.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>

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
  Context::global();  // opens the device now: a bad --device is an error before any output exists
}

void printProfileIfEnabled(const DeviceFlags& flags) {
  if (!flags.profile) return;
  auto& ctx = Context::global();
  ctx.finish();
  fmt::print(stderr, "\nper-kernel profile on {}:\n{}", ctx.device().name, ctx.profiler().report());
}

namespace {

// The text as a finite double, or nothing.
bool parseNumber(const std::string& text, double& v) {
  char* end = nullptr;
  v = std::strtod(text.c_str(), &end);
  return end != text.c_str() && *end == '\0' && std::isfinite(v);
}

}  // namespace

const CLI::Validator Positive(
    [](std::string& text) -> std::string {
      double v = 0;
      if (!parseNumber(text, v)) return fmt::format("'{}' is not a number", text);
      return v > 0 ? std::string() : fmt::format("must be greater than 0, got {}", text);
    },
    "POSITIVE");

const CLI::Validator NonNegative(
    [](std::string& text) -> std::string {
      double v = 0;
      if (!parseNumber(text, v)) return fmt::format("'{}' is not a number", text);
      return v >= 0 ? std::string() : fmt::format("must not be negative, got {}", text);
    },
    "NONNEGATIVE");

void checkUnsignedOptions(CLI::App& app) {
  for (CLI::Option* opt : app.get_options()) {
    if (opt->get_type_name().rfind("UINT", 0) == 0) opt->check(NonNegative);
  }
  for (CLI::App* sub : app.get_subcommands([](const CLI::App*) { return true; })) checkUnsignedOptions(*sub);
}

std::size_t parseByteSize(const std::string& text, const std::string& flag) {
  const auto bad = [&](const std::string& why) {
    return Error(fmt::format("{} '{}': {} (a byte count such as 1.5G, 800M or 0)", flag, text, why));
  };
  std::size_t digits = 0;
  while (digits < text.size() &&
         (std::isdigit(static_cast<unsigned char>(text[digits])) || text[digits] == '.'))
    ++digits;
  if (digits == 0 || std::count(text.begin(), text.begin() + static_cast<std::ptrdiff_t>(digits), '.') > 1)
    throw bad("not a number");
  std::string unit = text.substr(digits);
  std::transform(unit.begin(), unit.end(), unit.begin(), [](unsigned char c) { return std::tolower(c); });
  if (unit.size() > 1 && (unit.substr(1) == "b" || unit.substr(1) == "ib")) unit = unit.substr(0, 1);
  double shift = 0;
  if (unit.empty() || unit == "b") {
    shift = 0;
  } else if (unit == "k") {
    shift = 10;
  } else if (unit == "m") {
    shift = 20;
  } else if (unit == "g") {
    shift = 30;
  } else if (unit == "t") {
    shift = 40;
  } else {
    throw bad(fmt::format("unknown unit '{}'", text.substr(digits)));
  }
  const double bytes =
      std::ldexp(std::strtod(text.substr(0, digits).c_str(), nullptr), static_cast<int>(shift));
  if (!std::isfinite(bytes) || bytes >= 0x1p62) throw bad("too large");
  return static_cast<std::size_t>(std::llround(bytes));
}

void addMemoryBudgetFlag(CLI::App& app, std::string& text) {
  app.add_option("--memory-budget", text,
                 "Device memory for STTR-light inference (binary units: 1.5G = 1.5 x 2^30 bytes; 0 = no "
                 "chunking). The transformer runs over chunks of rows and the context adjustment layer over "
                 "tiles so that they fit; the results are the same at any budget")
      ->capture_default_str();
}

nets::SttrInferOptions memoryBudgetOf(const std::string& text) {
  nets::SttrInferOptions o;
  o.memory_budget = parseByteSize(text, "--memory-budget");
  return o;
}

cv::Vec3b parseRgb(const std::string& text, const std::string& flag) {
  int r = -1, g = -1, b = -1;
  char c1 = 0, c2 = 0, extra = 0;
  if (std::sscanf(text.c_str(), "%d%c%d%c%d%c", &r, &c1, &g, &c2, &b, &extra) != 5 || c1 != ',' ||
      c2 != ',' || r < 0 || g < 0 || b < 0 || r > 255 || g > 255 || b > 255) {
    throw Error(fmt::format("{} '{}': expected R,G,B with each in 0..255", flag, text));
  }
  return cv::Vec3b(static_cast<std::uint8_t>(r), static_cast<std::uint8_t>(g), static_cast<std::uint8_t>(b));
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
