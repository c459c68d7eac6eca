// `endodepth despecular` and the reusable specularity-removal stage (cli/cmd_despecular.h).
#include "cli/cmd_despecular.h"

#include <fmt/core.h>

#include <cmath>
#include <opencv2/core.hpp>

#include "cli/common.h"
#include "data/image_io.h"
#include "runtime/autograd.h"
#include "runtime/context.h"
#include "runtime/error.h"

namespace endodepth::cli {

DespecularMethod parseDespecularMethod(const std::string& name) {
  if (name == "none") return DespecularMethod::None;
  if (name == "classical") return DespecularMethod::Classical;
  if (name == "net") return DespecularMethod::Net;
  throw Error(fmt::format("unknown specularity-removal method '{}' (choose none, classical or net)", name));
}

std::string despecularMethodName(DespecularMethod m) {
  switch (m) {
    case DespecularMethod::None:
      return "none";
    case DespecularMethod::Classical:
      return "classical";
    case DespecularMethod::Net:
      return "net";
  }
  return "?";
}

void addDespecularFlags(CLI::App& app, DespecularFlags& flags) {
  app.add_option(
         "--despecular", flags.method,
         "Specularity removal applied to both views: none, classical (OpenCV detection + inpainting) or "
         "net (two-stage network, needs --despecular-weights)")
      ->check(CLI::IsMember({"none", "classical", "net"}))
      ->capture_default_str();
  app.add_option("--despecular-weights", flags.weights,
                 "Weights of the specularity network (written by `endodepth despecular-train`)");
}

std::vector<float> rgbToNetInput(const std::vector<cv::Mat>& images) {
  if (images.empty()) throw Error("rgbToNetInput: no image");
  const int h = images[0].rows, w = images[0].cols;
  const std::size_t plane = static_cast<std::size_t>(h) * static_cast<std::size_t>(w);
  std::vector<float> out(images.size() * 3 * plane);
  for (std::size_t n = 0; n < images.size(); ++n) {
    const cv::Mat& im = images[n];
    if (im.type() != CV_8UC3 || im.rows != h || im.cols != w) {
      throw Error(fmt::format("rgbToNetInput: image {} must be CV_8UC3 of {}x{}", n, w, h));
    }
    float* base = out.data() + n * 3 * plane;
    for (int y = 0; y < h; ++y) {
      const auto* p = im.ptr<cv::Vec3b>(y);
      for (int x = 0; x < w; ++x) {
        const std::size_t i =
            static_cast<std::size_t>(y) * static_cast<std::size_t>(w) + static_cast<std::size_t>(x);
        for (int c = 0; c < 3; ++c) base[static_cast<std::size_t>(c) * plane + i] = p[x][c] / 127.5f - 1.0f;
      }
    }
  }
  return out;
}

std::vector<float> masksToNet(const std::vector<cv::Mat>& masks) {
  if (masks.empty()) throw Error("masksToNet: no mask");
  const int h = masks[0].rows, w = masks[0].cols;
  const std::size_t plane = static_cast<std::size_t>(h) * static_cast<std::size_t>(w);
  std::vector<float> out(masks.size() * plane);
  for (std::size_t n = 0; n < masks.size(); ++n) {
    const cv::Mat& m = masks[n];
    if (m.type() != CV_8UC1 || m.rows != h || m.cols != w) {
      throw Error(fmt::format("masksToNet: mask {} must be CV_8UC1 of {}x{}", n, w, h));
    }
    for (int y = 0; y < h; ++y) {
      const auto* p = m.ptr<std::uint8_t>(y);
      for (int x = 0; x < w; ++x) {
        out[n * plane + static_cast<std::size_t>(y) * static_cast<std::size_t>(w) +
            static_cast<std::size_t>(x)] = p[x] != 0 ? 1.0f : 0.0f;
      }
    }
  }
  return out;
}

cv::Mat netOutputToRgb(const std::vector<float>& data, int n, int h, int w) {
  const std::size_t plane = static_cast<std::size_t>(h) * static_cast<std::size_t>(w);
  const float* base = data.data() + static_cast<std::size_t>(n) * 3 * plane;
  cv::Mat out(h, w, CV_8UC3);
  for (int y = 0; y < h; ++y) {
    auto* p = out.ptr<cv::Vec3b>(y);
    for (int x = 0; x < w; ++x) {
      const std::size_t i =
          static_cast<std::size_t>(y) * static_cast<std::size_t>(w) + static_cast<std::size_t>(x);
      for (int c = 0; c < 3; ++c) {
        p[x][c] = cv::saturate_cast<std::uint8_t>(
            std::lround((base[static_cast<std::size_t>(c) * plane + i] + 1.0f) * 127.5f));
      }
    }
  }
  return out;
}

cv::Mat netProbabilityToMask(const std::vector<float>& data, int n, int h, int w) {
  const std::size_t plane = static_cast<std::size_t>(h) * static_cast<std::size_t>(w);
  const float* base = data.data() + static_cast<std::size_t>(n) * plane;
  cv::Mat out(h, w, CV_8UC1);
  for (int y = 0; y < h; ++y) {
    auto* p = out.ptr<std::uint8_t>(y);
    for (int x = 0; x < w; ++x) {
      p[x] =
          base[static_cast<std::size_t>(y) * static_cast<std::size_t>(w) + static_cast<std::size_t>(x)] > 0.5f
              ? 255
              : 0;
    }
  }
  return out;
}

namespace {

cv::Mat runNet(const cv::Mat& rgb, const nets::SpecularNet& net, cv::Mat* mask_out) {
  const int m = net.multiple();
  const int ph = (m - rgb.rows % m) % m, pw = (m - rgb.cols % m) % m;
  cv::Mat padded;
  // Reflection needs the image to be larger than the pad; replicate covers tiny images.
  const int border = (ph < rgb.rows && pw < rgb.cols) ? cv::BORDER_REFLECT_101 : cv::BORDER_REPLICATE;
  cv::copyMakeBorder(rgb, padded, 0, ph, 0, pw, border);
  const int H = padded.rows, W = padded.cols;
  NoGradGuard ng;
  const Tensor x = Tensor::fromHost(rgbToNetInput({padded}), {1, 3, H, W});
  const nets::SpecularNet::Output o = net.forward(x);
  const cv::Rect roi(0, 0, rgb.cols, rgb.rows);
  if (mask_out != nullptr) *mask_out = netProbabilityToMask(o.mask.toHost(), 0, H, W)(roi).clone();
  return netOutputToRgb(o.restored.toHost(), 0, H, W)(roi).clone();
}

}  // namespace

cv::Mat despecular(const cv::Mat& rgb, DespecularMethod method, const nets::SpecularNet* net,
                   cv::Mat* mask_out, const data::HighlightParams& params) {
  if (rgb.empty() || rgb.type() != CV_8UC3) throw Error("despecular: expected a non-empty 8-bit RGB image");
  switch (method) {
    case DespecularMethod::None:
      if (mask_out != nullptr) *mask_out = cv::Mat(rgb.size(), CV_8UC1, cv::Scalar(0));
      return rgb.clone();
    case DespecularMethod::Classical:
      return data::removeHighlightsClassical(rgb, params, mask_out);
    case DespecularMethod::Net:
      if (net == nullptr) throw Error("despecular: method net needs a loaded network (--weights)");
      return runNet(rgb, *net, mask_out);
  }
  throw Error("despecular: bad method");
}

Despecularizer::Despecularizer(DespecularMethod method, const std::filesystem::path& weights,
                               const data::HighlightParams& params)
    : method_(method), params_(params) {
  params_.validate();
  if (method_ == DespecularMethod::Net) {
    if (weights.empty())
      throw Error("specularity removal 'net' needs a weights file (--weights / --despecular-weights)");
    net_ = nets::loadSpecularNet(weights);
    net_->eval();
  }
}

Despecularizer::Despecularizer(const DespecularFlags& flags)
    : Despecularizer(parseDespecularMethod(flags.method), flags.weights) {}

cv::Mat Despecularizer::apply(const cv::Mat& rgb, cv::Mat* mask_out) const {
  return despecular(rgb, method_, net_.get(), mask_out, params_);
}

namespace {

struct DespecularCmdOptions {
  DeviceFlags dev;
  std::string method = "classical";
  std::string in, out, mask_out, weights;
  data::HighlightParams p;
  std::string inpaint = "telea";
};

void runDespecular(DespecularCmdOptions& o) {
  const DespecularMethod method = parseDespecularMethod(o.method);
  if (method == DespecularMethod::Net && o.weights.empty()) {
    throw Error("despecular --method net needs --weights (a file written by `endodepth despecular-train`)");
  }
  o.p.inpaint = o.inpaint == "ns" ? data::HighlightParams::Inpaint::NavierStokes
                                  : data::HighlightParams::Inpaint::Telea;
  const cv::Mat img = data::readRgb8(o.in, "input image");
  if (method == DespecularMethod::Net) {
    applyDeviceFlags(o.dev);
    const auto& d = Context::global().device();
    fmt::print("despecular: network {} on [{}] {}\n", o.weights, d.id(), d.name);
  }
  const Despecularizer stage(method, o.weights, o.p);
  cv::Mat mask;
  const cv::Mat out = stage.apply(img, &mask);
  data::writeImage8(o.out, out);
  if (!o.mask_out.empty()) data::writeImage8(o.mask_out, mask);
  const int n = cv::countNonZero(mask);
  fmt::print("despecular ({}): {}x{}, {} highlight pixels ({:.2f}%) -> {}{}\n", o.method, img.cols, img.rows,
             n, 100.0 * n / static_cast<double>(mask.total()), o.out,
             o.mask_out.empty() ? "" : ", mask " + o.mask_out);
  if (method == DespecularMethod::Net) printProfileIfEnabled(o.dev);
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
  cmd->add_option("--weights", o.weights, "Network weights (method net), from `endodepth despecular-train`");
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
