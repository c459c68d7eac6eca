// `endodepth video`: STTR-light depth for every selected frame of a stereo video (one video with the views
// stacked top-bottom or side by side, two videos, or two image folders). Writes DIR/depth.mp4 (the depth, or
// without a calibration the disparity, as a colour video with one fixed, stated scale and its colour bar,
// optionally beside the rectified left view), DIR/preview.png (its first frame, lossless), DIR/summary.json,
// optionally per-frame depth EXR and PLY under DIR/frames/, and with --cloud-video DIR/cloud.mp4: the
// coloured point cloud of each frame rendered on the device (eval/cloud_render.h) from a camera that swings
// about the scene; with --report DIR/report.html (eval/report.h): the preview, the figures of summary.json
// and a 3D view of the first frame's point cloud.
//
// A frame that cannot be decoded or predicted stops the run: the frames before it stay written (the video is
// finished, summary.json names the frame and the error), and the command exits with status 1.
#include <fmt/core.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>

#include "cli/common.h"
#include "data/calib.h"
#include "data/fs.h"
#include "data/image_io.h"
#include "data/io_depth.h"
#include "data/rectify.h"
#include "data/run_log.h"
#include "data/stereo_video.h"
#include "data/visualize.h"
#include "eval/cloud_render.h"
#include "eval/predict.h"
#include "eval/report.h"
#include "nets/sttr.h"
#include "runtime/error.h"
#include "specular/stage.h"

