// `endodepth ablation`: the paper's ablation (Table 1) on one dataset - STTR-light trained with STTR's losses
// only, plus L_p2p, plus L_n2n, plus L_OP (= alpha1 L_p2p + alpha2 L_n2n), each with the same seed,
// initialisation, sample order, augmentations and step budget, then evaluated on the same test frames and printed
// as one table (docs/ablation.md). With several seeds (--seeds) every variant is trained once per seed from
// the same initial weights, and the report gives means and standard deviations over the seeds and the paired
// differences to STTR with bootstrap intervals (eval/ablation.h).
//
//   OUT/<variant>/          the run folder of each variant (train/trainer.h) and its evaluation (eval/)
//   OUT/<variant>/seed<S>/  ... of each variant and seed, with several seeds
//   OUT/pretrain/           the optional shared pre-training run (--pretrain-steps; STTR's losses only)
//   OUT/init.safetensors    with several seeds, neither --init nor --pretrain-steps: the initial weights of
//                           every run (the seeded initialisation of the first seed)
//   OUT/ablation.md         the table (Markdown) with the budget, seed and settings
//   OUT/ablation.json/.csv  every variant's ALL figures and per-sequence figures; with several seeds every
//                           seed's figures and the statistics
//   OUT/ablation.png        with several seeds: a point per seed and the mean of each variant
#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>
#include <string>
#include <tuple>
#include <vector>

#include "cli/common.h"
#include "cli/sttr_cli.h"
#include "data/fs.h"
#include "eval/ablation.h"
#include "eval/evaluation.h"
#include "nets/sttr.h"
#include "runtime/error.h"
#include "train/trainer.h"

namespace endodepth::cli {
namespace {

struct AblationFlags {
  DeviceFlags dev;
  std::string dataset = "synthetic";
  std::string data, test, out = "ablation", init;
  std::string crop = "0x0";
  std::int64_t steps = 300;
  std::int64_t pretrain_steps = 0;
  float lr = 1e-4f;
  float op_weight = 0.05f;
  float beta = 0.1f;
  std::uint64_t seed = 1;
  std::string seeds;  // comma-separated; empty = --seed
  double test_split = 0.1;
  int val_every = 0;
  int test_max = 0;
  float max_depth = -1.0f;
  std::string only;  // comma-separated subset of variant keys
  specular::StageConfig despecular;
  bool quiet = false;
};

struct Variant {
  std::string key, label;
  float op_weight, alpha1, alpha2;
};

// The four rows of the paper's Table 1.
std::vector<Variant> variants(float w) {
  return {{"sttr", "STTR", 0.0f, 1.0f, 1.0f},
          {"p2p", "STTR+L_p2p", w, 1.0f, 0.0f},
          {"n2n", "STTR+L_n2n", w, 0.0f, 1.0f},
          {"op", "STTR+L_OP", w, 1.0f, 1.0f}};
}

std::vector<Variant> selected(const AblationFlags& f) {
  std::vector<Variant> all = variants(f.op_weight);
  if (f.only.empty()) return all;
  std::vector<Variant> out;
  std::stringstream ss(f.only);
  std::string key;
  while (std::getline(ss, key, ',')) {
    const auto it = std::find_if(all.begin(), all.end(), [&](const Variant& v) { return v.key == key; });
    if (it == all.end()) {
      throw Error(fmt::format("--only {}: unknown variant '{}' (variants: sttr, p2p, n2n, op)", f.only, key));
    }
    out.push_back(*it);
  }
  if (out.empty()) throw Error(fmt::format("--only '{}': no variant", f.only));
  return out;
}

// --seeds (or --seed): distinct non-negative integers.
std::vector<std::uint64_t> parseSeeds(const AblationFlags& f) {
  if (f.seeds.empty()) return {f.seed};
  std::vector<std::uint64_t> out;
  std::stringstream ss(f.seeds);
  std::string item;
  while (std::getline(ss, item, ',')) {
    std::uint64_t v = 0;
    try {
      if (item.empty() || item.find_first_not_of("0123456789") != std::string::npos) {
        throw std::invalid_argument(item);
      }
      v = std::stoull(item);
    } catch (const std::exception&) {
      throw Error(fmt::format("--seeds {}: '{}' is not a non-negative integer", f.seeds, item));
    }
    if (std::find(out.begin(), out.end(), v) != out.end()) {
      throw Error(fmt::format("--seeds {}: seed {} is given twice", f.seeds, v));
    }
    out.push_back(v);
  }
  if (out.empty() || f.seeds.back() == ',') {
    throw Error(fmt::format("--seeds '{}': expected a comma-separated list of seeds", f.seeds));
  }
  return out;
}

train::TrainConfig baseConfig(const AblationFlags& f, const data::fs::path& out) {
  train::TrainConfig c;
  c.dataset = f.dataset;
  c.data = f.data;
  c.out = out;
  c.init = f.init;
  c.steps = f.steps;
  c.lr = f.lr;
  c.seed = f.seed;
  c.loss.op.beta = f.beta;
  c.despecular = f.despecular;
  c.quiet = f.quiet;
  c.max_depth = f.max_depth;
  if (f.crop == "0x0") {
    c.crop_h = c.crop_w = 0;  // the whole image
  } else {
    std::tie(c.crop_h, c.crop_w) = parseHxW(f.crop, "--crop");
  }
  if (!f.test.empty()) {
    c.val_data = f.test;
  } else {
    c.val_split = f.test_split;
  }
  c.val_every = f.val_every;
  c.val_at_end = false;  // the test frames are evaluated right after training
  c.val_max_samples = f.test_max;
  return c;
}

// One variant's figures at one seed, as ablation.json lists them.
nlohmann::json runJson(const Variant& v, const train::TrainResult& tr, const eval::EvalResult& er,
                       const data::fs::path& metrics) {
  return {{"variant", v.key},
          {"label", v.label},
          {"op_weight", v.op_weight},
          {"alpha1", v.alpha1},
          {"alpha2", v.alpha2},
          {"steps", tr.final_step},
          {"seconds_per_step", tr.seconds_per_step},
          {"mae_mm", er.all.depth.mae()},
          {"rmse_mm", er.all.depth.rmse()},
          {"epe_px", er.all.disp.epe()},
          {"bad3", er.all.disp.badRate()},
          {"weights", tr.final_weights.string()},
          {"metrics", metrics.string()}};
}

nlohmann::json statsJson(const eval::MeanStd& m) {
  auto num = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); };
  return {{"n", m.n}, {"mean", num(m.mean)}, {"std", num(m.sd)}};
}

