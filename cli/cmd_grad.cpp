// `endodepth grad --model sttr-light`: the official training-mode forward and losses (rr, l1_raw, l1, occ_be,
// weights 1) on one stereo pair; prints the loss terms and `aggregated` as JSON and writes the gradient of
// `aggregated` for every parameter under its official name, so that our backward pass can be checked against
// PyTorch.
#include <fmt/core.h>

#include <cmath>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "cli/common.h"
#include "cli/sttr_cli.h"
#include "data/fs.h"
#include "data/image_io.h"
#include "data/io_depth.h"
#include "loss/sttr_loss.h"
#include "runtime/error.h"
#include "runtime/safetensors.h"
#include "train/objective.h"

namespace endodepth::cli {
namespace {

struct GradOptions {
  std::string model = "sttr-light", weights, left, right, disparity, occlusion, occlusion_right, out;
  DeviceFlags device;
};

Tensor readMask(const std::string& path, const char* flag, int H, int W) {
  const cv::Mat m = data::readMask8(path, flag);
  if (m.rows != H || m.cols != W) {
    throw Error(fmt::format("{} {} is {}x{} but the images are {}x{}", flag, path, m.cols, m.rows, W, H));
  }
  std::vector<float> v(static_cast<std::size_t>(H) * W);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) v[y * W + x] = m.at<std::uint8_t>(y, x) != 0 ? 1.0f : 0.0f;
  return Tensor::fromHost(v, {1, H, W});
}

void runGrad(const GradOptions& o) {
  checkModelName(o.model);
  data::refuseOverwrite(o.out, "--out",
                        {{o.weights, "--weights"},
                         {o.left, "--left"},
                         {o.right, "--right"},
                         {o.disparity, "--disparity"},
                         {o.occlusion, "--occlusion"},
                         {o.occlusion_right, "--occlusion-right"}});
  const StereoPair pair = readSttrPair(o.left, o.right);
  const int H = pair.left.rows, W = pair.left.cols;
  cv::Mat gt;
  try {
    gt = data::readFloatMap(o.disparity);
  } catch (const std::exception& e) {
    throw Error(fmt::format("--disparity {}: {}", o.disparity, e.what()));
  }
  if (gt.rows != H || gt.cols != W) {
    throw Error(
        fmt::format("--disparity {} is {}x{} but the images are {}x{}", o.disparity, gt.cols, gt.rows, W, H));
  }
  if (gt.type() != CV_32FC1) gt.convertTo(gt, CV_32F);
  const std::size_t valid = data::sanitizeInvalid(gt);  // non-finite or <= 0 -> 0 (invalid)
  applyDeviceFlags(o.device);
  auto model = nets::loadSttrModel(o.weights);
  model->train();
  const auto [left, right] = sttrInputs(pair);
  const Tensor occ =
      o.occlusion.empty() ? Tensor::zeros({1, H, W}) : readMask(o.occlusion, "--occlusion", H, W);
  const Tensor occ_r =
      o.occlusion_right.empty() ? Tensor() : readMask(o.occlusion_right, "--occlusion-right", H, W);
  const std::vector<float> gv(gt.ptr<float>(), gt.ptr<float>() + gt.total());
  const nets::SttrOutput out = model->forward(left, right, occ);
  const SttrLosses l = sttrLosses(train::sttrLossInputs(out, Tensor::fromHost(gv, {1, H, W}), occ, occ_r));
  l.total.backward();
  nlohmann::json j;
  j["rr"] = l.rr.item();
  j["l1_raw"] = l.l1_raw.item();
  j["l1"] = l.l1.item();
  j["occ_be"] = l.occ_be.item();
  j["aggregated"] = l.total.item();
  j["valid_pixels"] = valid;
  if (valid == 0) j["note"] = "no valid GT pixel: the sample is skipped (zero losses and gradients)";
  SafetensorsFile f;
  // content=gradients: weight loading refuses the file (its names and shapes are those of weights).
  f.metadata = {{"content", "gradients"},
                {"model", o.model},
                {"weights", o.weights},
                {"left", o.left},
                {"right", o.right}};
  for (const auto& [name, p] : model->namedParameters()) {
    const Tensor g = p.grad();
    f.tensors.emplace(name, g.defined()
                                ? toHostTensor(g)
                                : HostTensor::fromFloat(std::vector<float>(p.numel(), 0.0f), p.shape()));
  }
  writeSafetensors(o.out, f);
  j["gradients"] = o.out;
  fmt::print("{}\n", j.dump());
  printProfileIfEnabled(o.device);
}

}  // namespace

void registerGrad(CLI::App& app) {
  static GradOptions o;
  auto* cmd =
      app.add_subcommand("grad",
                         "STTR-light training-mode losses (rr, l1_raw, l1, occ_be, aggregated) as JSON and "
                         "the gradient of `aggregated` for every parameter (.safetensors, official names)");
  addModelFlag(*cmd, o.model);
  cmd->add_option("--weights", o.weights, "Weights (.safetensors, official state_dict names)")->required();
  cmd->add_option("--left", o.left, "Left image (8-bit RGB/RGBA/grey, at least 128x128)")->required();
  cmd->add_option("--right", o.right, "Right image, same size")->required();
  cmd->add_option("--disparity", o.disparity,
                  "GT left disparity in px (.pfm, .exr, ...); non-finite or <= 0 = invalid")
      ->required();
  cmd->add_option("--occlusion", o.occlusion,
                  "8-bit PNG, non-zero = occluded in the left view (default: none)");
  cmd->add_option("--occlusion-right", o.occlusion_right,
                  "8-bit PNG, non-zero = occluded in the right view (default: none)");
  cmd->add_option("--out", o.out, "Where to write the gradients (.safetensors)")->required();
  addDeviceFlags(*cmd, o.device);
  cmd->callback([] { runGrad(o); });
}

}  // namespace endodepth::cli