namespace endodepth::cli {
namespace {

struct VideoOptions {
  std::string left, right, layout = "top-bottom", out, calib, weights, depth_range = "auto";
  int start = 0, frames = 0, stride = 1;
  double scale = 1.0, fps = 25.0;
  bool beside = false, exr = false, ply = false, fill_occluded = false, cloud_video = false, report = false;
  double orbit_deg = 30.0, orbit_pitch = -20.0;
  int orbit_period = 90, point_size = 2;
  std::string background = "40,40,40";
  std::string memory_budget = "1.5G";
  DeviceFlags device;
  specular::StageConfig despecular;
};

// The calibration: a raw stereo calibration (rectify every frame) or a rectified calib.json (the frames are
// taken as rectified). Empty: no calibration, the frames are taken as rectified and only disparity is shown.
struct VideoRig {
  std::optional<data::Rectifier> rectifier;
  std::optional<data::Camera> camera;
  std::string kind = "none";  // none, raw (rectified here), rectified
};

VideoRig loadRig(const std::string& path, cv::Size raw_size) {
  VideoRig rig;
  if (path.empty()) return rig;
  data::requireFile(path, "--calib");
  std::string raw_error;
  try {
    rig.rectifier.emplace(data::loadStereoCalib(path), raw_size);
    rig.camera = rig.rectifier->calib().camera;
    rig.kind = "raw";
    return rig;
  } catch (const Error& e) {
    raw_error = e.what();
  }
  try {
    data::Camera cam = data::readCalibJson(path).camera;
    cam.validate(path);
    if (cam.width > 0 && cam.height > 0 && (cam.width != raw_size.width || cam.height != raw_size.height)) {
      throw Error(fmt::format("it is for {}x{} images but the frames are {}x{}", cam.width, cam.height,
                              raw_size.width, raw_size.height));
    }
    rig.camera = cam;
    rig.kind = "rectified";
    return rig;
  } catch (const Error& e) {
    throw Error(
        fmt::format("--calib {}: neither a raw stereo calibration ({}) nor a rectified calib.json ({})", path,
                    raw_error, e.what()));
  }
}

// "auto" or "LO:HI" (mm with a calibration, px without).
std::optional<data::ValueRange> parseRange(const std::string& text) {
  if (text == "auto") return std::nullopt;
  double lo = 0, hi = 0;
  char colon = 0, extra = 0;
  if (std::sscanf(text.c_str(), "%lf%c%lf%c", &lo, &colon, &hi, &extra) != 3 || colon != ':' ||
      !std::isfinite(lo) || !std::isfinite(hi) || !(lo >= 0) || !(hi > lo)) {
    throw Error(fmt::format("--depth-range '{}': expected auto or LO:HI with 0 <= LO < HI", text));
  }
  return data::ValueRange{static_cast<float>(lo), static_cast<float>(hi)};
}

// Min and max of the finite values > 0 of `m` at the pixels kept (all when `kept` is empty).
void extend(const cv::Mat& m, const cv::Mat& kept, double& lo, double& hi) {
  for (int y = 0; y < m.rows; ++y) {
    const float* v = m.ptr<float>(y);
    const std::uint8_t* k = kept.empty() ? nullptr : kept.ptr<std::uint8_t>(y);
    for (int x = 0; x < m.cols; ++x) {
      if ((k == nullptr || k[x] != 0) && std::isfinite(v[x]) && v[x] > 0) {
        lo = std::min(lo, static_cast<double>(v[x]));
        hi = std::max(hi, static_cast<double>(v[x]));
      }
    }
  }
}

// report.html: the first frame (its left view, its colour map, its cloud's picture with --cloud-video), the
// figures of summary.json, the (rectified) camera and, with a calibration, the 3D view of the first frame's
// point cloud.
void writeVideoReport(const data::fs::path& dir, const VideoOptions& o, const nlohmann::ordered_json& j,
                      const std::optional<data::Camera>& camera, std::optional<data::Cloud> first_cloud) {
  eval::Report r;
  r.title = fmt::format("endodepth video: {}", j["input"].get<std::string>());
  r.summary = fmt::format("{} frame(s) of {}, {} x {} px, {} shown{}.", j["frames"].get<int>(),
                          j["input"].get<std::string>(), j["width"].get<int>(), j["height"].get<int>(),
                          j["shows"].get<std::string>(),
                          j.contains("stopped") ? "; the run stopped at a broken frame" : "");
  for (const auto& [key, value] : j.items()) {
    if (key == "video" || key == "preview" || key == "cloud_video") continue;  // the files are linked below
    if (value.is_string()) {
      r.facts.emplace_back(key, value.get<std::string>());
    } else if (value.is_number_float()) {
      r.facts.emplace_back(key, fmt::format("{:.6g}", value.get<double>()));  // as summary.json, shorter
    } else {
      r.facts.emplace_back(key, value.dump(-1, ' ', false, nlohmann::ordered_json::error_handler_t::replace));
    }
  }
  if (camera) {
    r.facts.emplace_back(
        "camera",
        fmt::format("fx {:.2f}, fy {:.2f}, cx {:.2f}, cy {:.2f} px; baseline {:.3f} mm; doffs {:.2f} px",
                    camera->fx, camera->fy, camera->cx, camera->cy, camera->baseline_mm, camera->doffs));
  }
  eval::ReportGroup g{"The first frame",
                      {{"left view", "preview_left.png", "the first frame's (rectified) left view"},
                       {j["shows"].get<std::string>(), "preview.png",
                        "the first frame of depth.mp4 with the video's fixed colour scale"}}};
  if (o.cloud_video) g.images.push_back({"point cloud", "cloud_preview.png", "the first frame of cloud.mp4"});
  r.groups.push_back(std::move(g));
  if (first_cloud) r.clouds.push_back({"the first frame", std::move(*first_cloud)});
  eval::writeReport(dir, r);
}

void runVideo(VideoOptions& o) {
  const nets::SttrInferOptions memory = memoryBudgetOf(o.memory_budget);
  const std::optional<data::ValueRange> fixed_range = parseRange(o.depth_range);
  const cv::Vec3b background = parseRgb(o.background, "--background");
  if (o.cloud_video && o.calib.empty())
    throw Error("--cloud-video needs --calib (a point cloud needs the camera)");
  if (o.point_size < 1 || o.point_size > 16)
    throw Error(fmt::format("--point-size {}: must be in 1..16", o.point_size));
  if (o.orbit_period < 1) throw Error(fmt::format("--orbit-period {}: must be at least 1", o.orbit_period));
  if (o.report) eval::requireThreeJs();
  data::StereoSourceOptions so;
  so.layout = data::parseStereoLayout(o.layout);
  so.left = o.left;
  so.right = o.right;
  so.start = o.start;
  so.frames = o.frames;
  so.stride = o.stride;
  so.folder_fps = o.fps;
  data::StereoFrameSource source(so);
  const VideoRig rig = loadRig(o.calib, source.viewSize());
  const cv::Size view = rig.rectifier ? rig.rectifier->outputSize() : source.viewSize();
  if (view.width < nets::kSttrMinSize * 1.0 / o.scale || view.height < nets::kSttrMinSize * 1.0 / o.scale) {
    throw Error(fmt::format("--left {}: the views are {}x{}; at --scale {} STTR-light needs at least {}x{}",
                            o.left, view.width, view.height, o.scale, nets::kSttrMinSize,
                            nets::kSttrMinSize));
  }
  if (o.weights.empty()) o.weights = nets::shippedSttrWeights().string();
  data::refuseOutputDir(
      o.out, "--out",
      {{o.left, "--left"}, {o.right, "--right"}, {o.calib, "--calib"}, {o.weights, "--weights"}});
  data::StagedDir staged(o.out, "video");
  applyDeviceFlags(o.device);
  const specular::Despecularizer stage(o.despecular);
  auto model = nets::loadSttrModel(o.weights);
  model->eval();
  const bool depth_shown = rig.camera.has_value();
  const data::Camera cam = rig.camera.value_or(data::Camera{});
  const data::fs::path dir = staged.path();
  if (o.exr || o.ply) data::makeDirs(dir / "frames");

  std::optional<data::VideoFileWriter> writer, cloud_writer;
  std::optional<data::ValueRange> range = fixed_range;
  double lo = std::numeric_limits<double>::infinity(), hi = 0;
  std::string stopped;
  std::optional<data::Cloud> first_cloud;  // --report with a calibration
  const int announced = source.selectedFrames();
  data::Progress progress(announced > 0 ? announced : 0, 0, 2.0, "frame");
  data::StereoFrame f;
  int done = 0;
  for (;;) {
    bool decoded = false;
    try {
      if (!source.next(f)) break;
      decoded = true;
      auto [left, right] = rig.rectifier ? rig.rectifier->rectify(f.left, f.right)
                                         : std::pair<cv::Mat, cv::Mat>{f.left, f.right};
      if (stage.enabled()) {
        left = stage.apply(left);
        right = stage.apply(right);
      }
      eval::SttrPrediction p = eval::predictSttr(*model, left, right, cam, o.scale, memory);
      const cv::Mat kept = o.fill_occluded ? (eval::fillOccluded(p, cam), cv::Mat()) : (p.occlusion <= 0.5f);
      const cv::Mat& shown = depth_shown ? p.depth : p.disparity;
      cv::Mat shown_kept = shown.clone();
      if (!kept.empty()) shown_kept.setTo(0.0f, kept == 0);
      if (!range) {  // the first frame's 2nd..98th percentile, kept for the whole video
        range = data::depthPercentileRange(shown_kept);
        if (!(range->hi > range->lo)) range->hi = range->lo + 1.0f;
      }
      // Disparity: large = near = red, as depth's small = near.
      const data::ValueRange colour = depth_shown ? *range : data::ValueRange{range->hi, range->lo};
      cv::Mat pic = data::colourDepthWithScale(shown_kept, colour, depth_shown ? "depth mm" : "disparity px");
      if (o.beside) cv::hconcat(left, pic, pic);
      if (!writer) {
        writer.emplace(dir / "depth.mp4", source.fps() / o.stride, pic.size());
        data::writeImage8(dir / "preview.png", pic);  // the first frame, lossless
        if (o.report) {
          data::writeImage8(dir / "preview_left.png", left);
          if (depth_shown)
            first_cloud = data::cloudFromDepth(p.depth, o.fill_occluded ? cv::Mat() : p.occlusion, left, cam);
        }
      }
      writer->write(pic);
      if (o.cloud_video) {  // the coloured point cloud, seen from a camera swinging about the scene
        const data::Cloud cloud =
            data::cloudFromDepth(p.depth, o.fill_occluded ? cv::Mat() : p.occlusion, left, cam);
        const data::CloudPose pose =
            data::orbitPose(cloud, eval::orbitYaw(done, o.orbit_deg, o.orbit_period), o.orbit_pitch);
        const cv::Mat view3d = eval::splatCloud(cloud, pose, cam, left.size(), o.point_size, background);
        if (!cloud_writer) {
          cloud_writer.emplace(dir / "cloud.mp4", source.fps() / o.stride, view3d.size());
          data::writeImage8(dir / "cloud_preview.png", view3d);
        }
        cloud_writer->write(view3d);
      }
      extend(shown, kept, lo, hi);
      const std::string stem = fmt::format("{:06d}", f.index);
      if (o.exr && depth_shown) data::writeExr(dir / "frames" / (stem + "_depth.exr"), p.depth);
      if (o.exr && !depth_shown) data::writePfm(dir / "frames" / (stem + "_disparity.pfm"), p.disparity);
      if (o.ply && depth_shown)
        data::writePly(dir / "frames" / (stem + ".ply"), p.depth, p.occlusion, left, cam,
                       fmt::format("endodepth video, {}, units mm", f.name));
      ++done;
      progress.update(done, {});
    } catch (const Error& e) {
      stopped = decoded ? fmt::format("{} of {}: {}", f.name, source.describe(), e.what()) : e.what();
      break;
    }
  }
  if (!stopped.empty() && done == 0) throw Error(stopped);  // nothing written: nothing to keep
  if (done == 0)
    throw Error(
        fmt::format("--left {}: no frame selected (--start {}, --frames {})", o.left, o.start, o.frames));
  writer->close();
  if (cloud_writer) cloud_writer->close();

  nlohmann::ordered_json j;
  j["frames"] = done;
  j["fps"] = source.fps() / o.stride;
  j["input_fps"] = source.fps();
  j["width"] = view.width;
  j["height"] = view.height;
  j["input"] = source.describe();
  j["layout"] = o.layout;
  j["start"] = o.start;
  j["stride"] = o.stride;
  j["input_frames"] = source.inputFrames();
  j["calibration"] = rig.kind;
  j["shows"] = depth_shown ? "depth" : "disparity";
  j["weights"] = o.weights;
  j["scale"] = o.scale;
  j["despecular"] = specular::despecularMethodName(stage.method());
  j["fill_occluded"] = o.fill_occluded;
  j["memory_budget_bytes"] = memory.memory_budget;
  const char* unit = depth_shown ? "mm" : "px";
  j[fmt::format("scale_min_{}", unit)] = range->lo;
  j[fmt::format("scale_max_{}", unit)] = range->hi;
  j["scale_from"] = fixed_range ? "--depth-range" : "the first frame's 2nd..98th percentile";
  if (hi > 0) {
    j[fmt::format("{}_min_{}", depth_shown ? "depth" : "disparity", unit)] = lo;
    j[fmt::format("{}_max_{}", depth_shown ? "depth" : "disparity", unit)] = hi;
  }
  j["video"] = (staged.final() / "depth.mp4").string();
  j["preview"] = (staged.final() / "preview.png").string();
  if (o.cloud_video) {
    j["cloud_video"] = (staged.final() / "cloud.mp4").string();
    j["orbit"] = {{"yaw_amplitude_deg", o.orbit_deg},
                  {"period_frames", o.orbit_period},
                  {"pitch_deg", o.orbit_pitch},
                  {"point_size", o.point_size}};
  }
  if (!stopped.empty()) {
    j["stopped"] = {{"after_frames", done}, {"error", stopped}};
  }
  if (o.report) {
    writeVideoReport(dir, o, j, rig.camera, std::move(first_cloud));
    j["report"] = (staged.final() / "report.html").string();
  }
  data::writeFileAtomic(dir / "summary.json", j.dump(2) + "\n");
  staged.commit();
  fmt::print("{}\n", j.dump());
  printProfileIfEnabled(o.device);
  if (!stopped.empty()) {
    throw Error(fmt::format("{}; the {} frames before it are in {}", stopped, done, staged.final().string()));
  }
}

}  // namespace

void registerVideo(CLI::App& app) {
  static VideoOptions o;
  auto* cmd = app.add_subcommand("video",
                                 "STTR-light depth for a stereo video: DIR/depth.mp4 (colour video with a "
                                 "fixed scale and its colour bar), "
                                 "DIR/summary.json, optionally per-frame depth EXR and PLY");
  cmd->add_option("--left", o.left,
                  "The stereo video (top-bottom, side-by-side), the left video (two-files) or the left image "
                  "folder (folders)")
      ->required();
  cmd->add_option("--right", o.right, "two-files: the right video; folders: the right image folder");
  cmd->add_option(
         "--layout", o.layout,
         "top-bottom (left view above the right, as SCARED's rgb.mp4), side-by-side (left half = left "
         "view), two-files, folders (images paired in sorted name order, e.g. Hamlyn image01/ image02/)")
      ->capture_default_str();
  cmd->add_option(
         "--out", o.out,
         "Output folder: created, or replaced when an earlier video wrote it; written whole, or up to a "
         "broken frame")
      ->required();
  cmd->add_option(
      "--calib", o.calib,
      "A raw stereo calibration (SCARED endoscope_calibration.yaml, the toolkit's JSON: every frame is "
      "rectified) or a rectified calib.json. Without it the frames are taken as rectified and the "
      "video shows disparity");
  cmd->add_option("--weights", o.weights,
                  "STTR-light weights (default: the shipped models/sttr-light-endo.safetensors)");
  cmd->add_option("--start", o.start, "First frame (0-based)")->capture_default_str();
  cmd->add_option("--frames", o.frames, "At most this many frames (0 = to the end)")->capture_default_str();
  cmd->add_option("--stride", o.stride, "Every N-th frame")->capture_default_str();
  cmd->add_option("--fps", o.fps, "folders: the frame rate of the input (images carry none)")
      ->capture_default_str();
  cmd->add_option(
         "--scale", o.scale,
         "Run the network on the views resized by this factor (0.25 for 1280x1024 SCARED frames with "
         "the shipped model)")
      ->capture_default_str();
  cmd->add_option("--depth-range", o.depth_range,
                  "Colour scale: auto (the first frame's 2nd..98th percentile, then fixed) or LO:HI in mm "
                  "(px without --calib)")
      ->capture_default_str();
  cmd->add_flag("--beside", o.beside, "Put the (rectified) left view beside the colour map");
  cmd->add_flag("--exr", o.exr,
                "Also write frames/NNNNNN_depth.exr (without --calib: NNNNNN_disparity.pfm) per frame");
  cmd->add_flag("--ply", o.ply, "Also write frames/NNNNNN.ply, the coloured point cloud (needs --calib)");
  cmd->add_flag(
      "--fill-occluded", o.fill_occluded,
      "Give the pixels predicted occluded the nearest non-occluded disparity to their left (otherwise "
      "they are black)");
  cmd->add_flag(
      "--cloud-video", o.cloud_video,
      "Also write cloud.mp4 (and cloud_preview.png): each frame's coloured point cloud rendered on the "
      "device, seen from a camera that swings about the scene (needs --calib)");
  cmd->add_option("--orbit-deg", o.orbit_deg, "--cloud-video: yaw amplitude in degrees")
      ->capture_default_str();
  cmd->add_option("--orbit-period", o.orbit_period, "--cloud-video: frames per swing")->capture_default_str();
  cmd->add_option("--orbit-pitch", o.orbit_pitch, "--cloud-video: pitch in degrees")->capture_default_str();
  cmd->add_option("--point-size", o.point_size, "--cloud-video: splat size in pixels")->capture_default_str();
  cmd->add_option("--background", o.background, "--cloud-video: background colour R,G,B")
      ->capture_default_str();
  cmd->add_flag("--report", o.report,
                "Also write report.html (with preview_left.png, three.js and report_points.js beside it): "
                "the first frame, the figures of summary.json and, with --calib, a 3D view of the first "
                "frame's point cloud, for a browser");
  addMemoryBudgetFlag(*cmd, o.memory_budget);
  addDespecularFlags(*cmd, o.despecular);
  addDeviceFlags(*cmd, o.device);
  cmd->callback([] {
    if (o.ply && o.calib.empty()) throw Error("--ply needs --calib (a point cloud needs the camera)");
    runVideo(o);
  });
}

}  // namespace endodepth::cli