void runAblation(AblationFlags& f) {
  if (f.steps <= 0) throw Error(fmt::format("--steps {}: must be > 0", f.steps));
  if (f.pretrain_steps < 0) throw Error(fmt::format("--pretrain-steps {}: must be >= 0", f.pretrain_steps));
  if (!(f.op_weight > 0.0f)) throw Error(fmt::format("--op-weight {}: must be > 0", f.op_weight));
  if (f.test.empty() && !(f.test_split > 0.0 && f.test_split <= 0.5)) {
    throw Error(
        fmt::format("--test-split {}: must be in (0, 0.5] when no --test folder is given", f.test_split));
  }
  const std::vector<Variant> vs = selected(f);
  const std::vector<std::uint64_t> seeds = parseSeeds(f);
  const bool multi = seeds.size() > 1;
  f.seed = seeds[0];  // the pre-training's seed and, with one seed, every run's
  const data::fs::path out(f.out);
  // One seed: OUT/<variant>/ as always; several: OUT/<variant>/seed<S>/.
  auto runDir = [&](const Variant& v, std::uint64_t seed) {
    return multi ? out / v.key / fmt::format("seed{}", seed) : out / v.key;
  };
  // Validate every configuration before the first step (a typo should not cost a run).
  baseConfig(f, out / "check").validate();
  // Every run folder must be fresh (the trainer refuses to overwrite a run; say so before the first step).
  std::vector<data::fs::path> folders;
  if (f.pretrain_steps > 0) folders.push_back(out / "pretrain");
  for (const std::uint64_t seed : seeds)
    for (const Variant& v : vs) folders.push_back(runDir(v, seed));
  for (const data::fs::path& dir : folders) {
    if (!data::fs::is_directory(dir)) continue;
    for (const auto& e : data::fs::directory_iterator(dir)) {
      if (e.path().filename().string().rfind("ckpt_", 0) == 0) {
        throw Error(
            fmt::format("--out {}: {} already holds a training run ({}); choose another --out or delete it",
                        f.out, dir.string(), e.path().filename().string()));
      }
    }
  }
  applyDeviceFlags(f.dev);
  data::fs::create_directories(out);
  const auto t0 = std::chrono::steady_clock::now();

  std::string init = f.init;
  if (f.pretrain_steps > 0) {
    train::TrainConfig pre = baseConfig(f, out / "pretrain");
    pre.steps = f.pretrain_steps;
    pre.loss.op_weight = 0.0f;
    pre.val_every = 0;
    if (!f.quiet)
      fmt::print(stderr, "ablation: shared pre-training, {} steps (STTR losses)\n", f.pretrain_steps);
    const train::TrainResult r = train::runTraining(pre);
    init = r.final_weights.string();
  } else if (multi && init.empty()) {
    // The same initial weights for every seed: the seeded initialisation of the first one, drawn once.
    nets::Initializer init0(0);
    nets::SttrLight model(init0);
    nets::initSttrWeights(model, seeds[0]);
    const data::fs::path w = out / "init.safetensors";
    nets::saveSttrWeights(model, w, {{"init_seed", std::to_string(seeds[0])}});
    init = w.string();
  }

  // The test frames: --test, else the held-out tail of --data (the trainer's validation split).
  const std::string kind = f.dataset == "synthetic" ? "folder" : f.dataset;
  const std::unique_ptr<data::Dataset> test_set = data::openDataset(f.test.empty() ? f.data : f.test, kind);
  eval::EvalOptions eo;
  eo.kind_label = f.dataset == "synthetic" ? std::string("synthetic") : test_set->kind();
  eo.dataset_root = f.test.empty() ? f.data : f.test;
  eo.max_depth = f.max_depth >= 0.0f ? f.max_depth : eval::defaultMaxDepth(test_set->kind());
  eo.progress = !f.quiet;
  eo.save_frames = 2;
  std::size_t first = 0;
  if (f.test.empty()) {
    const std::size_t n = test_set->size();
    const auto held = static_cast<std::size_t>(std::ceil(f.test_split * static_cast<double>(n)));
    first = n - std::max<std::size_t>(held, 1);
  }
  struct Subset final : data::Dataset {
    const data::Dataset& base;
    std::size_t first, count;
    Subset(const data::Dataset& b, std::size_t f0, std::size_t c) : base(b), first(f0), count(c) {}
    std::string kind() const override { return base.kind(); }
    std::size_t size() const override { return count; }
    std::string name(std::size_t i) const override { return base.name(first + i); }
    data::Sample load(std::size_t i) const override { return base.load(first + i); }
  };
  const std::size_t count =
      f.test_max > 0 ? std::min<std::size_t>(f.test_max, test_set->size() - first) : test_set->size() - first;
  const Subset test_frames(*test_set, first, count);
  const specular::Despecularizer stage(f.despecular);
  eo.despecular = stage.enabled() ? &stage : nullptr;

  // Seed after seed, every variant (a stopped study leaves whole seeds behind).
  std::vector<eval::AblationRuns> runs;
  for (const Variant& v : vs) runs.push_back({v.key, v.label, {}});
  std::vector<nlohmann::json> run_json(vs.size(), nlohmann::json::array());
  for (const std::uint64_t seed : seeds) {
    for (std::size_t i = 0; i < vs.size(); ++i) {
      const Variant& v = vs[i];
      train::TrainConfig c = baseConfig(f, runDir(v, seed));
      c.init = init;
      c.seed = seed;
      c.loss.op_weight = v.op_weight;
      c.loss.op.alpha1 = v.alpha1;
      c.loss.op.alpha2 = v.alpha2;
      if (!f.quiet) {
        fmt::print(stderr, "ablation: {}{} ({} steps, op weight {}, alpha1 {}, alpha2 {})\n", v.label,
                   multi ? fmt::format(", seed {}", seed) : "", c.steps, v.op_weight, v.alpha1, v.alpha2);
      }
      const train::TrainResult tr = train::runTraining(c);
      auto model = std::shared_ptr<nets::SttrLight>(nets::loadSttrModel(tr.final_weights.string()));
      model->eval();
      eval::SttrPredictor predictor(model, v.label);
      eo.out = runDir(v, seed) / "eval";
      eval::EvalResult er = eval::evaluate(test_frames, predictor, eo);
      eval::writeEvalOutputs(eo.out, er);
      nlohmann::json rj = runJson(v, tr, er, eo.out / "metrics.json");
      if (multi) rj["seed"] = seed;
      run_json[i].push_back(std::move(rj));
      runs[i].runs.push_back(std::move(er));
    }
  }
  const double minutes = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() / 60.0;

  const eval::BootstrapOptions bootstrap;
  std::string seed_text = fmt::format("seed {}", f.seed);
  if (multi) {
    std::vector<std::string> list;
    for (const std::uint64_t s : seeds) list.push_back(std::to_string(s));
    seed_text = fmt::format("seeds {} (sample order and augmentations; the same init for every seed)",
                            fmt::join(list, ", "));
  }
  const std::string settings = fmt::format(
      "dataset {} ({}), test {} ({} frames), {} steps per variant{}, crop {}, lr {}, OP weight {}, beta {}, "
      "{}, init {}, despecular {}; {:.1f} min in all",
      f.dataset, f.data, f.test.empty() ? fmt::format("last {:.0f}% of --data", 100 * f.test_split) : f.test,
      count, f.steps,
      f.pretrain_steps > 0 ? fmt::format(" after {} shared pre-training steps", f.pretrain_steps) : "",
      f.crop == "0x0" ? "whole image" : f.crop, f.lr, f.op_weight, f.beta, seed_text,
      !f.init.empty()        ? f.init
      : f.pretrain_steps > 0 ? "seeded"
      : multi                ? fmt::format("seeded with seed {}, drawn once", seeds[0])
                             : "seeded",
      f.despecular.method, minutes);

  if (!multi) {
    std::vector<eval::TableRow> rows;
    nlohmann::json jv = nlohmann::json::array();
    for (std::size_t i = 0; i < vs.size(); ++i) {
      rows.push_back({vs[i].label, runs[i].runs[0]});
      jv.push_back(run_json[i][0]);
    }
    eval::TableOptions md;
    md.style = eval::TableStyle::Markdown;
    const std::string table = eval::formatTable(rows);
    fmt::print("{}\n{}\n", settings, table);
    data::writeFileAtomic(out / "ablation.md",
                          fmt::format("# Ablation\n\n{}\n\n{}\n", settings, eval::formatTable(rows, md)));
    nlohmann::json j;
    j["settings"] = settings;
    j["steps"] = f.steps;
    j["pretrain_steps"] = f.pretrain_steps;
    j["seed"] = f.seed;
    j["variants"] = jv;
    data::writeFileAtomic(out / "ablation.json", j.dump(2) + "\n");
    std::string csv = "variant,label,mae_mm,rmse_mm,epe_px,bad3\n";
    for (const auto& v : jv) {
      csv += fmt::format("{},{},{:.6f},{:.6f},{:.6f},{:.6f}\n", v["variant"].get<std::string>(),
                         v["label"].get<std::string>(), v["mae_mm"].get<double>(), v["rmse_mm"].get<double>(),
                         v["epe_px"].get<double>(), v["bad3"].get<double>());
    }
    data::writeFileAtomic(out / "ablation.csv", csv);
    printProfileIfEnabled(f.dev);
    return;
  }

  const eval::AblationSummary summary = eval::summarizeAblation(seeds, runs, "sttr", bootstrap);
  fmt::print("{}\n{}", settings, eval::formatAblationText(summary));
  data::writeFileAtomic(out / "ablation.md",
                        fmt::format("# Ablation\n\n{}\n\n{}", settings, eval::formatAblationTables(summary)));
  nlohmann::json j;
  j["settings"] = settings;
  j["steps"] = f.steps;
  j["pretrain_steps"] = f.pretrain_steps;
  j["seeds"] = seeds;
  j["init"] = init.empty() ? nlohmann::json(nullptr) : nlohmann::json(init);
  j["bootstrap"] = {{"resamples", bootstrap.resamples},
                    {"level", bootstrap.level},
                    {"rng_seed", bootstrap.rng_seed},
                    {"statistic", "mean over seeds of MAE(variant) - MAE(baseline), pixel-weighted"},
                    {"resampling", "seeds with replacement, then test frames with replacement within each"}};
  j["baseline"] =
      summary.baseline_key.empty() ? nlohmann::json(nullptr) : nlohmann::json(summary.baseline_key);
  nlohmann::json jv = nlohmann::json::array();
  for (std::size_t i = 0; i < vs.size(); ++i) {
    const eval::AblationVariantSummary& a = summary.variants[i];
    nlohmann::json e = {{"variant", vs[i].key},
                        {"label", vs[i].label},
                        {"op_weight", vs[i].op_weight},
                        {"alpha1", vs[i].alpha1},
                        {"alpha2", vs[i].alpha2},
                        {"runs", run_json[i]},
                        {"mae_mm", statsJson(a.mae_stats)},
                        {"rmse_mm", statsJson(a.rmse_stats)},
                        {"epe_px", statsJson(a.epe_stats)},
                        {"bad3", statsJson(a.bad3_stats)}};
    if (a.paired) {
      e["paired_mae_diff_mm"] = {{"per_seed", a.paired->per_seed},
                                 {"mean", a.paired->mean},
                                 {"ci_low", a.paired->ci_low},
                                 {"ci_high", a.paired->ci_high},
                                 {"baseline_mae_std_mm", summary.baseline_mae_sd},
                                 {"exceeds_noise", a.exceeds_noise},
                                 {"verdict", a.verdict}};
    }
    jv.push_back(std::move(e));
  }
  j["variants"] = jv;
  data::writeFileAtomic(out / "ablation.json", j.dump(2) + "\n");
  data::writeFileAtomic(out / "ablation.csv", eval::formatAblationCsv(summary));
  eval::writeAblationPlot(out / "ablation.png", summary);
  printProfileIfEnabled(f.dev);
}

}  // namespace

