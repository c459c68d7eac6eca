// `endodepth infer --model sttr-light`: the official eval()-mode forward of STTR-light on one stereo pair.
// Writes the full-resolution disparity (after the context adjustment layer) and occlusion as PFM and, with a
// rectified calibration, depth in mm (EXR and PFM), a depth colour map and a coloured point cloud (PLY); with
// --report also report.html (eval/report.h).
#include <fmt/core.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "cli/common.h"
#include "cli/sttr_cli.h"
#include "data/calib.h"
#include "data/fs.h"
#include "data/image_io.h"
#include "data/io_depth.h"
#include "data/visualize.h"
#include "eval/evaluation.h"
#include "eval/predict.h"
#include "eval/report.h"
#include "nets/sttr.h"
#include "runtime/autograd.h"
#include "runtime/error.h"
#include "specular/stage.h"

namespace endodepth::cli {
namespace {

struct InferOptions {
  std::string model = "sttr-light", weights, left, right, out, calib;
  double scale = 1.0;     // input scale of eval::predictSttr
  int sgbm_num_disp = 0;  // --model sgbm: numDisparities (0 = width / 4, rounded up to 16)
  bool fill_occluded = false;
  bool report = false;                 // --report: report.html
  std::string memory_budget = "1.5G";  // nets::SttrInferOptions::memory_budget
  DeviceFlags device;
  specular::StageConfig despecular;  // --despecular none|classical|net, applied to both views before matching
};

// report.html: the input, the depth with its colour bar, the point cloud (a picture and the 3D view), the
// figures of infer.json, the camera and the depth range.
void writeInferReport(const data::fs::path& dir, const InferOptions& o, const nlohmann::json& j,
                      const eval::SttrPrediction& p, const cv::Mat& colours, const data::Camera& cam) {
  eval::Report r;
  r.title = fmt::format("endodepth infer: {} on {}", o.model, o.left);
  r.summary = fmt::format("Depth of the rectified pair {} / {} ({}x{}).", o.left, o.right, p.depth.cols,
                          p.depth.rows);
  float lo = std::numeric_limits<float>::infinity(), hi = 0;  // of the finite depths > 0
  for (int y = 0; y < p.depth.rows; ++y) {
    const float* z = p.depth.ptr<float>(y);
    for (int x = 0; x < p.depth.cols; ++x) {
      if (std::isfinite(z[x]) && z[x] > 0) {
        lo = std::min(lo, z[x]);
        hi = std::max(hi, z[x]);
      }
    }
  }
  const data::ValueRange scale = data::depthPercentileRange(p.depth);
  r.facts = {
      {"model", o.model},
      {"left / right", o.left + " / " + o.right},
      {"calibration", o.calib},
      {"size", fmt::format("{} x {} px", p.depth.cols, p.depth.rows)},
      {"camera",
       fmt::format("fx {:.2f}, fy {:.2f}, cx {:.2f}, cy {:.2f} px; baseline {:.3f} mm; doffs {:.2f} px",
                   cam.fx, cam.fy, cam.cx, cam.cy, cam.baseline_mm, cam.doffs)},
      {"depth range", hi > 0 ? fmt::format("{:.2f} .. {:.2f} mm", lo, hi) : std::string("no valid depth")},
      {"colour scale",
       fmt::format("{:.2f} .. {:.2f} mm (2nd..98th percentile; near = red)", scale.lo, scale.hi)},
      {"points", fmt::format("{} (non-occluded pixels with a depth)", j.value("points", std::size_t{0}))},
  };
  if (j.contains("weights")) r.facts.emplace_back("weights", j["weights"].get<std::string>());
  r.facts.emplace_back("scale", fmt::format("{}", o.scale));
  r.facts.emplace_back("despecular", j["despecular"].get<std::string>());
  r.facts.emplace_back("fill occluded", o.fill_occluded ? "yes" : "no");
  r.groups.push_back(
      {"Input and depth",
       {{"left image", "left.png", o.left},
        {"depth", "depth_scale.png", "turbo over the 2nd..98th percentile, near = red; black = no depth"},
        {"point cloud", "points_view.png", "points.ply from a turned viewpoint"}}});
  r.clouds.push_back({"prediction", data::cloudFromDepth(p.depth, p.occlusion, colours, cam)});
  eval::writeReport(dir, r);
}

void runInfer(InferOptions& o) {
  if (o.model != "sgbm") checkModelName(o.model);
  if (o.report && o.calib.empty())
    throw Error("--report needs --calib (the report shows the depth and its point cloud)");
  if (o.report) eval::requireThreeJs();
  const nets::SttrInferOptions memory = memoryBudgetOf(o.memory_budget);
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
  if (o.model != "sgbm" && o.weights.empty()) o.weights = nets::shippedSttrWeights().string();
  if (o.model == "sgbm") o.weights.clear();
  data::refuseOutputDir(
      o.out, "--out",
      {{o.left, "--left"}, {o.right, "--right"}, {o.calib, "--calib"}, {o.weights, "--weights"}});
  data::StagedDir staged(o.out, "infer");
  applyDeviceFlags(o.device);
  const specular::Despecularizer stage(o.despecular);
  const cv::Mat input_left = pair.left;
  if (stage.enabled()) {
    pair.left = stage.apply(pair.left);
    pair.right = stage.apply(pair.right);
  }
  const int H = pair.left.rows, W = pair.left.cols;
  eval::SttrPrediction p;
  if (o.model == "sgbm") {  // the classical baseline; invalid pixels filled from the left, as `eval` does
    eval::SgbmParams sp;
    sp.num_disparities = o.sgbm_num_disp > 0 ? o.sgbm_num_disp : std::max(16, (W / 4 + 15) / 16 * 16);
    sp.validate();
    data::Sample s;
    s.left = pair.left;
    s.right = pair.right;
    s.camera = cam;
    eval::SgbmPredictor sgbm(sp);
    const eval::Prediction sg = sgbm.predict(s);
    p.disparity = sg.disparity;
    p.depth = sg.depth;
  } else {
    auto model = nets::loadSttrModel(o.weights);
    model->eval();
    p = eval::predictSttr(*model, pair.left, pair.right, cam, o.scale, memory);
    if (o.fill_occluded) eval::fillOccluded(p, cam);
  }
  const cv::Mat& disp = p.disparity;
  const cv::Mat& occ = p.occlusion;
  const data::fs::path dir = staged.path(), shown = staged.final();
  data::writePfm(dir / "disparity.pfm", disp);
  if (!occ.empty()) data::writePfm(dir / "occlusion.pfm", occ);
  nlohmann::json j;
  j["model"] = o.model;
  if (!o.weights.empty()) j["weights"] = o.weights;
  j["scale"] = o.scale;
  if (o.model != "sgbm") {
    j["memory_budget_bytes"] = memory.memory_budget;
    j["transformer_chunks"] = p.memory.chunks;
    j["chunk_rows"] = p.memory.chunk_rows;
    j["cal_tiles"] = p.memory.tiles;
    j["tile_rows"] = p.memory.tile_rows;
  }
  j["fill_occluded"] = o.fill_occluded;
  j["despecular"] = specular::despecularMethodName(stage.method());
  j["width"] = W;
  j["height"] = H;
  j["disparity"] = (shown / "disparity.pfm").string();
  if (!occ.empty()) j["occlusion"] = (shown / "occlusion.pfm").string();
  if (!o.calib.empty()) {
    const cv::Mat& depth = p.depth;  // 0 where the disparity is at or below the clamp (no meaningful depth)
    data::writeExr(dir / "depth.exr", depth);
    data::writePfm(dir / "depth.pfm", depth);
    data::writeImage8(dir / "depth_color.png", data::colourDepth(depth));
    data::writeImage8(dir / "depth_scale.png",
                      data::colourDepthWithScale(depth, data::depthPercentileRange(depth), "depth mm"));
    data::writeImage8(dir / "points_view.png", data::renderPointCloud(depth, occ, pair.left, cam));
    j["points"] = data::writePly(dir / "points.ply", depth, occ, pair.left, cam,
                                 "endodepth infer (STTR-light), units mm");
    j["depth"] = (shown / "depth.exr").string();
  }
  if (o.report) {
    data::writeImage8(dir / "left.png", input_left);
    writeInferReport(dir, o, j, p, pair.left, cam);
    j["report"] = (shown / "report.html").string();
  }
  data::writeFileAtomic(dir / "infer.json", j.dump(2) + "\n");
  staged.commit();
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
                         "depth_scale.png (with its colour bar), points.ply and points_view.png");
  cmd->add_option("--model", o.model, "sttr-light, or sgbm (OpenCV StereoSGBM, the classical baseline)")
      ->capture_default_str();
  cmd->add_option("--sgbm-num-disp", o.sgbm_num_disp,
                  "--model sgbm: numDisparities, a multiple of 16 (0 = a quarter of the width, rounded up)")
      ->capture_default_str();
  cmd->add_option("--weights", o.weights,
                  "Weights (.safetensors, official state_dict names; default: the shipped "
                  "models/sttr-light-endo.safetensors)");
  cmd->add_option("--left", o.left, "Left image (8-bit RGB/RGBA/grey PNG or JPG, at least 128x128)")
      ->required();
  cmd->add_option("--right", o.right, "Right image, same size")->required();
  cmd->add_option(
         "--out", o.out,
         "Output folder: created, or replaced when an earlier infer wrote it; written whole or not at "
         "all")
      ->required();
  cmd->add_option("--calib", o.calib,
                  "Rectified calibration calib.json (fx, fy, cx, cy, baseline_mm, doffs)");
  cmd->add_flag(
      "--fill-occluded", o.fill_occluded,
      "Give the pixels the network predicts occluded the nearest non-occluded disparity to their left "
      "(at the left border: to their right), so that depth.exr has a value everywhere; points.ply "
      "leaves occluded pixels out either way");
  cmd->add_option(
         "--scale", o.scale,
         "Run the network on the pair resized by this factor and resize the disparity back (e.g. 0.25 "
         "for 1280x1024 frames with the shipped model, which works best near 320x256)")
      ->capture_default_str();
  cmd->add_flag("--report", o.report,
                "Also write report.html (with left.png, three.js and report_points.js beside it): the input, "
                "the depth, the figures and a 3D view of the point cloud for a browser (needs --calib)");
  addMemoryBudgetFlag(*cmd, o.memory_budget);
  addDespecularFlags(*cmd, o.despecular);
  addDeviceFlags(*cmd, o.device);
  cmd->callback([] { runInfer(o); });
}

}  // namespace endodepth::cli
