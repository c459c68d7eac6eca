// `endodepth infer --model sttr-light`: the official eval()-mode forward of STTR-light on one stereo pair.
// Writes the full-resolution disparity (after the context adjustment layer) and occlusion as PFM and, with a
// rectified calibration, depth in mm (EXR and PFM), a depth colour map and a coloured point cloud (PLY).
#include <fmt/core.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "cli/cmd_despecular.h"
#include "cli/common.h"
#include "cli/sttr_cli.h"
#include "data/calib.h"
#include "data/image_io.h"
#include "data/io_depth.h"
#include "loss/depth.h"
#include "runtime/autograd.h"
#include "runtime/error.h"

namespace endodepth::cli {
namespace {

struct InferOptions {
  std::string model = "sttr-light", weights, left, right, out, calib;
  DeviceFlags device;
  DespecularFlags despecular;  // --despecular none|classical|net, applied to both views before matching
};

cv::Mat toMat(const std::vector<float>& v, int h, int w) {
  cv::Mat m(h, w, CV_32FC1);
  std::copy(v.begin(), v.end(), m.ptr<float>());
  return m;
}

// Depth colour map: turbo over the 2nd..98th percentile of the valid depths (near = red), invalid black.
cv::Mat colourDepth(const cv::Mat& depth) {
  std::vector<float> valid;
  for (int i = 0; i < static_cast<int>(depth.total()); ++i) {
    const float z = depth.ptr<float>()[i];
    if (std::isfinite(z) && z > 0) valid.push_back(z);
  }
  cv::Mat rgb(depth.size(), CV_8UC3, cv::Scalar(0, 0, 0));
  if (valid.empty()) return rgb;
  std::sort(valid.begin(), valid.end());
  const float lo = valid[valid.size() * 2 / 100],
              hi = valid[std::min(valid.size() - 1, valid.size() * 98 / 100)];
  cv::Mat grey(depth.size(), CV_8UC1, cv::Scalar(0));
  const float span = std::max(hi - lo, 1e-6f);
  for (int i = 0; i < static_cast<int>(depth.total()); ++i) {
    const float z = depth.ptr<float>()[i];
    const float t = std::clamp((z - lo) / span, 0.0f, 1.0f);
    grey.ptr<std::uint8_t>()[i] = static_cast<std::uint8_t>(std::lround(255.0f * (1.0f - t)));
  }
  cv::Mat bgr;
  cv::applyColorMap(grey, bgr, cv::COLORMAP_TURBO);
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  for (int i = 0; i < static_cast<int>(depth.total()); ++i) {
    const float z = depth.ptr<float>()[i];
    if (!(std::isfinite(z) && z > 0)) rgb.at<cv::Vec3b>(i / depth.cols, i % depth.cols) = cv::Vec3b(0, 0, 0);
  }
  return rgb;
}

// Binary little-endian PLY of the valid, non-occluded pixels, coloured by the left image; temp file + rename.
std::size_t writePly(const data::fs::path& path, const cv::Mat& depth, const cv::Mat& occ, const cv::Mat& rgb,
                     const data::Camera& cam) {
  struct Point {
    float x, y, z;
    std::uint8_t r, g, b;
  };
  std::vector<Point> pts;
  for (int y = 0; y < depth.rows; ++y) {
    for (int x = 0; x < depth.cols; ++x) {
      const float z = depth.at<float>(y, x);
      if (!(std::isfinite(z) && z > 0) || occ.at<float>(y, x) > 0.5f) continue;
      const cv::Vec3b c = rgb.at<cv::Vec3b>(y, x);
      pts.push_back({static_cast<float>((x - cam.cx) * z / cam.fx),
                     static_cast<float>((y - cam.cy) * z / cam.fy), z, c[0], c[1], c[2]});
    }
  }
  const data::fs::path tmp = path.string() + fmt::format(".tmp.{}", ::getpid());
  {
    std::ofstream f(tmp, std::ios::binary);
    if (!f) throw Error(fmt::format("{}: cannot open for writing", tmp.string()));
    f << "ply\nformat binary_little_endian 1.0\ncomment endodepth infer (STTR-light), units mm\n"
      << "element vertex " << pts.size()
      << "\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\n"
         "property uchar blue\nend_header\n";
    for (const Point& p : pts) {
      f.write(reinterpret_cast<const char*>(&p.x), 12);
      f.write(reinterpret_cast<const char*>(&p.r), 3);
    }
    if (!f) throw Error(fmt::format("{}: write failed", tmp.string()));
  }
  data::fs::rename(tmp, path);
  return pts.size();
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
  const Despecularizer stage(o.despecular);
  if (stage.enabled()) {
    pair.left = stage.apply(pair.left);
    pair.right = stage.apply(pair.right);
  }
  auto model = loadSttrModel(o.weights);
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
  j["despecular"] = despecularMethodName(stage.method());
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
    data::writeImage8(dir / "depth_color.png", colourDepth(depth));
    j["points"] = writePly(dir / "points.ply", depth, occ, pair.left, cam);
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