void registerAblation(CLI::App& app) {
  static AblationFlags f;
  auto* cmd = app.add_subcommand("ablation",
                                 "The paper's ablation: train STTR-light with STTR's losses, +L_p2p, +L_n2n "
                                 "and +L_OP (same seed, init and "
                                 "budget), evaluate each on the same test frames and print the Table-1-style "
                                 "comparison (docs/ablation.md)");
  cmd->add_option("--dataset", f.dataset, "Dataset kind (as for train)")->capture_default_str();
  cmd->add_option("--data", f.data, "Training dataset folder")->required();
  cmd->add_option("--test", f.test, "Test dataset folder (default: the last --test-split of --data)");
  cmd->add_option("--test-split", f.test_split, "Share of --data held out as test frames without --test")
      ->capture_default_str();
  cmd->add_option("--test-max", f.test_max, "Evaluate at most N test frames (0 = all)")
      ->capture_default_str();
  cmd->add_option("--out", f.out, "Output folder")->capture_default_str();
  cmd->add_option("--steps", f.steps, "Optimizer steps per variant")->capture_default_str();
  cmd->add_option("--pretrain-steps", f.pretrain_steps,
                  "Shared pre-training steps with STTR's losses before the variants fine-tune (0 = none)")
      ->capture_default_str();
  cmd->add_option("--init", f.init, "Initial weights for every variant (default: seeded init)");
  cmd->add_option("--crop", f.crop, "Training crop HxW (0x0 = whole image)")->capture_default_str();
  cmd->add_option("--lr", f.lr, "AdamW learning rate")->capture_default_str();
  cmd->add_option("--op-weight", f.op_weight, "Weight w of the OP terms in the +L variants")
      ->capture_default_str();
  cmd->add_option("--beta", f.beta, "OP loss: weight of the normal smoothness term")->capture_default_str();
  auto* seed =
      cmd->add_option("--seed", f.seed, "Seed of every variant (= --seeds N)")->capture_default_str();
  cmd->add_option(
         "--seeds", f.seeds,
         "Comma-separated seeds: every variant trained once per seed (sample order and augmentations) "
         "from the same initial weights; the report gives means, stds and paired differences to STTR "
         "with bootstrap intervals (docs/ablation.md)")
      ->excludes(seed);
  cmd->add_option(
         "--val-every", f.val_every,
         "Validate on the test frames every N steps during training (0 = never: the evaluation after "
         "training scores the last step)")
      ->capture_default_str();
  cmd->add_option("--max-depth", f.max_depth, "Depth cap of the metrics in mm (< 0: the dataset's default)")
      ->capture_default_str();
  cmd->add_option("--only", f.only, "Comma-separated subset of the variants sttr, p2p, n2n, op");
  cmd->add_flag("--quiet", f.quiet, "No progress output");
  addDespecularFlags(*cmd, f.despecular);
  addDeviceFlags(*cmd, f.dev);
  cmd->callback([] { runAblation(f); });
}

}  // namespace endodepth::cli
