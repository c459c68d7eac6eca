// `endodepth infer --model sttr-light`: the official eval()-mode forward of STTR-light on one stereo pair.
// Writes the full-resolution disparity (after the context adjustment layer) and occlusion as PFM and, with a
// rectified calibration, depth in mm (EXR and PFM), a depth colour map and a coloured point cloud (PLY).
#include <fmt/core.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "cli/common.h"
#include "cli/sttr_cli.h"
#include "data/calib.h"
#include "data/image_io.h"
#include "data/io_depth.h"
#include "data/visualize.h"
#include "loss/depth.h"
#include "runtime/autograd.h"
#include "runtime/error.h"
#include "specular/stage.h"

namespace endodepth::cli {
namespace {

struct InferOptions {
  std::string model = "sttr-light", weights, left, right, out, calib;
  DeviceFlags device;
  specular::StageConfig despecular;  // --despecular none|classical|net, applied to both views before matching
};

cv::Mat toMat(const std::vector<float>& v, int h, int w) {
  cv::Mat m(h, w, CV_32FC1);
  std::copy(v.begin(), v.end(), m.ptr<float>());
  return m;
}

void runInfer(const InferOptions& o) {
  checkModelName(o.model);
  StereoPair pair = readSttrPair(o.left, o.right);
  data::Camera cam;
  if (!o.calib.empty()) {
    cam = data::readCalibJson(o.calib).camera;
    cam.validate(o.calib);
    if (cam.width > 0 && cam.height > 0 && (cam.width != pair.left.cols || cam.height != pair.left.rows)) {
      throw Error(fmt::format("--calib {} is for {}x{} images but --left {} is {}x{}", o.calib, cam.width,
                              cam.height, o.left, pair.left.cols, pair.left.rows));
    }
  }
  data::fs::create_directories(o.out);
  applyDeviceFlags(o.device);
  const specular::Despecularizer stage(o.despecular);
  if (stage.enabled()) {
    pair.left = stage.apply(pair.left);
    pair.right = stage.apply(pair.right);
  }
  auto model = nets::loadSttrModel(o.weights);
  model->eval();
  const int H = pair.left.rows, W = pair.left.cols;
  NoGradGuard no_grad;
  const auto [left, right] = sttrInputs(pair);
  const nets::SttrOutput out = model->forward(left, right);
  const cv::Mat disp = toMat(out.disp.toHost(), H, W);
  const cv::Mat occ = toMat(out.occ.toHost(), H, W);
  const data::fs::path dir(o.out);
  data::writePfm(dir / "disparity.pfm", disp);
  data::writePfm(dir / "occlusion.pfm", occ);
  nlohmann::json j;
  j["model"] = o.model;
  j["despecular"] = specular::despecularMethodName(stage.method());
  j["width"] = W;
  j["height"] = H;
  j["disparity"] = (dir / "disparity.pfm").string();
  j["occlusion"] = (dir / "occlusion.pfm").string();
  if (!o.calib.empty()) {
    StereoRig rig;
    rig.fx = static_cast<float>(cam.fx);
    rig.baseline = static_cast<float>(cam.baseline_mm);
    rig.doffs = static_cast<float>(cam.doffs);
    cv::Mat depth = toMat(dispToDepth(out.disp, rig).toHost(), H, W);
    // a disparity at or below the clamp has no meaningful depth: 0 (invalid)
    for (int i = 0; i < H * W; ++i) {
      if (!(disp.ptr<float>()[i] + rig.doffs > rig.disp_min)) depth.ptr<float>()[i] = 0.0f;
    }
    data::writeExr(dir / "depth.exr", depth);
    data::writePfm(dir / "depth.pfm", depth);
    data::writeImage8(dir / "depth_color.png", data::colourDepth(depth));
    j["points"] = data::writePly(dir / "points.ply", depth, occ, pair.left, cam,
                                 "endodepth infer (STTR-light), units mm");
    j["depth"] = (dir / "depth.exr").string();
  }
  fmt::print("{}\n", j.dump());
  printProfileIfEnabled(o.device);
}

}  // namespace

void registerInfer(CLI::App& app) {
  static InferOptions o;
  auto* cmd =
      app.add_subcommand("infer",
                         "STTR-light inference (official eval() mode) on a rectified stereo pair: "
                         "disparity.pfm, occlusion.pfm and, with --calib, depth.exr/.pfm, depth_color.png, "
                         "points.ply");
  addModelFlag(*cmd, o.model);
  cmd->add_option("--weights", o.weights, "Weights (.safetensors, official state_dict names)")->required();
  cmd->add_option("--left", o.left, "Left image (8-bit RGB/RGBA/grey PNG or JPG, at least 128x128)")
      ->required();
  cmd->add_option("--right", o.right, "Right image, same size")->required();
  cmd->add_option("--out", o.out, "Output folder (created)")->required();
  cmd->add_option("--calib", o.calib,
                  "Rectified calibration calib.json (fx, fy, cx, cy, baseline_mm, doffs)");
  addDespecularFlags(*cmd, o.despecular);
  addDeviceFlags(*cmd, o.device);
  cmd->callback([] { runInfer(o); });
}

}  // namespace endodepth::cli
