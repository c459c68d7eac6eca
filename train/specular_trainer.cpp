#include "train/specular_trainer.h"

#include <fmt/core.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <numbers>
#include <optional>

#include "data/datasets.h"
#include "data/fs.h"
#include "data/run_log.h"
#include "nets/checkpoint.h"
#include "runtime/autograd.h"
#include "runtime/context.h"
#include "runtime/error.h"
#include "runtime/optim.h"
#include "specular/classical.h"
#include "specular/stage.h"
#include "train/sampler.h"

namespace fs = std::filesystem;

namespace endodepth::train {

void SpecularTrainConfig::validate() const {
  if (steps <= 0) throw Error(fmt::format("--steps {}: must be positive", steps));
  if (batch <= 0) throw Error(fmt::format("--batch {}: must be positive", batch));
  if (crop_h <= 0 || crop_w <= 0)
    throw Error(fmt::format("--crop {}x{}: both sides must be positive", crop_h, crop_w));
  net.validate();
  const int mult = 1 << net.depth;
  if (crop_h % mult != 0 || crop_w % mult != 0) {
    throw Error(
        fmt::format("--crop {}x{}: both sides must be multiples of {} (2^depth)", crop_h, crop_w, mult));
  }
  if (!(val_fraction >= 0.0 && val_fraction <= 0.9))
    throw Error(fmt::format("--val-fraction {}: must be in [0, 0.9]", val_fraction));
  if (log_every <= 0) throw Error(fmt::format("--log-every {}: must be positive", log_every));
  if (checkpoint_every < 0) throw Error(fmt::format("--checkpoint-every {}: must be >= 0", checkpoint_every));
  if (keep_last < 1) throw Error(fmt::format("keep_last {}: must be >= 1", keep_last));
  if (stop_after < 0) throw Error(fmt::format("--stop-after {}: must be >= 0", stop_after));
}

std::vector<SpecularView> loadSpecularViews(const fs::path& data, std::size_t begin, std::size_t end) {
  if (!fs::is_directory(data)) throw Error(fmt::format("--data {}: no such folder", data.string()));
  const auto ds = data::openDataset(data, "folder");
  end = std::min(end, ds->size());
  std::vector<SpecularView> views;
  for (std::size_t i = begin; i < end; ++i) {
    const data::Sample s = ds->load(i);
    if (s.left_clean.empty() || s.highlight_left.empty() || s.right_clean.empty() ||
        s.highlight_right.empty()) {
      throw Error(fmt::format(
          "--data {}: sample {} has no clean images / highlight masks (need left_clean/ right_clean/ "
          "highlight_left/ highlight_right/, as `endodepth synth` writes)",
          data.string(), s.name));
    }
    views.push_back({s.left, s.left_clean, s.highlight_left});
    views.push_back({s.right, s.right_clean, s.highlight_right});
  }
  return views;
}

namespace {

double pooledPsnr(double sse, double n) {
  return sse > 0 ? 10.0 * std::log10(255.0 * 255.0 * n / sse) : INFINITY;
}

double seconds(std::chrono::steady_clock::time_point a, std::chrono::steady_clock::time_point b) {
  return std::chrono::duration<double>(b - a).count();
}

}  // namespace

SpecularFigures evaluateSpecular(const std::vector<SpecularView>& views, const specular::SpecularNet& net) {
  SpecularFigures f;
  double inter_c = 0, uni_c = 0, inter_n = 0, uni_n = 0, sse_i = 0, sse_c = 0, sse_n = 0, cnt = 0;
  for (const SpecularView& v : views) {
    double s = 0, c = 0;
    specular::squaredErrorInMask(v.img, v.clean, v.mask, s, c);
    sse_i += s;
    cnt += c;
    cv::Mat mc, mn;
    const auto t0 = std::chrono::steady_clock::now();
    const cv::Mat rc = specular::despecular(v.img, specular::DespecularMethod::Classical, nullptr, &mc);
    const auto t1 = std::chrono::steady_clock::now();
    const cv::Mat rn = specular::despecular(v.img, specular::DespecularMethod::Net, &net, &mn);
    const auto t2 = std::chrono::steady_clock::now();
    f.seconds_classical += seconds(t0, t1);
    f.seconds_net += seconds(t1, t2);
    specular::squaredErrorInMask(rc, v.clean, v.mask, s, c);
    sse_c += s;
    specular::squaredErrorInMask(rn, v.clean, v.mask, s, c);
    sse_n += s;
    inter_c += cv::countNonZero(mc & v.mask);
    uni_c += cv::countNonZero(mc | v.mask);
    inter_n += cv::countNonZero(mn & v.mask);
    uni_n += cv::countNonZero(mn | v.mask);
  }
  f.views = views.size();
  f.iou_classical = uni_c > 0 ? inter_c / uni_c : 1.0;
  f.iou_net = uni_n > 0 ? inter_n / uni_n : 1.0;
  f.psnr_input = pooledPsnr(sse_i, cnt);
  f.psnr_classical = pooledPsnr(sse_c, cnt);
  f.psnr_net = pooledPsnr(sse_n, cnt);
  if (!views.empty()) {
    f.seconds_classical /= static_cast<double>(views.size());
    f.seconds_net /= static_cast<double>(views.size());
  }
  return f;
}

namespace {

// A training crop of one view, flipped at random (none, horizontal, vertical, both).
struct Crop {
  cv::Mat img, clean, mask;
};

Crop drawCrop(const std::vector<SpecularView>& views, int ch, int cw, TrainRng& rng) {
  const SpecularView& v =
      views[static_cast<std::size_t>(rng.uniformInt(0, static_cast<std::int64_t>(views.size()) - 1))];
  const int top = static_cast<int>(rng.uniformInt(0, v.img.rows - ch));
  const int left = static_cast<int>(rng.uniformInt(0, v.img.cols - cw));
  const cv::Rect r(left, top, cw, ch);
  Crop c{v.img(r).clone(), v.clean(r).clone(), v.mask(r).clone()};
  const int flip = static_cast<int>(rng.uniformInt(0, 3));
  if (flip != 0) {
    const int code = flip == 1 ? 1 : (flip == 2 ? 0 : -1);
    cv::flip(c.img, c.img, code);
    cv::flip(c.clean, c.clean, code);
    cv::flip(c.mask, c.mask, code);
  }
  return c;
}

// Cosine decay from lr to 5 % of it over the run.
float cosineLr(const SpecularTrainConfig& c, std::int64_t step) {
  const double prog =
      static_cast<double>(step - 1) / static_cast<double>(std::max<std::int64_t>(1, c.steps - 1));
  return static_cast<float>(c.lr * (0.05 + 0.95 * 0.5 * (1 + std::cos(std::numbers::pi * prog))));
}

void writeMetrics(const SpecularTrainConfig& c, const SpecularTrainResult& r, std::int64_t parameters,
                  const fs::path& eval_weights = {}) {
  nlohmann::json j;
  j["data"] = c.data.string();
  if (!eval_weights.empty()) j["weights"] = eval_weights.string();
  j["train_views"] = r.train_views;
  j["heldout_views"] = r.heldout.views;
  j["steps"] = r.final_step;
  j["batch"] = c.batch;
  j["lr"] = c.lr;
  j["seed"] = c.seed;
  j["train_seconds"] = r.train_seconds;
  j["device"] = Context::global().device().name;
  j["parameters"] = parameters;
  const SpecularFigures& f = r.heldout;
  j["iou"] = {{"classical", f.iou_classical}, {"net", f.iou_net}};
  j["psnr_in_masks_db"] = {{"input", f.psnr_input}, {"classical", f.psnr_classical}, {"net", f.psnr_net}};
  j["seconds_per_view"] = {{"classical", f.seconds_classical}, {"net", f.seconds_net}};
  data::writeAtomic(c.out / "metrics.json", [&](const fs::path& tmp) {
    std::ofstream out(tmp);
    out << j.dump(2) << "\n";
    if (!out) throw Error(fmt::format("{}: cannot write", tmp.string()));
  });
}

}  // namespace

SpecularTrainResult trainSpecularNet(const SpecularTrainConfig& config) {
  config.validate();
  SpecularTrainConfig cfg = config;
  const auto say = [&](const std::string& text) {
    if (!cfg.quiet) fmt::print("{}", text);
  };

  // --- run folder, data
  std::optional<fs::path> resume_ckpt;  // chosen below: the newest checkpoint that loads
  if (!cfg.resume.empty()) {
    const bool dir = fs::is_directory(cfg.resume);
    if (dir && !nets::CheckpointKeeper(cfg.resume, 1).latest())
      throw Error(fmt::format("--resume {}: no checkpoint in this folder", cfg.resume.string()));
    if (cfg.out.empty()) {
      cfg.out = dir                                ? cfg.resume
                : cfg.resume.parent_path().empty() ? fs::path(".")
                                                   : cfg.resume.parent_path();
    }
  }
  std::size_t n = data::openDataset(cfg.data, "folder")->size();
  if (cfg.max_samples > 0) n = std::min(n, static_cast<std::size_t>(cfg.max_samples));
  if (n < 2) {
    throw Error(fmt::format("--data {}: need at least 2 pairs (training + held-out), found {}",
                            cfg.data.string(), n));
  }
  const std::size_t n_val = std::clamp<std::size_t>(
      static_cast<std::size_t>(std::ceil(cfg.val_fraction * static_cast<double>(n))), 1, n - 1);
  const std::vector<SpecularView> train = loadSpecularViews(cfg.data, 0, n - n_val);
  const std::vector<SpecularView> val = loadSpecularViews(cfg.data, n - n_val, n);
  for (const SpecularView& v : train) {
    if (v.img.rows < cfg.crop_h || v.img.cols < cfg.crop_w) {
      throw Error(fmt::format("--data {}: its images ({}x{}) are smaller than the crop {}x{}",
                              cfg.data.string(), v.img.cols, v.img.rows, cfg.crop_h, cfg.crop_w));
    }
  }
  fs::create_directories(cfg.out);
  nets::CheckpointKeeper keeper(cfg.out, cfg.keep_last);
  if (cfg.resume.empty() && keeper.latest()) {
    throw Error(
        fmt::format("--out {}: the folder already holds checkpoints of a run; continue it with --resume {}",
                    cfg.out.string(), cfg.out.string()));
  }

  // --- model, optimizer, state
  specular::SpecularNet net(cfg.seed, cfg.net);
  net.train();
  AdamW opt(net.parameters(), AdamWOptions{.lr = cfg.lr, .beta1 = 0.5f, .weight_decay = cfg.weight_decay});
  TrainRng rng(cfg.seed);
  nets::TrainState st;
  if (!cfg.resume.empty()) {
    const nets::ResumeChoice choice = nets::resumeNewestValid(cfg.resume, [&](const fs::path& p) {
      nets::TrainState s = nets::loadCheckpoint(p, net, opt);
      TrainRng r = rng;
      r.setState(s.rng);
      st = std::move(s);
      rng = r;
    });
    for (const auto& [p, why] : choice.skipped) {
      std::fflush(stdout);
      fmt::print(stderr, "warning: --resume: skipped a checkpoint that does not load: {}\n", why);
    }
    resume_ckpt = choice.checkpoint;
  }
  const std::int64_t start = st.step;
  auto& ctx = Context::global();
  say(fmt::format(
      "despecular-train on [{}] {}: {} training / {} held-out views from {}, crop {}x{} (HxW), batch {}, "
      "steps {} -> {}, {} parameters\n",
      ctx.device().id(), ctx.device().name, train.size(), val.size(), cfg.data.string(), cfg.crop_h,
      cfg.crop_w, cfg.batch, start, cfg.steps, net.parameterCount()));

  SpecularTrainResult res;
  res.start_step = start;
  res.train_views = train.size();
  res.log_csv = cfg.out / "log.csv";
  data::CsvLog log(res.log_csv, {"step", "loss", "bce", "l1", "lr", "grad_norm", "seconds"},
                   resume_ckpt ? start : -1);
  std::optional<data::Progress> progress;
  if (!cfg.quiet) progress.emplace(cfg.steps, start, cfg.progress_interval_s);
  const auto t0 = std::chrono::steady_clock::now();
  const std::int64_t B = cfg.batch;
  const std::int64_t last = cfg.stop_after > 0 ? std::min(cfg.steps, cfg.stop_after) : cfg.steps;
  res.final_step = start;
  for (std::int64_t step = start + 1; step <= last; ++step) {
    // --- next batch
    opt.setLr(cosineLr(cfg, step));
    std::vector<cv::Mat> imgs, cleans, masks;
    for (int b = 0; b < cfg.batch; ++b) {
      Crop c = drawCrop(train, cfg.crop_h, cfg.crop_w, rng);
      imgs.push_back(std::move(c.img));
      cleans.push_back(std::move(c.clean));
      masks.push_back(std::move(c.mask));
    }
    const Tensor xin = Tensor::fromHost(specular::rgbToNetInput(imgs), {B, 3, cfg.crop_h, cfg.crop_w});
    const Tensor clean = Tensor::fromHost(specular::rgbToNetInput(cleans), {B, 3, cfg.crop_h, cfg.crop_w});
    const Tensor gt = Tensor::fromHost(specular::masksToNet(masks), {B, 1, cfg.crop_h, cfg.crop_w});
    // --- forward, backward, clip, step
    const specular::SpecularLoss L = specular::specularLoss(net.forward(xin), gt, clean, cfg.loss);
    opt.zeroGrad();
    L.total.backward();
    Tensor norm;
    const Tensor coef = clipGradNorm(opt.params(), cfg.clip, &norm);
    // Checked at every step, before the optimizer step: the weights (and the checkpoints) never see a NaN.
    const double lt = L.total.item(), gn = norm.item();
    if (!std::isfinite(lt) || !std::isfinite(gn)) {
      clearTape();
      const std::optional<fs::path> good = keeper.latestValid();
      throw Error(
          fmt::format("despecular-train: step {}: non-finite loss ({}) or gradient norm ({}); stopped before "
                      "the optimizer "
                      "step; last good checkpoint: {}",
                      step, lt, gn, good ? good->string() : std::string("none")));
    }
    opt.step(coef);
    // --- log
    if (step == start + 1 || step % cfg.log_every == 0 || step == cfg.steps) {
      const double lb = L.bce.item(), ll = L.l1.item();
      log.row({static_cast<double>(step), lt, lb, ll, opt.lr(), gn,
               seconds(t0, std::chrono::steady_clock::now())});
      if (progress) progress->update(step, {{"loss", lt}, {"bce", lb}, {"l1", ll}, {"lr", opt.lr()}});
    }
    // --- checkpoint
    if ((cfg.checkpoint_every > 0 && step % cfg.checkpoint_every == 0) || step == last) {
      st.step = step;
      st.rng = rng.state();
      res.last_checkpoint = keeper.save(net, opt, st);
    }
    res.final_step = step;
  }
  res.train_seconds = seconds(t0, std::chrono::steady_clock::now());
  if (res.final_step < cfg.steps) {
    say(fmt::format(
        "despecular-train: stopped after step {} of {} (--stop-after); continue with --resume {}\n",
        res.final_step, cfg.steps, cfg.out.string()));
    return res;
  }
  res.finished = true;
  res.final_step = std::max(start, cfg.steps);
  auto meta = net.metadata();
  meta["step"] = std::to_string(res.final_step);
  meta["seed"] = std::to_string(cfg.seed);
  res.weights = cfg.out / "weights.safetensors";
  nets::saveWeights(net, res.weights, meta);
  say(fmt::format("despecular-train: step {} of {} in {}; weights {}\n", res.final_step, cfg.steps,
                  data::Progress::formatDuration(res.train_seconds), res.weights.string()));

  net.eval();
  res.heldout = evaluateSpecular(val, net);
  writeMetrics(cfg, res, net.parameterCount());
  return res;
}

SpecularTrainResult evaluateSpecularWeights(const SpecularTrainConfig& config, const fs::path& weights) {
  SpecularTrainConfig cfg = config;
  std::size_t n = data::openDataset(cfg.data, "folder")->size();
  if (cfg.max_samples > 0) n = std::min(n, static_cast<std::size_t>(cfg.max_samples));
  if (n < 1) throw Error(fmt::format("--data {}: no pair to evaluate", cfg.data.string()));
  const std::vector<SpecularView> views = loadSpecularViews(cfg.data, 0, n);
  const auto net = specular::loadSpecularNet(weights);
  net->eval();
  fs::create_directories(cfg.out);
  SpecularTrainResult res;
  res.weights = weights;
  res.heldout = evaluateSpecular(views, *net);
  writeMetrics(cfg, res, net->parameterCount(), weights);
  return res;
}

}  // namespace endodepth::train
