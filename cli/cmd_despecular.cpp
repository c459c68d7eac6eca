// `endodepth despecular`: one image through the specularity-removal stage (specular/stage.h).

#include <fmt/core.h>

#include <cmath>
#include <opencv2/core.hpp>

#include "cli/common.h"
#include "data/fs.h"
#include "data/image_io.h"
#include "runtime/autograd.h"
#include "runtime/context.h"
#include "runtime/error.h"
#include "specular/net.h"
#include "specular/stage.h"

namespace endodepth::cli {

void addDespecularFlags(CLI::App& app, specular::StageConfig& flags) {
  app.add_option(
         "--despecular", flags.method,
         "Specularity removal applied to both views: none, classical (OpenCV detection + inpainting) or "
         "net (two-stage network, --despecular-weights or the shipped one)")
      ->check(CLI::IsMember({"none", "classical", "net"}))
      ->capture_default_str();
  app.add_option("--despecular-weights", flags.weights,
                 "Weights of the specularity network (written by `endodepth despecular-train`; default: the "
                 "shipped models/specular-net.safetensors)");
}

using specular::DespecularMethod;

namespace {

struct DespecularCmdOptions {
  DeviceFlags dev;
  std::string method = "classical";
  std::string in, out, mask_out, weights;
  specular::HighlightParams p;
  std::string inpaint = "telea";
};

void runDespecular(DespecularCmdOptions& o) {
  const specular::DespecularMethod method = specular::parseDespecularMethod(o.method);
  if (method == specular::DespecularMethod::Net && o.weights.empty()) {
    o.weights = specular::shippedSpecularWeights().string();
  }
  o.p.inpaint = o.inpaint == "ns" ? specular::HighlightParams::Inpaint::NavierStokes
                                  : specular::HighlightParams::Inpaint::Telea;
  data::refuseOverwrite(o.out, "--out", {{o.in, "--in"}, {o.weights, "--weights"}});
  if (!o.mask_out.empty())
    data::refuseOverwrite(o.mask_out, "--mask-out",
                          {{o.in, "--in"}, {o.weights, "--weights"}, {o.out, "--out"}});
  const cv::Mat img = data::readRgb8(o.in, "input image");
  if (method == specular::DespecularMethod::Net) {
    applyDeviceFlags(o.dev);
    const auto& d = Context::global().device();
    fmt::print("despecular: network {} on [{}] {}\n", o.weights, d.id(), d.name);
  }
  const specular::Despecularizer stage(method, o.weights, o.p);
  cv::Mat mask;
  const cv::Mat out = stage.apply(img, &mask);
  data::writeImage8(o.out, out);
  if (!o.mask_out.empty()) data::writeImage8(o.mask_out, mask);
  const int n = cv::countNonZero(mask);
  fmt::print("despecular ({}): {}x{}, {} highlight pixels ({:.2f}%) -> {}{}\n", o.method, img.cols, img.rows,
             n, 100.0 * n / static_cast<double>(mask.total()), o.out,
             o.mask_out.empty() ? "" : ", mask " + o.mask_out);
  if (method == specular::DespecularMethod::Net) printProfileIfEnabled(o.dev);
}

}  // namespace

void registerDespecular(CLI::App& app) {
  static DespecularCmdOptions o;
  auto* cmd = app.add_subcommand(
      "despecular",
      "Remove specular highlights from an image: classical (detection + inpainting) or the network");
  cmd->add_option("--method", o.method, "classical or net")
      ->check(CLI::IsMember({"classical", "net", "none"}))
      ->capture_default_str();
  cmd->add_option("--in", o.in, "Input image (RGB; PNG, JPG, ...)")->required();
  cmd->add_option("--out", o.out, "Output image (format from the extension)")->required();
  cmd->add_option("--mask-out", o.mask_out, "Write the highlight mask here (255 = highlight)");
  cmd->add_option("--weights", o.weights,
                  "Network weights (method net), from `endodepth despecular-train` (default: the shipped "
                  "models/specular-net.safetensors)");
  addDeviceFlags(*cmd, o.dev);
  auto* g = cmd->add_option_group("classical", "Thresholds of the classical detector (docs/specular.md)");
  g->add_option("--abs-threshold", o.p.abs_threshold, "Absolute grey threshold T_abs")->capture_default_str();
  g->add_option("--rel-excess", o.p.rel_min_excess,
                "Relative test: grey levels above the median-filtered image")
      ->capture_default_str();
  g->add_option("--rel-ratio", o.p.rel_ratio, "Relative test: grey / median-filtered grey")
      ->capture_default_str();
  g->add_option("--whiteness", o.p.rel_whiteness, "Relative test: smallest / largest channel excess")
      ->capture_default_str();
  g->add_option("--min-area", o.p.min_area, "Smallest region kept (pixels)")->capture_default_str();
  g->add_option("--min-contour-gradient", o.p.min_contour_gradient,
                "Smallest mean gradient on a region's contour")
      ->capture_default_str();
  g->add_option("--dilation", o.p.dilation, "Mask dilation before inpainting (pixels)")
      ->capture_default_str();
  g->add_option("--inpaint", o.inpaint, "telea or ns (Navier-Stokes)")
      ->check(CLI::IsMember({"telea", "ns"}))
      ->capture_default_str();
  g->add_option("--inpaint-radius", o.p.inpaint_radius, "Inpainting radius (pixels)")->capture_default_str();
  cmd->callback([] { runDespecular(o); });
}

}  // namespace endodepth::cli
