// The autograd tape.
//
// Each differentiable op that produces an output requiring grad records a Node: the op's name, its inputs,
// its outputs and a backward function that queues backward kernels. Tensor::backward() walks the tape in
// reverse. Backward functions write input gradients through gradSlot(): the first contribution overwrites
// (beta = 0), later ones accumulate (beta = 1), so backward kernels take a beta and no extra buffers or
// atomics are needed. The order of accumulation is the tape order, so a run is reproducible bit for bit on
// one device.
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "runtime/tensor.h"

namespace endodepth {

struct Node {
  std::string op;
  // Gradient handles (Tensor::gradHandle): the node itself keeps no tensor's data alive.
  std::vector<Tensor> inputs;
  std::vector<Tensor> outputs;
  // Receives one gradient per output (an undefined Tensor for an output that got none).
  std::function<void(const std::vector<Tensor>& grad_outputs)> backward;
};

// Where a backward function writes the gradient of `input`: `grad` has input's shape; `beta` is 0 when this
// is the first contribution (grad's contents are undefined and must be overwritten) and 1 when it must be
// accumulated.
struct GradSlot {
  Tensor grad;
  float beta = 0.0f;
};
GradSlot gradSlot(const Tensor& input);

// True when ops record onto the tape (default). NoGradGuard turns recording off in its scope.
bool gradEnabled();
class NoGradGuard {
 public:
  NoGradGuard();
  ~NoGradGuard();
  NoGradGuard(const NoGradGuard&) = delete;
  NoGradGuard& operator=(const NoGradGuard&) = delete;

 private:
  bool previous_;
};

// True when any input requires grad and recording is on: the op's output must then require grad and be
// recorded.
bool needsGrad(const std::vector<Tensor>& inputs);

// Tensor::gradHandle of each (undefined ones stay undefined).
std::vector<Tensor> gradHandles(const std::vector<Tensor>& ts);

// Records a node; marks outputs as non-leaf, requiring grad.
void record(std::string op, std::vector<Tensor> inputs, std::vector<Tensor> outputs,
            std::function<void(const std::vector<Tensor>&)> backward);

// Number of nodes on the tape (for tests and leak checks).
std::size_t tapeSize();
// Drops every recorded node (e.g. after a forward whose gradient is not wanted).
void clearTape();

// Runs the tape backward from `root` with gradient `grad_root` (same shape as root).
void runBackward(const Tensor& root, const Tensor& grad_root);

}  // namespace endodepth
