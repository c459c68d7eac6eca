// `endodepth loss`: the Oriented Point loss (docs/design.md, "Losses") of a predicted depth map against a GT depth
// map, as one JSON object on stdout; optionally dL_OP/dPRED as a one-channel float image.
#include <fmt/core.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "cli/common.h"
#include "data/fs.h"
#include "data/io_depth.h"
#include "loss/oploss.h"
#include "runtime/error.h"
#include "runtime/tensor.h"

namespace endodepth::cli {
namespace {

struct LossCmdOptions {
  std::string pred, gt, intrinsics, grad;
  float alpha1 = 1.0f, alpha2 = 1.0f, beta = 0.1f;
  double depth_scale = 1.0;
  DeviceFlags device;
};

std::string lowerExtension(const std::string& path) {
  std::string e = data::fs::path(path).extension().string();
  for (auto& c : e) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return e;
}

Intrinsics parseIntrinsics(const std::string& s) {
  std::vector<double> v;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ',')) {
    char* end = nullptr;
    const double d = std::strtod(item.c_str(), &end);
    if (item.empty() || end == item.c_str() || *end != '\0') {
      throw Error(fmt::format("--intrinsics: '{}' is not a number (expected fx,fy,cx,cy in pixels)", item));
    }
    v.push_back(d);
  }
  if (v.size() != 4) {
    throw Error(fmt::format("--intrinsics: expected 4 comma-separated numbers fx,fy,cx,cy, got '{}'", s));
  }
  const Intrinsics K{static_cast<float>(v[0]), static_cast<float>(v[1]), static_cast<float>(v[2]),
                     static_cast<float>(v[3])};
  K.validate("--intrinsics");
  return K;
}

cv::Mat readDepth(const std::string& path, double scale, const char* flag) {
  cv::Mat m;
  try {
    m = data::readFloatMap(path, scale);
  } catch (const std::exception& e) {
    throw Error(fmt::format("{} {}: cannot read the depth map: {}", flag, path, e.what()));
  }
  if (m.empty()) throw Error(fmt::format("{} {}: the depth map is empty", flag, path));
  if (m.type() != CV_32FC1) m.convertTo(m, CV_32F);
  return m.isContinuous() ? m : m.clone();
}

std::vector<float> toVector(const cv::Mat& m) {
  return std::vector<float>(m.ptr<float>(), m.ptr<float>() + m.total());
}

void runLoss(const LossCmdOptions& o) {
  const Intrinsics K = parseIntrinsics(o.intrinsics);
  if (!std::isfinite(o.depth_scale) || o.depth_scale <= 0) {
    throw Error(fmt::format("--depth-scale must be finite and > 0, got {}", o.depth_scale));
  }
  for (const auto& [name, v] :
       {std::pair{"--alpha1", o.alpha1}, {"--alpha2", o.alpha2}, {"--beta", o.beta}}) {
    if (!std::isfinite(v)) throw Error(fmt::format("{} must be finite, got {}", name, v));
  }
  if (!o.grad.empty()) {
    const std::string e = lowerExtension(o.grad);
    if (e != ".pfm" && e != ".exr") {
      throw Error(
          fmt::format("--grad {}: the gradient is written as PFM or EXR; use a .pfm or .exr name", o.grad));
    }
  }
  if (!o.grad.empty()) data::refuseOverwrite(o.grad, "--grad", {{o.pred, "--pred"}, {o.gt, "--gt"}});
  const cv::Mat pred = readDepth(o.pred, o.depth_scale, "--pred");
  const cv::Mat gt = readDepth(o.gt, o.depth_scale, "--gt");
  if (pred.size() != gt.size()) {
    throw Error(fmt::format("size mismatch: --pred {} is {}x{} but --gt {} is {}x{} (width x height)", o.pred,
                            pred.cols, pred.rows, o.gt, gt.cols, gt.rows));
  }
  // A non-finite prediction where the GT is valid would make the loss NaN: say so instead.
  std::size_t bad = 0, valid = 0;
  for (std::size_t i = 0; i < pred.total(); ++i) {
    const float g = gt.ptr<float>()[i];
    if (!std::isfinite(g) || g <= 0) continue;
    ++valid;
    if (!std::isfinite(pred.ptr<float>()[i])) ++bad;
  }
  if (valid == 0) {
    throw Error(fmt::format(
        "--gt {}: no valid pixel (every value is non-finite or <= 0), so the loss is undefined", o.gt));
  }
  if (bad > 0) {
    throw Error(fmt::format("--pred {}: {} non-finite predicted depths at pixels where the GT is valid",
                            o.pred, bad));
  }

  applyDeviceFlags(o.device);
  const Shape shape{pred.rows, pred.cols};
  const Tensor P = Tensor::fromHost(toVector(pred), shape, !o.grad.empty());
  const Tensor G = Tensor::fromHost(toVector(gt), shape);
  const OPLoss l = opLoss(P, G, K, OPLossOptions{o.alpha1, o.alpha2, o.beta});
  const OPLossStats st = opLossStats(l);
  nlohmann::json j;
  j["p2p"] = l.p2p.item();
  j["n2n"] = l.n2n.item();
  j["op"] = l.op.item();
  j["n2n_alignment"] = st.alignment;
  j["n2n_smoothness"] = st.smoothness;
  j["valid_pixels"] = st.valid_pixels;
  j["valid_normals"] = st.valid_normals;
  j["normal_pairs"] = st.pairs;
  j["width"] = pred.cols;
  j["height"] = pred.rows;
  j["alpha1"] = o.alpha1;
  j["alpha2"] = o.alpha2;
  j["beta"] = o.beta;
  j["intrinsics"] = {K.fx, K.fy, K.cx, K.cy};
  if (!o.grad.empty()) {
    l.op.backward();
    const std::vector<float> g = P.grad().toHost();
    cv::Mat gm(pred.rows, pred.cols, CV_32FC1);
    std::copy(g.begin(), g.end(), gm.ptr<float>());
    data::writeFloatMap(o.grad, gm);
    j["grad"] = o.grad;
  }
  fmt::print("{}\n", j.dump());
  printProfileIfEnabled(o.device);
}

}  // namespace

void registerLoss(CLI::App& app) {
  static LossCmdOptions o;
  auto* cmd = app.add_subcommand(
      "loss", "Oriented Point loss (p2p, n2n, op) of a predicted depth map against a GT depth map, as JSON");
  cmd->add_option("--pred", o.pred, "Predicted depth in mm (.pfm, .exr, .tif or 16-bit .png)")->required();
  cmd->add_option("--gt", o.gt, "Ground-truth depth in mm; non-finite or <= 0 = invalid")->required();
  cmd->add_option("--intrinsics", o.intrinsics, "fx,fy,cx,cy in pixels")->required();
  cmd->add_option("--alpha1", o.alpha1, "Weight of L_p2p")->capture_default_str();
  cmd->add_option("--alpha2", o.alpha2, "Weight of L_n2n")->capture_default_str();
  cmd->add_option("--beta", o.beta, "Weight of the normal smoothness term inside L_n2n")
      ->capture_default_str();
  cmd->add_option("--depth-scale", o.depth_scale, "16-bit PNG inputs: value / S = mm")->capture_default_str();
  cmd->add_option("--grad", o.grad, "Write dL_OP/dPRED here (.pfm or .exr), same size as PRED");
  addDeviceFlags(*cmd, o.device);
  cmd->callback([] { runLoss(o); });
}

}  // namespace endodepth::cli
