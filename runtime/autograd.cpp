#include "runtime/autograd.h"

#include <fmt/format.h>

#include "runtime/error.h"
#include "runtime/ops.h"

namespace endodepth {
namespace {

thread_local std::vector<Node> t_tape;
thread_local bool t_grad_enabled = true;

}  // namespace

bool gradEnabled() {
  return t_grad_enabled;
}

NoGradGuard::NoGradGuard() : previous_(t_grad_enabled) {
  t_grad_enabled = false;
}
NoGradGuard::~NoGradGuard() {
  t_grad_enabled = previous_;
}

bool needsGrad(const std::vector<Tensor>& inputs) {
  if (!t_grad_enabled) return false;
  for (const auto& t : inputs)
    if (t.requiresGrad()) return true;
  return false;
}

void record(std::string op, std::vector<Tensor> inputs, std::vector<Tensor> outputs,
            std::function<void(const std::vector<Tensor>&)> backward) {
  // The node keeps handles: what the backward function reads, it has captured itself.
  for (auto& o : outputs) {
    o.impl()->requires_grad = true;
    o.impl()->is_leaf = false;
    o = o.gradHandle();
  }
  for (auto& i : inputs)
    if (i.defined()) i = i.gradHandle();
  t_tape.push_back(Node{std::move(op), std::move(inputs), std::move(outputs), std::move(backward)});
}

std::vector<Tensor> gradHandles(const std::vector<Tensor>& ts) {
  std::vector<Tensor> out;
  out.reserve(ts.size());
  for (const Tensor& t : ts) out.push_back(t.defined() ? t.gradHandle() : Tensor());
  return out;
}

std::size_t tapeSize() {
  return t_tape.size();
}

void clearTape() {
  t_tape.clear();
}

GradSlot gradSlot(const Tensor& input) {
  TensorImpl* impl = input.impl();
  GradCell& cell = impl->cell();
  if (cell.grad) return GradSlot{Tensor(cell.grad), 1.0f};
  Tensor g = Tensor::empty(impl->shape);
  cell.grad = g.implPtr();
  return GradSlot{g, 0.0f};
}

void runBackward(const Tensor& root, const Tensor& grad_root) {
  if (!root.defined()) throw Error("backward: called on an undefined tensor");
  if (!root.requiresGrad()) {
    throw Error(fmt::format(
        "backward: tensor {} does not require grad (no input of the ops that made it did)", root.shapeStr()));
  }
  if (grad_root.shape() != root.shape()) {
    throw Error(fmt::format("backward: gradient shape {} differs from the tensor's shape {}",
                            grad_root.shapeStr(), root.shapeStr()));
  }
  {
    NoGradGuard guard;
    GradSlot slot = gradSlot(root);
    axpbyInto(1.0f, grad_root, slot.beta, slot.grad);
  }
  // Backward functions run with recording off; nodes are moved out so that the tape can be cleared at the end
  // even if a backward throws.
  std::vector<Node> tape;
  tape.swap(t_tape);
  NoGradGuard guard;
  for (auto it = tape.rbegin(); it != tape.rend(); ++it) {
    std::vector<Tensor> grads;
    grads.reserve(it->outputs.size());
    bool any = false;
    for (const auto& o : it->outputs) {
      const GradCell& cell = o.impl()->cell();
      grads.push_back(cell.grad ? Tensor(cell.grad) : Tensor());
      any = any || cell.grad != nullptr;
    }
    if (!any) continue;
    it->backward(grads);
    for (const auto& o : it->outputs) {
      GradCell& cell = o.impl()->cell();
      if (!o.impl()->is_leaf && !cell.retain_grad) cell.grad.reset();
    }
    // Release this node's references early: its inputs' data may be freed now if nothing else holds them.
    it->inputs.clear();
    it->outputs.clear();
    it->backward = nullptr;
  }
}

}  // namespace endodepth
