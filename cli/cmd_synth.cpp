// `endodepth synth`: the synthetic stereo generator (data/synth.h; layout and parameters in
// docs/data.md).
#include <fmt/core.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "cli/common.h"
#include "data/fs.h"
#include "data/image_io.h"
#include "data/synth.h"
#include "data/visualize.h"
#include "runtime/error.h"

namespace endodepth::cli {
namespace {

struct SynthCmdOptions {
  std::string out;
  std::size_t count = 100;
  std::string size = "320x256";
  std::string kind = "laparoscopy";
  std::uint64_t seed = 1;
  int threads = 0;
  std::string preview;
  bool quiet = false;
  data::SynthParams p;
};

// A picture of the first pairs (at most 4), one row each: left, right, left depth colour map, left highlight mask.
void writePreview(const SynthCmdOptions& o) {
  std::vector<cv::Mat> rows;
  for (std::size_t i = 0; i < std::min<std::size_t>(o.count, 4); ++i) {
    const data::SynthPair p = data::renderSynthPair(o.p, o.seed, i);
    cv::Mat mask, row;
    cv::cvtColor(p.highlight_left, mask, cv::COLOR_GRAY2RGB);
    cv::hconcat(std::vector<cv::Mat>{p.left, p.right, data::colourDepth(p.depth_mm), mask}, row);
    rows.push_back(row);
  }
  cv::Mat all;
  cv::vconcat(rows, all);
  data::writeImage8(o.preview, all);
}

void runSynth(SynthCmdOptions& o) {
  int w = 0, h = 0;
  char x = 0, extra = 0;
  if (std::sscanf(o.size.c_str(), "%d%c%d%c", &w, &x, &h, &extra) != 3 || x != 'x') {
    throw Error(fmt::format("--size must look like WxH (e.g. 320x256), got '{}'", o.size));
  }
  if (w < 32 || h < 32 || w > 8192 || h > 8192)
    throw Error(fmt::format("--size {}: each side must be in 32..8192 pixels", o.size));
  o.p.width = w;
  o.p.height = h;
  o.p.kind = data::parseSynthKind(o.kind);
  o.p.validate();
  const auto cam = o.p.camera();
  if (!o.quiet) {
    const std::string rig = o.p.perPairRig()
                                ? fmt::format("{} rig drawn per pair", o.p.rig)
                                : fmt::format("fx {:.2f}, baseline {:.4f} mm", cam.fx, cam.baseline_mm);
    const std::string range = o.p.kind == data::SynthKind::Things
                                  ? fmt::format("disparity up to {:.0f} px", o.p.things_disparity_max * w)
                                  : fmt::format("depth {}-{} mm", o.p.depth_min_mm, o.p.depth_max_mm);
    fmt::print("synth: {} {} pairs of {}x{} into {} (seed {}, {}, {})\n", o.count, o.kind, w, h, o.out,
               o.seed, rig, range);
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
  data::StagedDir staged(o.out, "synth");
  data::writeSynthDataset(staged.path(), o.p, o.count, o.seed, o.threads, progress);
  staged.commit();
  const double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (!o.quiet) fmt::print("synth: wrote {} pairs in {:.1f} s\n", o.count, el);
  if (!o.preview.empty()) {
    writePreview(o);
    if (!o.quiet) fmt::print("synth: preview of the first pairs in {}\n", o.preview);
  }
}

}  // namespace

void registerSynth(CLI::App& app) {
  static SynthCmdOptions o;
  auto* cmd =
      app.add_subcommand("synth",
                         "Generate synthetic stereo pairs (laparoscopic scenes, generic solids, smooth "
                         "endoscopic surfaces) with exact depth/disparity GT, occlusion, clean/highlight "
                         "images and highlight masks");
  cmd->add_option("--out", o.out,
                  "Output folder: created, or replaced when an earlier synth wrote it; written whole or not "
                  "at all")
      ->required();
  cmd->add_option("--kind", o.kind,
                  "Scene kind: laparoscopy (organs, instruments, camera effects), things (random solids, "
                  "pre-training), endo (smooth walls and tubes), wall, tube")
      ->check(CLI::IsMember({"laparoscopy", "things", "endo", "wall", "tube"}))
      ->capture_default_str();
  cmd->add_option("--count", o.count, "Number of pairs")->check(Positive)->capture_default_str();
  cmd->add_option("--size", o.size, "Image size WxH")->capture_default_str();
  cmd->add_option("--seed", o.seed, "Random seed (the output depends only on seed and parameters)")
      ->capture_default_str();
  cmd->add_option("--threads", o.threads, "Worker threads (0 = all cores)")->capture_default_str();
  cmd->add_option(
         "--focal", o.p.focal_px,
         "Focal length in px (0 = 1035.03 * width / 1280, like SCARED; laparoscopy: with --rig fixed)")
      ->capture_default_str();
  cmd->add_option("--baseline", o.p.baseline_mm, "Stereo baseline in mm (laparoscopy: with --rig fixed)")
      ->capture_default_str();
  cmd->add_option("--rig", o.p.rig,
                  "laparoscopy: rig per pair, mixed (SCARED- or Hamlyn-like), scared, hamlyn, or fixed "
                  "(--focal, --baseline)")
      ->check(CLI::IsMember({"mixed", "scared", "hamlyn", "fixed"}))
      ->capture_default_str();
  cmd->add_option("--instruments", o.p.instruments_max, "laparoscopy: at most this many instruments per pair")
      ->check(CLI::Range(0, 4))
      ->capture_default_str();
  cmd->add_option("--things-disparity", o.p.things_disparity_max,
                  "things: largest disparity as a share of the width")
      ->capture_default_str();
  cmd->add_flag("--ideal", o.p.ideal,
                "things, laparoscopy: no noise, per-view gain/gamma, blur, haze, vignetting or compression");
  cmd->add_option("--depth-min", o.p.depth_min_mm,
                  "Nearest tissue depth in mm (endo, wall, tube, laparoscopy)")
      ->capture_default_str();
  cmd->add_option("--depth-max", o.p.depth_max_mm,
                  "Farthest tissue depth in mm (endo, wall, tube, laparoscopy)")
      ->capture_default_str();
  cmd->add_option("--tube-probability", o.p.tube_probability, "endo: share of tubular (lumen) scenes")
      ->capture_default_str();
  cmd->add_option("--noise", o.p.noise_sigma, "Sensor noise sigma in grey levels")->capture_default_str();
  cmd->add_option("--gt-density", o.p.gt_density, "Fraction of pixels with GT (< 1: SCARED-like holes)")
      ->capture_default_str();
  cmd->add_option("--supersample", o.p.supersample,
                  "Rendering samples per pixel per axis (things, laparoscopy: at edges)")
      ->capture_default_str();
  cmd->add_option("--highlight-threshold", o.p.highlight_threshold,
                  "Grey levels the specular term must add for the highlight mask")
      ->capture_default_str();
  cmd->add_option("--preview", o.preview,
                  "Also write a PNG of the first 4 pairs: left, right, depth colour map, highlight mask");
  cmd->add_flag("--quiet", o.quiet, "No progress output");
  cmd->callback([] { runSynth(o); });
}

}  // namespace endodepth::cli
