#include "runtime/optim.h"

#include <fmt/format.h>

#include <cmath>

#include "runtime/autograd.h"
#include "runtime/context.h"
#include "runtime/error.h"
#include "runtime/ops.h"

namespace endodepth {
namespace {
constexpr const char* kFile = "optim.cl";
constexpr std::size_t kLocal = 64;
}  // namespace

AdamW::AdamW(std::vector<Tensor> params, AdamWOptions options)
    : params_(std::move(params)), options_(options), state_(params_.size()) {
  for (std::size_t i = 0; i < params_.size(); ++i) {
    if (!params_[i].defined()) throw Error(fmt::format("AdamW: parameter {} is undefined", i));
    if (!params_[i].isLeaf()) {
      throw Error(fmt::format("AdamW: parameter {} ('{}') is not a leaf tensor", i, params_[i].name()));
    }
  }
  if (!(options_.lr >= 0.0f) || !(options_.eps >= 0.0f) ||
      !(options_.beta1 >= 0.0f && options_.beta1 < 1.0f) ||
      !(options_.beta2 >= 0.0f && options_.beta2 < 1.0f) || !(options_.weight_decay >= 0.0f)) {
    throw Error(fmt::format("AdamW: invalid options lr={} betas=({}, {}) eps={} weight_decay={}", options_.lr,
                            options_.beta1, options_.beta2, options_.eps, options_.weight_decay));
  }
  NoGradGuard guard;
  one_ = Tensor::full({}, 1.0f);
}

void AdamW::setLrScale(std::vector<float> scale) {
  if (!scale.empty() && scale.size() != params_.size()) {
    throw Error(
        fmt::format("AdamW: {} learning-rate factors for {} parameters", scale.size(), params_.size()));
  }
  for (float f : scale) {
    if (!(f >= 0.0f) || !std::isfinite(f))
      throw Error(fmt::format("AdamW: learning-rate factor {} is invalid", f));
  }
  lr_scale_ = std::move(scale);
}

void AdamW::step(const Tensor& grad_scale) {
  NoGradGuard guard;
  const Tensor& gs = grad_scale.defined() ? grad_scale : one_;
  for (std::size_t i = 0; i < params_.size(); ++i) {
    const Tensor& p = params_[i];
    const Tensor g = p.grad();
    if (!g.defined()) continue;
    State& st = state_[i];
    if (!st.m.defined()) {
      st.m = Tensor::zeros(p.shape());
      st.v = Tensor::zeros(p.shape());
    }
    st.step += 1;
    const double t = static_cast<double>(st.step);
    const float bc1 = static_cast<float>(1.0 - std::pow(static_cast<double>(options_.beta1), t));
    const float sqrt_bc2 =
        static_cast<float>(std::sqrt(1.0 - std::pow(static_cast<double>(options_.beta2), t)));
    const int n = detail::toInt(p.numel(), "AdamW");
    const float lr = lr_scale_.empty() ? options_.lr : options_.lr * lr_scale_[i];
    launch1d({kFile, "adamw_step"}, n, kLocal, p.buffer(), g.buffer(), st.m.buffer(), st.v.buffer(), n, lr,
             options_.beta1, options_.beta2, options_.eps, options_.weight_decay, bc1, sqrt_bc2, gs.buffer());
  }
}

void AdamW::zeroGrad() {
  for (auto& p : params_) p.zeroGrad();
}

Tensor clipGradNorm(const std::vector<Tensor>& params, float max_norm, Tensor* norm) {
  if (!(max_norm > 0.0f)) throw Error(fmt::format("clipGradNorm: max_norm must be > 0, got {}", max_norm));
  NoGradGuard guard;
  std::vector<Tensor> grads;
  for (const auto& p : params) {
    if (p.defined() && p.grad().defined()) grads.push_back(p.grad());
  }
  Tensor sq = sumOfSquares(grads);
  Tensor scale = Tensor::empty({});
  Tensor total = Tensor::empty({});
  launch1d({kFile, "clip_coef"}, 1, 1, sq.buffer(), max_norm, scale.buffer(), total.buffer());
  if (norm != nullptr) *norm = total;
  return scale;
}

}  // namespace endodepth
