// `endodepth synth`: the synthetic endoscopic stereo generator (data/synth.h; layout and parameters in
// docs/data.md).
#include <fmt/core.h>

#include <chrono>
#include <cstdio>

#include "cli/common.h"
#include "data/synth.h"
#include "runtime/error.h"

namespace endodepth::cli {
namespace {

struct SynthCmdOptions {
  std::string out;
  std::size_t count = 100;
  std::string size = "320x256";
  std::uint64_t seed = 1;
  int threads = 0;
  bool quiet = false;
  data::SynthParams p;
};

void runSynth(SynthCmdOptions& o) {
  int w = 0, h = 0;
  char x = 0, extra = 0;
  if (std::sscanf(o.size.c_str(), "%d%c%d%c", &w, &x, &h, &extra) != 3 || x != 'x') {
    throw Error(fmt::format("--size must look like WxH (e.g. 320x256), got '{}'", o.size));
  }
  o.p.width = w;
  o.p.height = h;
  o.p.validate();
  const auto cam = o.p.camera();
  if (!o.quiet) {
    fmt::print("synth: {} pairs of {}x{} into {} (seed {}, fx {:.2f}, baseline {:.4f} mm, depth {}-{} mm)\n",
               o.count, w, h, o.out, o.seed, cam.fx, cam.baseline_mm, o.p.depth_min_mm, o.p.depth_max_mm);
  }
  const auto t0 = std::chrono::steady_clock::now();
  auto progress = [&](std::size_t done, std::size_t total) {
    if (o.quiet) return;
    const double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const double rate = done / std::max(el, 1e-9);
    fmt::print(stderr, "\r{}/{} pairs, {:.1f} pairs/s, ETA {:.0f} s   ", done, total, rate,
               rate > 0 ? (total - done) / rate : 0.0);
    if (done == total) fmt::print(stderr, "\n");
  };
  data::writeSynthDataset(o.out, o.p, o.count, o.seed, o.threads, progress);
  const double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (!o.quiet) fmt::print("synth: wrote {} pairs in {:.1f} s\n", o.count, el);
}

}  // namespace

void registerSynth(CLI::App& app) {
  static SynthCmdOptions o;
  auto* cmd = app.add_subcommand("synth",
                                 "Generate synthetic endoscopic stereo pairs with exact depth/disparity GT, "
                                 "clean/highlight images and highlight masks");
  cmd->add_option("--out", o.out, "Output folder")->required();
  cmd->add_option("--count", o.count, "Number of pairs")->check(CLI::PositiveNumber)->capture_default_str();
  cmd->add_option("--size", o.size, "Image size WxH")->capture_default_str();
  cmd->add_option("--seed", o.seed, "Random seed (the output depends only on seed and parameters)")
      ->capture_default_str();
  cmd->add_option("--threads", o.threads, "Worker threads (0 = all cores)")->capture_default_str();
  cmd->add_option("--focal", o.p.focal_px, "Focal length in px (0 = 1035.03 * width / 1280, like SCARED)")
      ->capture_default_str();
  cmd->add_option("--baseline", o.p.baseline_mm, "Stereo baseline in mm")->capture_default_str();
  cmd->add_option("--depth-min", o.p.depth_min_mm, "Nearest surface depth in mm")->capture_default_str();
  cmd->add_option("--depth-max", o.p.depth_max_mm, "Farthest surface depth in mm")->capture_default_str();
  cmd->add_option("--tube-probability", o.p.tube_probability, "Share of tubular (lumen) scenes")
      ->capture_default_str();
  cmd->add_option("--noise", o.p.noise_sigma, "Sensor noise sigma in grey levels")->capture_default_str();
  cmd->add_option("--gt-density", o.p.gt_density, "Fraction of pixels with GT (< 1: SCARED-like holes)")
      ->capture_default_str();
  cmd->add_option("--supersample", o.p.supersample, "Rendering samples per pixel per axis")
      ->capture_default_str();
  cmd->add_option("--highlight-threshold", o.p.highlight_threshold,
                  "Grey levels the specular term must add for the highlight mask")
      ->capture_default_str();
  cmd->add_flag("--quiet", o.quiet, "No progress output");
  cmd->callback([] { runSynth(o); });
}

}  // namespace endodepth::cli
