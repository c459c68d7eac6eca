// Optimizers and gradient clipping (kernels/optim.cl).
#pragma once

#include <cstdint>
#include <vector>

#include "runtime/tensor.h"

namespace endodepth {

struct AdamWOptions {
  float lr = 1e-3f;
  float beta1 = 0.9f;
  float beta2 = 0.999f;
  float eps = 1e-8f;
  float weight_decay = 1e-2f;  // torch.optim.AdamW's default; STTR training uses 1e-4
};

// AdamW with decoupled weight decay and bias correction, matching torch.optim.AdamW (amsgrad off). As in
// PyTorch, each parameter keeps its own step count, advanced only by steps at which it has a gradient; a
// parameter without a gradient is left untouched.
class AdamW {
 public:
  AdamW(std::vector<Tensor> params, AdamWOptions options);

  // One step over every parameter that has a gradient. `grad_scale`, if defined, is a device scalar
  // multiplying every gradient (see clipGradNorm).
  void step(const Tensor& grad_scale = Tensor());
  void zeroGrad();

  float lr() const { return options_.lr; }
  void setLr(float lr) { options_.lr = lr; }
  // Per-parameter learning-rate factors (PyTorch's parameter groups with their own lr): parameter i steps with
  // lr() x scale[i]. Empty (the default) = 1 for all; else one factor >= 0 per parameter.
  void setLrScale(std::vector<float> scale);
  // Replaces every hyperparameter (a resumed run restores the checkpoint's, as PyTorch's load_state_dict does).
  void setOptions(const AdamWOptions& options) { options_ = options; }
  const AdamWOptions& options() const { return options_; }
  const std::vector<Tensor>& params() const { return params_; }

  // State, for checkpoints: first and second moments and the step count of each parameter.
  struct State {
    Tensor m, v;
    std::int64_t step = 0;
  };
  std::vector<State>& state() { return state_; }
  const std::vector<State>& state() const { return state_; }

 private:
  std::vector<Tensor> params_;
  AdamWOptions options_;
  std::vector<State> state_;
  std::vector<float> lr_scale_;
  Tensor one_;
};

// torch.nn.utils.clip_grad_norm_ without host synchronisation: returns a device scalar with the factor
// min(1, max_norm / (norm + 1e-6)) to pass to AdamW::step, and writes the total L2 norm of all gradients into
// `norm` (a device scalar) if given. Parameters without a gradient are ignored.
Tensor clipGradNorm(const std::vector<Tensor>& params, float max_norm, Tensor* norm = nullptr);

}  // namespace endodepth
