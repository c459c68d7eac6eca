// `endodepth rectify`: rectifies a raw stereo pair from a SCARED-style calibration (OpenCV stereoRectify +
// initUndistortRectifyMap + remap), writes the rectified pair and calib.json, optionally moves GT into the
// rectified frame, and checks the calibration by the vertical offset of matched ORB features.
#include <fmt/core.h>

#include <cstdio>

#include "cli/common.h"
#include "data/calib.h"
#include "data/datasets.h"
#include "data/fs.h"
#include "data/image_io.h"
#include "data/io_depth.h"
#include "data/rectify.h"
#include "data/sanity.h"
#include "runtime/error.h"

namespace endodepth::cli {
namespace {

struct RectifyCmdOptions {
  std::string calib, left, right, out;
  double alpha = -1.0;
  std::string crop;  // "X0:X1"
  std::string size;  // "WxH" rectified size before the crop
  bool no_zero_disparity = false;
  std::string xyz;        // SCARED left_depth_map.tiff
  std::string depth_png;  // raw left depth map, uint16
  double depth_scale = 256.0;
  bool strict = false;
  bool no_check = false;
};

std::pair<int, int> parsePair(const std::string& s, char sep, const char* what) {
  const auto pos = s.find(sep);
  try {
    if (pos == std::string::npos) throw std::invalid_argument("no separator");
    std::size_t a = 0, b = 0;
    const int x = std::stoi(s.substr(0, pos), &a);
    const int y = std::stoi(s.substr(pos + 1), &b);
    if (a != pos || b != s.size() - pos - 1) throw std::invalid_argument("trailing characters");
    return {x, y};
  } catch (const std::exception&) {
    throw Error(fmt::format("{} must look like A{}B with integers, got '{}'", what, sep, s));
  }
}

constexpr int kMaxSide = 16384;  // --size: larger frames exist in no endoscope and would need gigabytes

void runRectify(const RectifyCmdOptions& o) {
  using namespace endodepth::data;
  data::RectifyOptions ro;
  ro.alpha = o.alpha;
  ro.zero_disparity = !o.no_zero_disparity;
  if (!o.crop.empty()) std::tie(ro.crop_x0, ro.crop_x1) = parsePair(o.crop, ':', "--crop-x");
  if (!o.size.empty()) {
    const auto [w, h] = parsePair(o.size, 'x', "--size");
    if (w < 16 || h < 16 || w > kMaxSide || h > kMaxSide)
      throw Error(fmt::format("--size {}: each side must be in 16..{} pixels", o.size, kMaxSide));
    ro.new_size = cv::Size(w, h);
  }
  data::refuseOutputDir(o.out, "--out",
                        {{o.left, "--left"},
                         {o.right, "--right"},
                         {o.calib, "--calib"},
                         {o.xyz, "--xyz"},
                         {o.depth_png, "--depth-png"}});
  data::StagedDir staged(o.out, "rectify");
  if (!o.xyz.empty() && !o.depth_png.empty()) throw Error("give either --xyz or --depth-png, not both");
  ScaredFiles files{o.left, o.right, o.calib, o.xyz, o.depth_png, o.depth_scale};
  const Sample s = loadScaredKeyframe(files, ro);

  // Recompute the rectifier for the matrices (cheap next to the remap).
  const cv::Mat raw_left = readRgb8(o.left, "left image");
  const Rectifier rect(loadStereoCalib(o.calib), raw_left.size(), ro);
  const fs::path out = staged.path(), shown = staged.final();
  writeImage8(out / "left.png", s.left);
  writeImage8(out / "right.png", s.right);
  writeCalibJson(out / "calib.json", rect.calib());
  const Camera& c = rect.calib().camera;
  fmt::print(
      "rectified {}x{} -> {}x{}: fx {:.4f} fy {:.4f} cx {:.4f} cy {:.4f} baseline {:.6f} mm doffs {:.4f}\n",
      raw_left.cols, raw_left.rows, s.left.cols, s.left.rows, c.fx, c.fy, c.cx, c.cy, c.baseline_mm, c.doffs);
  std::string wrote = fmt::format("wrote {}, {}, {}\n", (shown / "left.png").string(),
                                  (shown / "right.png").string(), (shown / "calib.json").string());
  if (s.hasGt()) {
    writeExr(out / "depth.exr", s.depth_mm);
    writePfm(out / "disparity.pfm", s.disparity_px);
    wrote += fmt::format("wrote {} (mm) and {} (px): {} valid GT pixels\n", (shown / "depth.exr").string(),
                         (shown / "disparity.pfm").string(), cv::countNonZero(s.valid));
  }
  if (o.no_check) {
    staged.commit();
    fmt::print("{}", wrote);
    return;
  }
  const VerticalOffsetReport rep = checkVerticalOffset(s.left, s.right);
  fmt::print("{}\n", rep.summary());
  if (!rep.ok) {
    fmt::print(stderr,
               "endodepth: warning: {}: rectified rows do not line up (median vertical offset {:+.2f} px)\n",
               o.calib, rep.median_dy);
    if (o.strict)
      throw Error(fmt::format("{}: calibration check failed (--strict); nothing was written", o.calib));
  }
  staged.commit();
  fmt::print("{}", wrote);
}

}  // namespace

void registerRectify(CLI::App& app) {
  static RectifyCmdOptions o;
  auto* cmd = app.add_subcommand("rectify",
                                 "Rectify a raw stereo pair from a SCARED-style calibration and check the "
                                 "calibration by the vertical offset of matched features");
  cmd->add_option("--calib", o.calib, "Calibration (OpenCV FileStorage YAML/JSON with M1 D1 M2 D2 R T)")
      ->required()
      ->check(CLI::ExistingFile);
  cmd->add_option("--left", o.left, "Raw left image")->required();
  cmd->add_option("--right", o.right, "Raw right image")->required();
  cmd->add_option("--out", o.out,
                  "Output folder (left.png, right.png, calib.json): created, or replaced when an earlier "
                  "rectify wrote it; it must not hold the inputs")
      ->required();
  cmd->add_option("--alpha", o.alpha,
                  "stereoRectify alpha: -1 = OpenCV default, 0 = valid pixels only, 1 = keep all")
      ->capture_default_str();
  cmd->add_option("--crop-x", o.crop, "Keep rectified columns X0:X1 (STTR's SCARED data: 100:1180)");
  cmd->add_option("--size", o.size, "Rectified size WxH before the crop (default: the raw size)");
  cmd->add_flag("--no-zero-disparity", o.no_zero_disparity,
                "Do not pass CALIB_ZERO_DISPARITY (the views keep different cx; doffs != 0)");
  cmd->add_option("--xyz", o.xyz,
                  "SCARED left_depth_map.tiff (X,Y,Z mm): also write depth.exr and disparity.pfm");
  cmd->add_option("--depth-png", o.depth_png,
                  "Raw left depth map (uint16 PNG) to move into the rectified frame");
  cmd->add_option("--depth-scale", o.depth_scale, "PNG value per mm for --depth-png")->capture_default_str();
  cmd->add_flag("--strict", o.strict, "Exit with an error when the calibration check fails");
  cmd->add_flag("--no-check", o.no_check, "Skip the calibration check");
  cmd->callback([] { runRectify(o); });
}

}  // namespace endodepth::cli
