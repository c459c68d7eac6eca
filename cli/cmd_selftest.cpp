// `endodepth selftest`: a short end-to-end exercise of the runtime - device choice, kernel loading, autograd
// through matmul/ReLU/element-wise ops/mean, gradient clipping and AdamW - fitting a small two-layer network
// to a random teacher network. It prints progress and checks that the loss fell: below the first step's loss for
// any step count, and to at most half of it from kConvergenceSteps steps on.
#include <fmt/core.h>

#include <chrono>
#include <random>

#include "cli/common.h"
#include "runtime/autograd.h"
#include "runtime/context.h"
#include "runtime/ops.h"
#include "runtime/optim.h"

namespace endodepth::cli {
namespace {

// From this many steps on, the default problem's loss falls well below half of the first step's loss (about 20x in
// 200 steps); fewer steps are only checked for a loss that fell at all.
constexpr int kConvergenceSteps = 50;

struct SelftestOptions {
  DeviceFlags dev;
  int steps = 200;
  int batch = 256;
  int hidden = 64;
  unsigned seed = 1;
};

std::vector<float> randn(std::mt19937& rng, std::size_t n, float stddev) {
  std::normal_distribution<float> d(0.0f, stddev);
  std::vector<float> v(n);
  for (auto& x : v) x = d(rng);
  return v;
}

void runSelftest(const SelftestOptions& o) {
  applyDeviceFlags(o.dev);
  auto& ctx = Context::global();
  fmt::print("endodepth selftest on [{}] {} ({}, {})\n", ctx.device().id(), ctx.device().name,
             ctx.device().platform_name, ctx.device().opencl_c_version);
  const int in = 16, out = 4;
  std::mt19937 rng(o.seed);
  // Teacher: t = relu(X A) B; student has its own random weights.
  const Tensor X = Tensor::fromHost(randn(rng, static_cast<std::size_t>(o.batch) * in, 1.0f), {o.batch, in});
  Tensor target;
  {
    NoGradGuard ng;
    const Tensor A = Tensor::fromHost(randn(rng, in * 32, 0.5f), {in, 32});
    const Tensor B = Tensor::fromHost(randn(rng, 32 * out, 0.5f), {32, out});
    target = matmul(relu(matmul(X, A)), B);
  }
  Tensor W1 =
      Tensor::fromHost(randn(rng, static_cast<std::size_t>(in) * o.hidden, 0.25f), {in, o.hidden}, true);
  Tensor W2 =
      Tensor::fromHost(randn(rng, static_cast<std::size_t>(o.hidden) * out, 0.1f), {o.hidden, out}, true);
  AdamW opt({W1, W2}, AdamWOptions{.lr = 1e-2f, .weight_decay = 1e-4f});
  const Tensor neg_target = scale(target, -1.0f);

  // The loss is evaluated before each step (the first one at the starting weights) and once more after the last
  // step, so that even one step can be judged.
  auto lossNow = [&] {
    NoGradGuard ng;
    const Tensor diff = add(matmul(relu(matmul(X, W1)), W2), neg_target);
    return mean(mul(diff, diff)).item();
  };
  float first = 0.0f;
  const auto t0 = std::chrono::steady_clock::now();
  for (int step = 1; step <= o.steps; ++step) {
    const Tensor pred = matmul(relu(matmul(X, W1)), W2);
    const Tensor diff = add(pred, neg_target);
    const Tensor loss = mean(mul(diff, diff));
    opt.zeroGrad();
    loss.backward();
    const Tensor coef = clipGradNorm(opt.params(), 10.0f);
    opt.step(coef);
    if (step == 1 || step % 25 == 0 || step == o.steps) {
      const float l = loss.item();  // synchronises; only when printing
      if (step == 1) first = l;
      const double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      const double rate = step / el;
      fmt::print("step {:4d}/{}  loss {:.6f}  {:.1f} steps/s  ETA {:.1f} s\n", step, o.steps, l, rate,
                 (o.steps - step) / rate);
    }
  }
  const float last = lossNow();
  const auto stats = ctx.pool()->stats();
  fmt::print(
      "loss {:.6f} -> {:.6f} after {} step{} ({:.1f}x lower); {} program builds; device memory peak "
      "{:.2f} MiB, {} driver allocations, {} pool reuses\n",
      first, last, o.steps, o.steps == 1 ? "" : "s", first / std::max(last, 1e-30f), ctx.programBuilds(),
      static_cast<double>(stats.peak_bytes_in_use) / (1 << 20), stats.driver_allocations, stats.reuses);
  printProfileIfEnabled(o.dev);
  if (!(last < first)) {  // NaN included
    throw Error(fmt::format(
        "selftest: the loss did not fall ({} -> {} in {} step{}); the device's kernels may be broken", first,
        last, o.steps, o.steps == 1 ? "" : "s"));
  }
  if (o.steps >= kConvergenceSteps && !(last < 0.5f * first)) {
    throw Error(fmt::format(
        "selftest: the loss fell only {:.2f}x ({} -> {}) in {} steps; a correct device more than halves it "
        "from {} steps on with the default --batch / --hidden, so its arithmetic may be inaccurate",
        first / last, first, last, o.steps, kConvergenceSteps));
  }
  if (o.steps < kConvergenceSteps) {
    fmt::print("selftest OK (the loss fell; the convergence check needs --steps >= {})\n", kConvergenceSteps);
  } else {
    fmt::print("selftest OK\n");
  }
}

}  // namespace

void registerSelftest(CLI::App& app) {
  static SelftestOptions o;
  auto* cmd = app.add_subcommand("selftest",
                                 "Exercise the runtime end to end: fit a small network with autograd and "
                                 "AdamW on the chosen device");
  addDeviceFlags(*cmd, o.dev);
  cmd->add_option("--steps", o.steps,
                  fmt::format("Optimizer steps; the loss must fall, and from {} steps on fall below half of "
                              "the first step's loss",
                              kConvergenceSteps))
      ->check(Positive)
      ->capture_default_str();
  cmd->add_option("--batch", o.batch, "Samples")->check(Positive)->capture_default_str();
  cmd->add_option("--hidden", o.hidden, "Hidden units")->check(Positive)->capture_default_str();
  cmd->add_option("--seed", o.seed, "Random seed")->capture_default_str();
  cmd->callback([] { runSelftest(o); });
}

}  // namespace endodepth::cli
