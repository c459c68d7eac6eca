// Specularity removal as a pipeline stage, for every command that reads images: `despecular`,
// `despecular-train`, and `infer` / `train` / `eval` with `--despecular none|classical|net` (applied to both
// views). Usage:
//
//   #include "specular/stage.h"
//   specular::StageConfig config{"classical"};        // cli: --despecular, --despecular-weights
//   ...                                               // after Context::configure (the device)
//   const specular::Despecularizer stage(config);     // loads the network once (method net)
//   sample.left = stage.apply(sample.left);           // cv::Mat CV_8UC3 RGB in, same size/type out
//   sample.right = stage.apply(sample.right);
//
// or, for one image, `cv::Mat despecular(rgb, method, net, &mask)`. `none` returns the input; `classical` is the
// OpenCV detector + inpainting (specular/classical.h, host only, no device needed); `net` runs the two-stage network
// (specular/net.h) on the configured OpenCL device (Context::configure first). docs/specular.md describes both.
#pragma once

#include <filesystem>
#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "runtime/tensor.h"
#include "specular/classical.h"
#include "specular/net.h"

namespace endodepth::specular {

enum class DespecularMethod { None, Classical, Net };

// "none", "classical", "net"; throws endodepth::Error listing the choices otherwise.
DespecularMethod parseDespecularMethod(const std::string& name);
std::string despecularMethodName(DespecularMethod method);

// Which method, and the network's weights for method net (the commands' --despecular / --despecular-weights).
struct StageConfig {
  std::string method = "none";  // none | classical | net
  std::string weights;          // a file written by despecular-train (method net)
};

// One image: CV_8UC3 RGB in, restored CV_8UC3 RGB out (same size). `net` is required for Net (throws otherwise).
// `mask_out` (optional) receives the highlight mask, CV_8UC1 255 = highlight (None: all zero; Net: probability
// > 0.5). Any image size: the network input is padded by reflection to a multiple of net->multiple().
cv::Mat despecular(const cv::Mat& rgb, DespecularMethod method, const SpecularNet* net,
                   cv::Mat* mask_out = nullptr, const HighlightParams& params = {});

// The stage with its network loaded once (reused for every frame).
class Despecularizer {
 public:
  // Net needs `weights` (a file written by despecular-train); throws naming the file when it cannot be loaded.
  explicit Despecularizer(DespecularMethod method, const std::filesystem::path& weights = {},
                          const HighlightParams& params = {});
  explicit Despecularizer(const StageConfig& config);
  cv::Mat apply(const cv::Mat& rgb, cv::Mat* mask_out = nullptr) const;
  DespecularMethod method() const { return method_; }
  bool enabled() const { return method_ != DespecularMethod::None; }

 private:
  DespecularMethod method_;
  HighlightParams params_;
  std::shared_ptr<SpecularNet> net_;
};

// --- conversions shared with the trainer ---------------------------------------------------------------------
// Stacks CV_8UC3 RGB images of one size into [N, 3, H, W] with values RGB / 127.5 - 1.
std::vector<float> rgbToNetInput(const std::vector<cv::Mat>& images);
// Stacks CV_8UC1 masks (non-zero = 1) into [N, 1, H, W].
std::vector<float> masksToNet(const std::vector<cv::Mat>& masks);
// Image n of a [N, 3, H, W] host array in [-1, 1] back to CV_8UC3 RGB (rounded, saturated).
cv::Mat netOutputToRgb(const std::vector<float>& data, int n, int h, int w);
// Image n of a [N, 1, H, W] probability array to a CV_8UC1 mask (255 where p > 0.5).
cv::Mat netProbabilityToMask(const std::vector<float>& data, int n, int h, int w);

}  // namespace endodepth::specular
