// `endodepth eval`: depth MAE / RMSE per sequence and ALL (the paper's Table 1), EPE, 3-px error and occlusion IoU
// of STTR-light or OpenCV's StereoSGBM on a dataset with ground truth (eval/evaluation.h; docs/evaluation.md).
#include <fmt/core.h>

#include <algorithm>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "cli/common.h"
#include "cli/sttr_cli.h"
#include "data/datasets.h"
#include "data/fs.h"
#include "data/scared_sequence.h"
#include "eval/evaluation.h"
#include "eval/report.h"
#include "nets/sttr.h"
#include "runtime/error.h"
#include "specular/stage.h"

namespace endodepth::cli {
namespace {

struct EvalCliOptions {
  std::string dataset, data, model = "sttr-light", weights, out, label;
  float max_depth = -1.0f, max_disp = 0.0f, error_scale = 0.0f;
  int save_frames = 3;
  std::size_t stride = 1, max_frames = 0;
  std::string all = "pixel", table = "text", sgbm_invalid = "fill";
  double hamlyn_baseline_mm = data::kHamlynDefaultBaselineMm, hamlyn_depth_scale = 1.0, png_depth_scale = 1.0;
  bool quiet = false;
  bool report = false;  // --report: report.html (eval/report.h)
  eval::SgbmParams sgbm;
  double scale = 1.0;  // sttr-light: input scale of eval::predictSttr
  std::string memory_budget = "1.5G";
  std::string split;           // Hamlyn: a split file (data::DatasetOptions::hamlyn_split)
  bool fill_occluded = false;  // sttr-light: eval::fillOccluded
  std::string gt_filter = "none";
  data::BilateralGtFilter bilateral;
  double min_gt = -1.0;  // < 0: 0.05 for scared-sequence, 0 otherwise
  DeviceFlags device;
  specular::StageConfig despecular;
};

const std::vector<std::string> kKinds = {"synthetic", "scared",     "scared-sequence", "hamlyn",
                                         "sceneflow", "middlebury", "folder",          "auto"};

std::string joined(const std::vector<std::string>& v) {
  std::string s;
  for (const std::string& x : v) s += (s.empty() ? "" : ", ") + x;
  return s;
}

void runEval(const EvalCliOptions& o) {
  if (std::find(kKinds.begin(), kKinds.end(), o.dataset) == kKinds.end())
    throw Error(fmt::format("--dataset {}: unknown dataset kind (one of {})", o.dataset, joined(kKinds)));
  if (o.model != "sttr-light" && o.model != "sgbm")
    throw Error(fmt::format("--model {}: unknown model (sttr-light, sgbm)", o.model));
  const nets::SttrInferOptions memory = memoryBudgetOf(o.memory_budget);
  const std::string weights =
      o.model == "sttr-light" && o.weights.empty() ? nets::shippedSttrWeights().string() : o.weights;
  if (!weights.empty()) data::requireFile(weights, "--weights");
  std::error_code ec;
  if (!data::fs::is_directory(o.data, ec)) throw Error(fmt::format("--data {}: not a directory", o.data));
  if (o.all != "pixel" && o.all != "frame")
    throw Error(fmt::format("--all {}: must be pixel or frame", o.all));
  eval::TableOptions table;
  table.weighting = o.all == "pixel" ? eval::AllWeighting::Pixel : eval::AllWeighting::Frame;
  if (o.table == "text") {
    table.style = eval::TableStyle::Text;
  } else if (o.table == "markdown") {
    table.style = eval::TableStyle::Markdown;
  } else if (o.table == "latex") {
    table.style = eval::TableStyle::Latex;
  } else {
    throw Error(fmt::format("--table {}: must be text, markdown or latex", o.table));
  }
  eval::SgbmParams sgbm = o.sgbm;
  sgbm.invalid = eval::parseSgbmInvalid(o.sgbm_invalid);
  sgbm.validate();

  if (o.report) eval::requireThreeJs();

  data::DatasetOptions dopt;
  dopt.require_gt = true;  // a sample without GT is an error naming its file
  dopt.hamlyn_baseline_mm = o.hamlyn_baseline_mm;
  dopt.hamlyn_depth_scale = o.hamlyn_depth_scale;
  dopt.hamlyn_split = o.split;
  dopt.png_depth_scale = o.png_depth_scale;
  dopt.gt_filter = data::parseGtFilter(o.gt_filter);
  dopt.bilateral = o.bilateral;
  dopt.min_gt_fraction = o.min_gt >= 0 ? o.min_gt : o.dataset == "scared-sequence" ? 0.05 : 0.0;
  const std::string kind = o.dataset == "synthetic" ? "folder" : o.dataset;
  std::unique_ptr<data::Dataset> ds;
  try {
    ds = data::openAnyDataset(o.data, kind, dopt);
  } catch (const Error& e) {
    throw Error(fmt::format("--data {} (--dataset {}): {}", o.data, o.dataset, e.what()));
  }
  if (ds->size() == 0) throw Error(fmt::format("--data {}: the dataset holds no sample", o.data));
  const std::string out = o.out.empty() ? "runs/eval-" + o.model : o.out;
  data::refuseOutputDir(out, "--out", {{o.data, "--data"}, {weights, "--weights"}, {o.split, "--split"}});
  data::StagedDir staged(out, "eval");

  applyDeviceFlags(o.device);
  const specular::Despecularizer stage(o.despecular);
  std::unique_ptr<eval::Predictor> predictor;
  if (o.model == "sgbm") {
    predictor = std::make_unique<eval::SgbmPredictor>(sgbm);
  } else {
    predictor =
        std::make_unique<eval::SttrPredictor>(std::shared_ptr<nets::SttrLight>(nets::loadSttrModel(weights)),
                                              "sttr-light", o.scale, o.fill_occluded, memory);
  }

  eval::EvalOptions eo;
  eo.max_depth = o.max_depth < 0 ? eval::defaultMaxDepth(ds->kind()) : o.max_depth;
  eo.max_disp = o.max_disp;
  eo.kind_label = o.dataset == "synthetic" ? "synthetic" : ds->kind();
  eo.whole_sequence = data::fs::path(o.data).lexically_normal().filename().string();
  if (eo.whole_sequence.empty() || eo.whole_sequence == ".")
    eo.whole_sequence = data::fs::absolute(o.data).lexically_normal().parent_path().filename().string();
  if (eo.whole_sequence.empty()) eo.whole_sequence = eo.kind_label;
  eo.dataset_root = o.data;
  eo.despecular = &stage;
  eo.out = staged.path();
  eo.save_frames = o.save_frames;
  eo.error_scale_mm = o.error_scale;
  eo.stride = o.stride;
  eo.max_frames = o.max_frames;
  eo.progress = !o.quiet;

  std::fprintf(stderr, "%s\n",
               fmt::format("eval: {} on {} ({} frames, kind {}), max depth {}, despecular {}",
                           predictor->name(), o.data, ds->size(), eo.kind_label,
                           eo.max_depth > 0 ? fmt::format("{} mm", eo.max_depth) : std::string("none"),
                           specular::despecularMethodName(stage.method()))
                   .c_str());
  eval::EvalResult r = eval::evaluate(*ds, *predictor, eo);
  const std::string label = o.label.empty() ? r.model : o.label;
  const std::string text = eval::formatTable({eval::TableRow{label, r}}, table);
  if (o.report) eval::writeReport(staged.path(), eval::evalReport(r, staged.path(), text));
  for (eval::SavedFrame& f : r.saved) f.dir = staged.final() / f.dir.lexically_relative(staged.path());
  eval::writeEvalOutputs(staged.path(), r);
  data::writeFileAtomic(staged.path() / "table.txt", text);
  staged.commit();
  fmt::print("{}", text);
  if (r.all.no_prediction > 0) {
    fmt::print("{} of the GT pixels ({:.2f} %) had no prediction of {}'s own ({})\n", r.all.no_prediction,
               100.0 * r.all.noPredictionShare(), r.model,
               o.model == "sgbm" ? fmt::format("--sgbm-invalid {}", eval::sgbmInvalidName(sgbm.invalid))
               : o.fill_occluded ? std::string("occluded, --fill-occluded: filled from the left, or depth 0")
                                 : std::string("scored as depth 0"));
  }
  if (!r.skipped.empty()) {
    fmt::print("{} of the {} selected frames left out (first: {}: {}); listed in metrics.json\n",
               r.skipped.size(), r.skipped.size() + r.frames.size(), r.skipped.front().name,
               r.skipped.front().reason);
  }
  fmt::print(
      "occlusion IoU {}; {} frames in {:.1f} s; wrote {}/metrics.json, metrics.csv, frames.csv, table.txt, "
      "{} frame folder(s) under {}/frames\n",
      r.all.disp.has_occlusion ? fmt::format("{:.4f}", r.all.disp.iou()) : std::string("n/a"),
      r.frames.size(), r.seconds, out, r.saved.size(), out);
  if (o.report) fmt::print("wrote {}/report.html (open it in a browser)\n", out);
  printProfileIfEnabled(o.device);
}

}  // namespace

void registerEval(CLI::App& app) {
  static EvalCliOptions o;
  auto* cmd = app.add_subcommand(
      "eval",
      "Depth MAE/RMSE (mm) per sequence and ALL (the paper's Table 1), EPE, 3-px error, occlusion IoU of "
      "STTR-light or StereoSGBM on a dataset with GT: metrics.json/.csv, frames.csv, error maps, PLYs");
  cmd->add_option("--dataset", o.dataset,
                  "Dataset kind: " + joined(kKinds) + " (synthetic = endodepth synth output)")
      ->required();
  cmd->add_option("--data", o.data, "Dataset folder (layouts in docs/data.md)")->required();
  cmd->add_option("--model", o.model, "sttr-light or sgbm (OpenCV StereoSGBM, the classical baseline)")
      ->capture_default_str();
  cmd->add_flag(
      "--fill-occluded", o.fill_occluded,
      "sttr-light: give the pixels it predicts occluded the nearest non-occluded disparity to their left "
      "(the left border's: to their right), as --sgbm-invalid fill does for SGBM");
  cmd->add_option(
         "--scale", o.scale,
         "sttr-light: run the network on each pair resized by this factor, the disparity resized back "
         "(0.25 for 1280x1024 frames with the shipped model)")
      ->capture_default_str();
  cmd->add_option(
      "--weights", o.weights,
      "STTR-light weights (.safetensors; default: the shipped models/sttr-light-endo.safetensors)");
  cmd->add_option(
         "--max-depth", o.max_depth,
         "Evaluate GT depth <= MM only (-1 = the dataset's default: 150 scared, 300 hamlyn, none else; "
         "0 = no cap)")
      ->capture_default_str();
  cmd->add_option("--max-disp", o.max_disp, "Leave GT disparity >= PX out of EPE / 3-px (0 = no cap)")
      ->capture_default_str();
  cmd->add_option(
      "--out", o.out,
      "Output folder (default runs/eval-<model>): created, or replaced when an earlier eval wrote "
      "it; written whole or not at all");
  cmd->add_option("--save-frames", o.save_frames,
                  "Frames (evenly spread) with depth/error maps (PNG + EXR) and PLY point clouds")
      ->check(NonNegative)
      ->capture_default_str();
  cmd->add_option("--error-scale", o.error_scale,
                  "Colour scale of the error PNGs in mm (0 = 98th percentile)")
      ->check(NonNegative)
      ->capture_default_str();
  cmd->add_option("--stride", o.stride, "Evaluate every N-th frame")->check(Positive)->capture_default_str();
  cmd->add_option("--max-frames", o.max_frames, "Evaluate at most N frames (0 = all)")->capture_default_str();
  cmd->add_option("--label", o.label, "Row label of the table (default: the model)");
  cmd->add_option("--all", o.all,
                  "Weighting of the table: pixel (sums over pixels) or frame (mean over frames)")
      ->capture_default_str();
  cmd->add_option("--table", o.table, "Table style: text, markdown, latex")->capture_default_str();
  cmd->add_option("--hamlyn-baseline", o.hamlyn_baseline_mm, "Hamlyn stereo baseline in mm")
      ->capture_default_str();
  cmd->add_option(
      "--split", o.split,
      "Hamlyn: a split file, lines '<sequence> <frame index> [l|r]' (e.g. 'rectified08 1749 l'), "
      "frames <sequence>/image01/<10-digit index>.<ext> below --data; only those frames are evaluated");
  cmd->add_option("--hamlyn-depth-scale", o.hamlyn_depth_scale, "Hamlyn uint16 depth: value / scale = mm")
      ->capture_default_str();
  cmd->add_option("--png-depth-scale", o.png_depth_scale, "folder: 16-bit PNG depth/disparity value / scale")
      ->capture_default_str();
  cmd->add_option("--gt-filter", o.gt_filter,
                  "GT filter: none or bilateral (removes GT pixels that disagree with their leave-one-out "
                  "bilateral estimate; docs/data.md)")
      ->capture_default_str();
  cmd->add_option("--gt-bf-radius", o.bilateral.radius, "Bilateral GT filter: window radius (px)")
      ->capture_default_str();
  cmd->add_option("--gt-bf-sigma-space", o.bilateral.sigma_space, "Bilateral GT filter: spatial sigma (px)")
      ->capture_default_str();
  cmd->add_option("--gt-bf-sigma-depth", o.bilateral.sigma_depth, "Bilateral GT filter: depth sigma (mm)")
      ->capture_default_str();
  cmd->add_option("--gt-bf-max-diff", o.bilateral.max_diff_mm,
                  "Bilateral GT filter: remove a pixel more than this many mm from its estimate")
      ->capture_default_str();
  cmd->add_option("--gt-bf-min-weight", o.bilateral.min_weight,
                  "Bilateral GT filter: remove a pixel whose neighbours' weights sum to less (isolated)")
      ->capture_default_str();
  cmd->add_option("--min-gt", o.min_gt,
                  "Leave out frames whose valid GT covers less than this share of the pixels (default: 0.05 "
                  "for scared-sequence, 0 otherwise)");
  cmd->add_flag("--quiet", o.quiet, "No progress lines");
  cmd->add_flag("--report", o.report,
                "Also write report.html (with three.js and report_points.js beside it): the metrics table, "
                "the saved frames' maps and a 3D view of their predicted and GT point clouds, for a browser");
  cmd->add_option("--sgbm-num-disp", o.sgbm.num_disparities,
                  "SGBM numDisparities, multiple of 16 (0 = per frame from 1.1 x the max GT disparity)")
      ->capture_default_str();
  cmd->add_option("--sgbm-block", o.sgbm.block_size,
                  "SGBM blockSize, odd 1..11 (0 = odd(width/160) in 3..11)")
      ->capture_default_str();
  cmd->add_option("--sgbm-p1", o.sgbm.p1, "SGBM P1 (0 = 8*3*block^2)")->capture_default_str();
  cmd->add_option("--sgbm-p2", o.sgbm.p2, "SGBM P2 (0 = 32*3*block^2)")->capture_default_str();
  cmd->add_option("--sgbm-uniqueness", o.sgbm.uniqueness, "SGBM uniquenessRatio (%)")->capture_default_str();
  cmd->add_option("--sgbm-speckle-window", o.sgbm.speckle_window, "SGBM speckleWindowSize (0 = off)")
      ->capture_default_str();
  cmd->add_option("--sgbm-speckle-range", o.sgbm.speckle_range, "SGBM speckleRange")->capture_default_str();
  cmd->add_option("--sgbm-disp12-max-diff", o.sgbm.disp12_max_diff, "SGBM disp12MaxDiff (< 0 = no LR check)")
      ->capture_default_str();
  cmd->add_option("--sgbm-prefilter-cap", o.sgbm.pre_filter_cap, "SGBM preFilterCap")->capture_default_str();
  cmd->add_option("--sgbm-mode", o.sgbm.mode, "SGBM mode: sgbm, hh, 3way, hh4")->capture_default_str();
  cmd->add_option(
         "--sgbm-invalid", o.sgbm_invalid,
         "SGBM pixels without a disparity: fill (nearest valid to the left) or skip (left out, counted)")
      ->capture_default_str();
  addMemoryBudgetFlag(*cmd, o.memory_budget);
  addDespecularFlags(*cmd, o.despecular);
  addDeviceFlags(*cmd, o.device);
  cmd->callback([] { runEval(o); });
}

}  // namespace endodepth::cli
