// The specularity-removal stage (specular/stage.h).
#include "specular/stage.h"

#include <fmt/core.h>

#include <cmath>
#include <opencv2/core.hpp>

#include "runtime/autograd.h"
#include "runtime/error.h"

namespace endodepth::specular {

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

cv::Mat runNet(const cv::Mat& rgb, const SpecularNet& net, cv::Mat* mask_out) {
  const int m = net.multiple();
  const int ph = (m - rgb.rows % m) % m, pw = (m - rgb.cols % m) % m;
  cv::Mat padded;
  // Reflection needs the image to be larger than the pad; replicate covers tiny images.
  const int border = (ph < rgb.rows && pw < rgb.cols) ? cv::BORDER_REFLECT_101 : cv::BORDER_REPLICATE;
  cv::copyMakeBorder(rgb, padded, 0, ph, 0, pw, border);
  const int H = padded.rows, W = padded.cols;
  NoGradGuard ng;
  const Tensor x = Tensor::fromHost(rgbToNetInput({padded}), {1, 3, H, W});
  const SpecularNet::Output o = net.forward(x);
  const cv::Rect roi(0, 0, rgb.cols, rgb.rows);
  if (mask_out != nullptr) *mask_out = netProbabilityToMask(o.mask.toHost(), 0, H, W)(roi).clone();
  return netOutputToRgb(o.restored.toHost(), 0, H, W)(roi).clone();
}

}  // namespace

cv::Mat despecular(const cv::Mat& rgb, DespecularMethod method, const SpecularNet* net, cv::Mat* mask_out,
                   const HighlightParams& params) {
  if (rgb.empty() || rgb.type() != CV_8UC3) throw Error("despecular: expected a non-empty 8-bit RGB image");
  switch (method) {
    case DespecularMethod::None:
      if (mask_out != nullptr) *mask_out = cv::Mat(rgb.size(), CV_8UC1, cv::Scalar(0));
      return rgb.clone();
    case DespecularMethod::Classical:
      return removeHighlightsClassical(rgb, params, mask_out);
    case DespecularMethod::Net:
      if (net == nullptr) throw Error("despecular: method net needs a loaded network (--weights)");
      return runNet(rgb, *net, mask_out);
  }
  throw Error("despecular: bad method");
}

Despecularizer::Despecularizer(DespecularMethod method, const std::filesystem::path& weights,
                               const HighlightParams& params)
    : method_(method), params_(params) {
  params_.validate();
  if (method_ == DespecularMethod::Net) {
    net_ = loadSpecularNet(weights.empty() ? shippedSpecularWeights() : weights);
    net_->eval();
  }
}

Despecularizer::Despecularizer(const StageConfig& config)
    : Despecularizer(parseDespecularMethod(config.method), config.weights) {}

cv::Mat Despecularizer::apply(const cv::Mat& rgb, cv::Mat* mask_out) const {
  return despecular(rgb, method_, net_.get(), mask_out, params_);
}

}  // namespace endodepth::specular
