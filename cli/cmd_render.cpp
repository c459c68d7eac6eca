// `endodepth render`: a picture of one point cloud (a PLY as infer, video --ply or eval write) rendered on
// the device by z-buffered splats (eval/cloud_render.h), from the camera the cloud was seen with, turned
// about the cloud's median depth: the frames of `video --cloud-video` and infer's points_view.png, for any
// PLY and any angle.
#include <fmt/core.h>

#include <nlohmann/json.hpp>
#include <string>

#include "cli/common.h"
#include "data/calib.h"
#include "data/fs.h"
#include "data/image_io.h"
#include "data/visualize.h"
#include "eval/cloud_render.h"
#include "runtime/error.h"

namespace endodepth::cli {
namespace {

struct RenderOptions {
  std::string ply, calib, out, size, background = "40,40,40";
  double yaw = 35.0, pitch = -20.0;
  int point_size = 2;
  DeviceFlags device;
};

void runRender(const RenderOptions& o) {
  data::requireFile(o.ply, "--ply");
  data::Camera cam = data::readCalibJson(o.calib).camera;
  cam.validate(o.calib);
  cv::Size size(cam.width, cam.height);
  if (!o.size.empty()) {
    const auto [h, w] = parseHxW(o.size, "--size");
    size = {w, h};
  }
  if (size.width < 1 || size.height < 1 || size.width > 8192 || size.height > 8192) {
    throw Error(fmt::format("--calib {} gives no picture size; give --size HxW (each 1..8192)", o.calib));
  }
  if (o.point_size < 1 || o.point_size > 16)
    throw Error(fmt::format("--point-size {}: must be in 1..16", o.point_size));
  const cv::Vec3b background = parseRgb(o.background, "--background");
  data::refuseOverwrite(o.out, "--out", {{o.ply, "--ply"}, {o.calib, "--calib"}});
  const data::Cloud cloud = data::readPly(o.ply);
  applyDeviceFlags(o.device);
  const cv::Mat pic =
      eval::splatCloud(cloud, data::orbitPose(cloud, o.yaw, o.pitch), cam, size, o.point_size, background);
  data::writeImage8(o.out, pic);
  nlohmann::ordered_json j{{"ply", o.ply},         {"points", cloud.points.size()}, {"out", o.out},
                           {"width", size.width},  {"height", size.height},         {"yaw_deg", o.yaw},
                           {"pitch_deg", o.pitch}, {"point_size", o.point_size}};
  fmt::print("{}\n", j.dump());
  printProfileIfEnabled(o.device);
}

}  // namespace

void registerRender(CLI::App& app) {
  static RenderOptions o;
  auto* cmd = app.add_subcommand(
      "render",
      "A picture of a point cloud (PLY) rendered on the device, turned by --yaw / --pitch about its median "
      "depth, as video --cloud-video draws its frames");
  cmd->add_option("--ply", o.ply, "Point cloud (binary PLY as infer, video --ply and eval write)")
      ->required();
  cmd->add_option("--calib", o.calib,
                  "Rectified calib.json of the camera the cloud was seen with (its intrinsics)")
      ->required();
  cmd->add_option("--out", o.out, "Picture to write (PNG or JPG; atomic)")->required();
  cmd->add_option("--size", o.size, "Picture size HxW (default: the calibration's)");
  cmd->add_option("--yaw", o.yaw, "Turn about the vertical axis, degrees")->capture_default_str();
  cmd->add_option("--pitch", o.pitch, "Turn about the horizontal axis, degrees")->capture_default_str();
  cmd->add_option("--point-size", o.point_size, "Splat size in pixels")->capture_default_str();
  cmd->add_option("--background", o.background, "Background colour R,G,B")->capture_default_str();
  addDeviceFlags(*cmd, o.device);
  cmd->callback([] { runRender(o); });
}

}  // namespace endodepth::cli
