// `endodepth despecular-train`: trains the two-stage specularity network (nets/specular.h) on a synthetic
// folder written by `endodepth synth` (images with and without the specular term, highlight masks), then
// evaluates it against the classical path on the held-out pairs. Writes into --out: weights.safetensors (final),
// checkpoint.safetensors (every --checkpoint-every steps; atomic writes), log.csv (step, losses, lr, time) and
// metrics.json (held-out IoU and PSNR inside the highlight masks for input / classical / net).
#include <fmt/core.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <numbers>
#include <random>

#include "cli/cmd_despecular.h"
#include "cli/common.h"
#include "data/datasets.h"
#include "data/fs.h"
#include "runtime/context.h"
#include "runtime/error.h"
#include "runtime/optim.h"

namespace endodepth::cli {
namespace {

struct TrainOptions {
  DeviceFlags dev;
  std::string data, out;
  int steps = 2000;
  std::string crop = "128x128";  // HxW
  int batch = 4;
  float lr = 1e-3f;
  float weight_decay = 1e-4f;
  float clip = 1.0f;
  double val_fraction = 0.1;
  int checkpoint_every = 250;
  int log_every = 25;
  int max_samples = 0;  // 0 = all
  std::uint64_t seed = 1;
  std::string eval_weights;  // --eval: no training, evaluate these weights on every pair of --data
  nets::SpecularNetConfig net;
  nets::SpecularLossWeights loss;
};

struct View {
  cv::Mat img, clean, mask;
};

struct Figures {
  double iou_classical = 0, iou_net = 0;
  double psnr_input = 0, psnr_classical = 0, psnr_net = 0;
  double seconds_classical = 0, seconds_net = 0;
  std::size_t views = 0;
};

double pooledPsnr(double sse, double n) {
  return sse > 0 ? 10.0 * std::log10(255.0 * 255.0 * n / sse) : INFINITY;
}

Figures evaluate(const std::vector<View>& views, const nets::SpecularNet& net) {
  Figures f;
  double inter_c = 0, uni_c = 0, inter_n = 0, uni_n = 0, sse_i = 0, sse_c = 0, sse_n = 0, cnt = 0;
  for (const View& v : views) {
    double s = 0, c = 0;
    data::squaredErrorInMask(v.img, v.clean, v.mask, s, c);
    sse_i += s;
    cnt += c;
    cv::Mat mc, mn;
    auto t0 = std::chrono::steady_clock::now();
    const cv::Mat rc = despecular(v.img, DespecularMethod::Classical, nullptr, &mc);
    auto t1 = std::chrono::steady_clock::now();
    const cv::Mat rn = despecular(v.img, DespecularMethod::Net, &net, &mn);
    auto t2 = std::chrono::steady_clock::now();
    f.seconds_classical += std::chrono::duration<double>(t1 - t0).count();
    f.seconds_net += std::chrono::duration<double>(t2 - t1).count();
    data::squaredErrorInMask(rc, v.clean, v.mask, s, c);
    sse_c += s;
    data::squaredErrorInMask(rn, v.clean, v.mask, s, c);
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

std::string fmtTime(double s) {
  if (s < 90) return fmt::format("{:.0f} s", s);
  if (s < 5400) return fmt::format("{:.1f} min", s / 60);
  return fmt::format("{:.1f} h", s / 3600);
}

void report(const TrainOptions& o, const Figures& f, std::size_t train_views, double train_s,
            std::int64_t parameters, const std::string& device) {
  fmt::print(
      "held-out {} views (full size): detection IoU classical {:.3f}, net {:.3f}; PSNR inside the highlight "
      "masks: "
      "input {:.2f} dB, classical {:.2f} dB, net {:.2f} dB; time per view classical {:.3f} s, net {:.3f} s\n",
      f.views, f.iou_classical, f.iou_net, f.psnr_input, f.psnr_classical, f.psnr_net, f.seconds_classical,
      f.seconds_net);
  nlohmann::json j;
  j["data"] = o.data;
  if (!o.eval_weights.empty()) j["weights"] = o.eval_weights;
  j["train_views"] = train_views;
  j["heldout_views"] = f.views;
  j["steps"] = o.eval_weights.empty() ? o.steps : 0;
  j["batch"] = o.batch;
  j["lr"] = o.lr;
  j["seed"] = o.seed;
  j["train_seconds"] = train_s;
  j["device"] = device;
  j["parameters"] = parameters;
  j["iou"] = {{"classical", f.iou_classical}, {"net", f.iou_net}};
  j["psnr_in_masks_db"] = {{"input", f.psnr_input}, {"classical", f.psnr_classical}, {"net", f.psnr_net}};
  j["seconds_per_view"] = {{"classical", f.seconds_classical}, {"net", f.seconds_net}};
  std::ofstream((data::fs::path(o.out) / "metrics.json").string()) << j.dump(2) << "\n";
}

void runTrain(TrainOptions& o) {
  int ch = 0, cw = 0;
  char x = 0, extra = 0;
  if (std::sscanf(o.crop.c_str(), "%d%c%d%c", &ch, &x, &cw, &extra) != 3 || x != 'x' || ch <= 0 || cw <= 0) {
    throw Error(fmt::format("--crop must look like HxW (e.g. 128x128), got '{}'", o.crop));
  }
  o.net.validate();
  const int mult = 1 << o.net.depth;
  if (ch % mult != 0 || cw % mult != 0) {
    throw Error(fmt::format("--crop {}: both sides must be multiples of {} (2^depth)", o.crop, mult));
  }
  if (!data::fs::is_directory(o.data)) throw Error(fmt::format("--data {}: no such folder", o.data));
  const auto ds = data::openDataset(o.data, "folder");
  std::size_t n = ds->size();
  if (o.max_samples > 0) n = std::min(n, static_cast<std::size_t>(o.max_samples));
  if (n < (o.eval_weights.empty() ? 2u : 1u)) {
    throw Error(fmt::format("--data {}: need at least 2 pairs (training + held-out), found {}", o.data, n));
  }
  const bool eval_only = !o.eval_weights.empty();
  const std::size_t n_val =
      eval_only ? n
                : std::clamp<std::size_t>(
                      static_cast<std::size_t>(std::ceil(o.val_fraction * static_cast<double>(n))), 1, n - 1);
  const std::size_t n_train = n - n_val;
  std::vector<View> train, val;
  for (std::size_t i = 0; i < n; ++i) {
    const data::Sample s = ds->load(i);
    if (s.left_clean.empty() || s.highlight_left.empty() || s.right_clean.empty() ||
        s.highlight_right.empty()) {
      throw Error(
          fmt::format("--data {}: sample {} has no clean images / highlight masks (need left_clean/ "
                      "right_clean/ highlight_left/ "
                      "highlight_right/, as `endodepth synth` writes)",
                      o.data, s.name));
    }
    if (!eval_only && (s.left.rows < ch || s.left.cols < cw)) {
      throw Error(fmt::format("--data {}: sample {} ({}x{}) is smaller than the crop {}", o.data, s.name,
                              s.left.cols, s.left.rows, o.crop));
    }
    auto& dst = i < n_train ? train : val;
    dst.push_back({s.left, s.left_clean, s.highlight_left});
    dst.push_back({s.right, s.right_clean, s.highlight_right});
  }

  applyDeviceFlags(o.dev);
  auto& ctx = Context::global();
  data::fs::create_directories(o.out);
  if (eval_only) {
    const auto net = nets::loadSpecularNet(o.eval_weights);
    net->eval();
    const Figures f = evaluate(val, *net);
    report(o, f, 0, 0.0, net->parameterCount(), ctx.device().name);
    return;
  }
  nets::SpecularNet net(o.seed, o.net);
  net.train();
  AdamW opt(net.parameters(), AdamWOptions{.lr = o.lr, .beta1 = 0.5f, .weight_decay = o.weight_decay});
  fmt::print(
      "despecular-train on [{}] {}: {} training / {} held-out views from {}, crop {}x{} (HxW), batch {}, {} "
      "steps, "
      "{} parameters\n",
      ctx.device().id(), ctx.device().name, train.size(), val.size(), o.data, ch, cw, o.batch, o.steps,
      net.parameterCount());
  std::ofstream log((data::fs::path(o.out) / "log.csv").string());
  log << "step,loss,bce,l1,lr,grad_norm,seconds\n";
  std::mt19937_64 rng(o.seed);
  const auto t0 = std::chrono::steady_clock::now();
  double run_loss = 0, run_bce = 0, run_l1 = 0;
  int run_n = 0;
  for (int step = 1; step <= o.steps; ++step) {
    // Cosine decay to 5% of the initial rate.
    const double prog = static_cast<double>(step - 1) / std::max(1, o.steps - 1);
    opt.setLr(static_cast<float>(o.lr * (0.05 + 0.95 * 0.5 * (1 + std::cos(std::numbers::pi * prog)))));
    std::vector<cv::Mat> imgs, cleans, masks;
    for (int b = 0; b < o.batch; ++b) {
      const View& v = train[std::uniform_int_distribution<std::size_t>(0, train.size() - 1)(rng)];
      const int top = std::uniform_int_distribution<int>(0, v.img.rows - ch)(rng);
      const int left = std::uniform_int_distribution<int>(0, v.img.cols - cw)(rng);
      const cv::Rect r(left, top, cw, ch);
      cv::Mat a = v.img(r).clone(), c = v.clean(r).clone(), m = v.mask(r).clone();
      const int flip = std::uniform_int_distribution<int>(0, 3)(rng);  // none, h, v, both
      if (flip != 0) {
        const int code = flip == 1 ? 1 : (flip == 2 ? 0 : -1);
        cv::flip(a, a, code);
        cv::flip(c, c, code);
        cv::flip(m, m, code);
      }
      imgs.push_back(a);
      cleans.push_back(c);
      masks.push_back(m);
    }
    const std::int64_t B = o.batch;
    const Tensor xin = Tensor::fromHost(rgbToNetInput(imgs), {B, 3, ch, cw});
    const Tensor clean = Tensor::fromHost(rgbToNetInput(cleans), {B, 3, ch, cw});
    const Tensor gt = Tensor::fromHost(masksToNet(masks), {B, 1, ch, cw});
    const auto out = net.forward(xin);
    const nets::SpecularLoss L = nets::specularLoss(out, gt, clean, o.loss);
    opt.zeroGrad();
    L.total.backward();
    Tensor norm;
    const Tensor coef = clipGradNorm(opt.params(), o.clip, &norm);
    opt.step(coef);
    const bool print = step == 1 || step % o.log_every == 0 || step == o.steps;
    if (print) {
      const float lt = L.total.item(), lb = L.bce.item(), ll = L.l1.item(), gn = norm.item();
      run_loss += lt;
      run_bce += lb;
      run_l1 += ll;
      ++run_n;
      const double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      const double rate = step / el;
      fmt::print("step {:5d}/{}  loss {:.4f}  (bce {:.4f}, l1 {:.4f})  lr {:.2e}  {:.2f} steps/s  ETA {}\n",
                 step, o.steps, lt, lb, ll, opt.lr(), rate, fmtTime((o.steps - step) / rate));
      std::fflush(stdout);
      log << fmt::format("{},{:.6f},{:.6f},{:.6f},{:.6e},{:.4f},{:.1f}\n", step, lt, lb, ll, opt.lr(), gn,
                         el);
      log.flush();
    }
    if (o.checkpoint_every > 0 && step % o.checkpoint_every == 0 && step != o.steps) {
      auto meta = net.metadata();
      meta["step"] = std::to_string(step);
      nets::saveWeights(net, data::fs::path(o.out) / "checkpoint.safetensors", meta);
    }
  }
  const double train_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  auto meta = net.metadata();
  meta["step"] = std::to_string(o.steps);
  meta["seed"] = std::to_string(o.seed);
  const auto weights = data::fs::path(o.out) / "weights.safetensors";
  nets::saveWeights(net, weights, meta);
  fmt::print("despecular-train: {} steps in {}; weights {}\n", o.steps, fmtTime(train_s), weights.string());

  net.eval();
  const Figures f = evaluate(val, net);
  report(o, f, train.size(), train_s, net.parameterCount(), ctx.device().name);
  printProfileIfEnabled(o.dev);
}

}  // namespace

void registerDespecularTrain(CLI::App& app) {
  static TrainOptions o;
  auto* cmd =
      app.add_subcommand("despecular-train",
                         "Train the two-stage specularity network on an `endodepth synth` folder and compare "
                         "it with the classical path on held-out pairs");
  cmd->add_option("--data", o.data, "Synthetic folder (endodepth synth --out ...)")->required();
  cmd->add_option("--out", o.out,
                  "Run folder: weights.safetensors, checkpoint.safetensors, log.csv, metrics.json")
      ->required();
  cmd->add_option("--steps", o.steps, "Optimizer steps")->check(CLI::PositiveNumber)->capture_default_str();
  cmd->add_option("--crop", o.crop, "Random training crop HxW (multiples of 2^depth)")->capture_default_str();
  cmd->add_option("--batch", o.batch, "Crops per step")->check(CLI::PositiveNumber)->capture_default_str();
  cmd->add_option("--lr", o.lr, "AdamW learning rate (cosine decay to 5%)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--weight-decay", o.weight_decay, "AdamW weight decay")->capture_default_str();
  cmd->add_option("--clip", o.clip, "Gradient-norm clipping")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--val-fraction", o.val_fraction, "Fraction of the pairs held out (the last ones)")
      ->check(CLI::Range(0.0, 0.9))
      ->capture_default_str();
  cmd->add_option("--max-samples", o.max_samples, "Use only the first N pairs (0 = all)")
      ->capture_default_str();
  cmd->add_option("--checkpoint-every", o.checkpoint_every, "Steps between checkpoints (0 = none)")
      ->capture_default_str();
  cmd->add_option("--log-every", o.log_every, "Steps between progress lines")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--eval", o.eval_weights,
                  "No training: evaluate these weights against the classical path on every pair of --data "
                  "(metrics.json in --out)");
  cmd->add_option("--seed", o.seed, "Random seed (initialisation, crops)")->capture_default_str();
  cmd->add_option("--base-channels", o.net.base_channels, "Network width")->capture_default_str();
  cmd->add_option("--max-channels", o.net.max_channels, "Network width cap")->capture_default_str();
  cmd->add_option("--depth", o.net.depth, "U-Net levels")->capture_default_str();
  cmd->add_option("--l1-weight", o.loss.l1, "Weight of the L1 image loss")->capture_default_str();
  cmd->add_option("--positive-weight", o.loss.positive_weight, "BCE weight of highlight pixels")
      ->capture_default_str();
  addDeviceFlags(*cmd, o.dev);
  cmd->callback([] { runTrain(o); });
}

}  // namespace endodepth::cli
