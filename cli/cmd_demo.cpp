// `endodepth demo`: the product's main job on the embedded default dataset, end to end and small enough for two
// CPU cores (the README's Quick start runs it):
//   1. render a small synthetic endoscopic stereo set (data/synth.h): training and test pairs with exact GT;
//   2. train STTR-light with STTR's losses + 0.05 L_OP (train/trainer.h), validating on the test pairs;
//   3. evaluate the untrained (seeded) model, the trained model, the shipped model (models/, when found) and
//      OpenCV's StereoSGBM on the test pairs
//      (eval/evaluation.h) and print the comparison in the paper's Table 1 layout;
//   4. leave depth maps (EXR + colour PNG), error maps, coloured point clouds (PLY), log.csv and curves.png in --out.
// It fails (non-zero exit) when training did not lower the test depth MAE below the untrained model's.
#include <fmt/core.h>

#include <chrono>
#include <memory>
#include <tuple>

#include "cli/common.h"
#include "cli/sttr_cli.h"
#include "data/datasets.h"
#include "data/fs.h"
#include "data/synth.h"
#include "eval/evaluation.h"
#include "runtime/context.h"
#include "runtime/error.h"
#include "train/trainer.h"

namespace endodepth::cli {
namespace {

struct DemoOptions {
  DeviceFlags dev;
  std::string out = "demo";
  std::string size = "192x128";  // W x H, as `endodepth synth --size`
  int train_pairs = 96, test_pairs = 8;
  std::int64_t steps = 300;
  float lr = 1e-4f;
  float op_weight = 0.05f;
  std::uint64_t seed = 1;
  bool quiet = false;
};

double secondsSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

void runDemo(const DemoOptions& o) {
  if (o.steps <= 0) throw Error(fmt::format("--steps {}: must be > 0", o.steps));
  if (o.train_pairs < 1) throw Error(fmt::format("--train-pairs {}: must be >= 1", o.train_pairs));
  if (o.test_pairs < 1) throw Error(fmt::format("--test-pairs {}: must be >= 1", o.test_pairs));
  data::SynthParams sp;
  sp.kind = data::SynthKind::Endo;  // smooth walls and tubes: the quick demonstration's data
  {
    const auto x = o.size.find('x');
    try {
      if (x == std::string::npos) throw std::invalid_argument("no x");
      std::size_t a = 0, b = 0;
      sp.width = std::stoi(o.size.substr(0, x), &a);
      sp.height = std::stoi(o.size.substr(x + 1), &b);
      if (a != x || b != o.size.size() - x - 1) throw std::invalid_argument("trailing");
    } catch (const std::exception&) {
      throw Error(fmt::format("--size {}: expected WxH, e.g. 192x128", o.size));
    }
    if (sp.width < nets::kSttrMinSize || sp.height < nets::kSttrMinSize) {
      throw Error(fmt::format("--size {}: STTR-light needs at least {}x{}", o.size, nets::kSttrMinSize,
                              nets::kSttrMinSize));
    }
    sp.validate();
  }
  applyDeviceFlags(o.dev);
  auto& ctx = Context::global();
  const auto t0 = std::chrono::steady_clock::now();
  fmt::print("endodepth demo on [{}] {} ({}, OpenCL C {})\n", ctx.device().id(), ctx.device().name,
             ctx.device().platform_name, ctx.device().opencl_c_version);
  const data::fs::path out(o.out), train_dir = out / "data" / "train", test_dir = out / "data" / "test";
  // The demo owns its folder: a second run replaces the first one's data, run and evaluation.
  for (const char* sub : {"data", "run", "eval"}) {
    if (data::fs::exists(out / sub)) {
      fmt::print("replacing the previous demo's {}\n", (out / sub).string());
      data::fs::remove_all(out / sub);
    }
  }

  fmt::print("[1/3] synthetic endoscopic stereo data: {} training + {} test pairs at {}x{} -> {}\n",
             o.train_pairs, o.test_pairs, sp.width, sp.height, (out / "data").string());
  data::writeSynthDataset(train_dir, sp, static_cast<std::size_t>(o.train_pairs), o.seed);
  data::writeSynthDataset(test_dir, sp, static_cast<std::size_t>(o.test_pairs), o.seed + 1000003);
  fmt::print("      {:.1f} s\n", secondsSince(t0));

  train::TrainConfig tc;
  tc.dataset = "synthetic";
  tc.data = train_dir;
  tc.val_data = test_dir;
  tc.out = out / "run";
  tc.steps = o.steps;
  tc.crop_h = 0;  // whole images
  tc.crop_w = 0;
  tc.lr = o.lr;
  tc.loss.op_weight = o.op_weight;
  tc.seed = o.seed;
  tc.val_every = static_cast<int>(std::max<std::int64_t>(1, o.steps / 5));
  tc.checkpoint_every = tc.val_every;
  tc.quiet = o.quiet;
  fmt::print("[2/3] training STTR-light with STTR's losses + {} L_OP: {} steps, lr {}, seed {} -> {}\n",
             o.op_weight, o.steps, o.lr, o.seed, tc.out.string());
  const train::TrainResult tr = train::runTraining(tc);

  fmt::print("[3/3] evaluation on the {} test pairs\n", o.test_pairs);
  const std::unique_ptr<data::Dataset> test = data::openDataset(test_dir, "folder");
  eval::EvalOptions eo;
  eo.kind_label = "synthetic";
  eo.dataset_root = test_dir.string();
  eo.progress = !o.quiet;
  eo.save_frames = std::min(3, o.test_pairs);
  std::vector<eval::TableRow> rows;
  {
    nets::Initializer init(0);
    auto untrained = std::make_shared<nets::SttrLight>(init);
    nets::initSttrWeights(*untrained, o.seed);
    untrained->eval();
    eval::SttrPredictor p(untrained, "STTR-light, untrained");
    eo.out.clear();  // no frames for the untrained model
    rows.push_back({p.name(), eval::evaluate(*test, p, eo)});
  }
  {
    auto model = std::shared_ptr<nets::SttrLight>(nets::loadSttrModel(tr.final_weights.string()));
    model->eval();
    eval::SttrPredictor p(model, "STTR-light + L_OP");
    eo.out = out / "eval" / "sttr";
    rows.push_back({p.name(), eval::evaluate(*test, p, eo)});
    eval::writeEvalOutputs(eo.out, rows.back().result);
  }
  // The shipped model (models/sttr-light-endo.safetensors) next to the demo's own, when it is installed.
  data::fs::path shipped;
  try {
    shipped = nets::shippedSttrWeights();
  } catch (const Error& e) {
    fmt::print("      the shipped model is left out: {}\n", e.what());
  }
  if (!shipped.empty()) {
    auto model = std::shared_ptr<nets::SttrLight>(nets::loadSttrModel(shipped));
    model->eval();
    eval::SttrPredictor p(model, "STTR-light, shipped");
    eo.out = out / "eval" / "shipped";
    rows.push_back({p.name(), eval::evaluate(*test, p, eo)});
    eval::writeEvalOutputs(eo.out, rows.back().result);
  }
  {
    eval::SgbmPredictor p;
    eo.out = out / "eval" / "sgbm";
    rows.push_back({"StereoSGBM", eval::evaluate(*test, p, eo)});
    eval::writeEvalOutputs(eo.out, rows.back().result);
  }
  fmt::print("\n{}\n", eval::formatTable(rows));
  const double before = rows[0].result.all.depth.mae(), after = rows[1].result.all.depth.mae();
  fmt::print(
      "training: {} steps at {:.2f} s/step; test depth MAE {:.2f} mm -> {:.2f} mm, RMSE {:.2f} -> {:.2f} mm, "
      "EPE {:.2f} -> {:.2f} px\n",
      tr.final_step, tr.seconds_per_step, before, after, rows[0].result.all.depth.rmse(),
      rows[1].result.all.depth.rmse(), rows[0].result.all.disp.epe(), rows[1].result.all.disp.epe());
  fmt::print(
      "outputs: {} (curves.png, log.csv, final.safetensors), {} (depth maps, error maps, PLY point "
      "clouds, metrics.json/csv)\n",
      tr.run_dir.string(), (out / "eval").string());
  fmt::print("total {:.1f} min\n", secondsSince(t0) / 60.0);
  printProfileIfEnabled(o.dev);
  if (!(after < before)) {
    throw Error(
        fmt::format("demo: training did not lower the test depth MAE ({:.3f} -> {:.3f} mm)", before, after));
  }
  fmt::print("demo OK\n");
}

}  // namespace

void registerDemo(CLI::App& app) {
  static DemoOptions o;
  auto* cmd = app.add_subcommand(
      "demo",
      "The main job on the embedded synthetic dataset: render stereo pairs, train STTR-light with the OP "
      "loss, "
      "evaluate it against its untrained self, the shipped model and StereoSGBM, write depth maps, point "
      "clouds "
      "and curves");
  cmd->add_option("--out", o.out, "Output folder")->capture_default_str();
  cmd->add_option("--size", o.size, "Image size WxH (at least 128x128)")->capture_default_str();
  cmd->add_option("--train-pairs", o.train_pairs, "Training pairs to render")->capture_default_str();
  cmd->add_option("--test-pairs", o.test_pairs, "Test pairs to render")->capture_default_str();
  cmd->add_option("--steps", o.steps, "Training steps")->capture_default_str();
  cmd->add_option("--lr", o.lr, "AdamW learning rate")->capture_default_str();
  cmd->add_option("--op-weight", o.op_weight, "Weight of the OP loss")->capture_default_str();
  cmd->add_option("--seed", o.seed, "Seed of the data, the initialisation and the training")
      ->capture_default_str();
  cmd->add_flag("--quiet", o.quiet, "No per-step progress (the summary is still printed)");
  addDeviceFlags(*cmd, o.dev);
  cmd->callback([] { runDemo(o); });
}

}  // namespace endodepth::cli
