// fp32 tensors in device memory (NCHW for images), with autograd bookkeeping.
//
// A Tensor is a cheap handle (shared ownership) to contiguous fp32 storage from the context's buffer pool.
// Every op checks its operands' shapes and names itself in the error. Ops only queue kernels; toHost()
// synchronises.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "runtime/buffer_pool.h"
#include "runtime/cl.h"

namespace endodepth {

using Shape = std::vector<std::int64_t>;

std::string shapeString(const Shape& s);
std::int64_t shapeNumel(const Shape& s);

struct TensorImpl;

// A tensor's gradient, shared by the tensor and its gradient handles (Tensor::gradHandle).
struct GradCell {
  std::shared_ptr<TensorImpl> grad;
  bool retain_grad = false;  // keep the gradient of a non-leaf after backward
};

struct TensorImpl {
  Shape shape;
  std::shared_ptr<Storage> storage;  // null in a gradient handle
  bool requires_grad = false;
  bool is_leaf = true;                  // created by the user, not by an op
  std::shared_ptr<GradCell> grad_cell;  // created on first use
  std::string name;                     // optional, for messages (parameters carry their state_dict name)

  GradCell& cell() {
    if (!grad_cell) grad_cell = std::make_shared<GradCell>();
    return *grad_cell;
  }
};

class Tensor {
 public:
  Tensor() = default;
  explicit Tensor(std::shared_ptr<TensorImpl> impl) : impl_(std::move(impl)) {}

  // Uninitialised storage.
  static Tensor empty(const Shape& shape, bool requires_grad = false);
  static Tensor zeros(const Shape& shape, bool requires_grad = false);
  static Tensor full(const Shape& shape, float value, bool requires_grad = false);
  // Copies host data (blocking); data.size() must equal the shape's element count.
  static Tensor fromHost(const std::vector<float>& data, const Shape& shape, bool requires_grad = false);

  bool defined() const { return impl_ != nullptr; }
  const Shape& shape() const;
  int ndim() const { return static_cast<int>(shape().size()); }
  // Size of dimension i; negative i counts from the end.
  std::int64_t size(int i) const;
  std::int64_t numel() const { return shapeNumel(shape()); }
  std::string shapeStr() const { return shapeString(shape()); }
  const cl::Buffer& buffer() const;

  // Copies to the host (waits for every queued kernel that writes it).
  std::vector<float> toHost() const;
  // Overwrites the contents from the host (blocking).
  void copyFromHost(const std::vector<float>& data) const;
  // A scalar's value (numel must be 1).
  float item() const;

  bool requiresGrad() const { return impl_ && impl_->requires_grad; }
  Tensor& setRequiresGrad(bool on);
  bool isLeaf() const { return impl_ && impl_->is_leaf; }
  void retainGrad() const { impl_->cell().retain_grad = true; }
  // The accumulated gradient; undefined when none has been computed.
  Tensor grad() const;
  // Drops the accumulated gradient.
  void zeroGrad() const;
  // Same storage, no autograd history.
  Tensor detach() const;
  // The same tensor for autograd without its data: the same gradient (gradSlot, grad(), retainGrad()), shape,
  // name and flags (as they are now), no storage (buffer() throws). Backward functions capture it for the inputs
  // whose values they do not read, and tape nodes keep their inputs and outputs as handles, so that a tensor's
  // memory returns to the pool as soon as nothing reads it.
  Tensor gradHandle() const;
  // False for a gradient handle.
  bool hasStorage() const { return impl_ && impl_->storage; }
  // A new tensor with copied contents (device to device), no history.
  Tensor clone() const;

  const std::string& name() const { return impl_->name; }
  Tensor& setName(std::string n);

  // Reverse-mode autograd from this tensor: a scalar gets gradient 1, otherwise `grad_output` gives it. Runs
  // every recorded op's backward kernels in reverse order, accumulates into leaves' grad(), then clears the
  // tape.
  void backward() const;
  void backward(const Tensor& grad_output) const;

  TensorImpl* impl() const { return impl_.get(); }
  const std::shared_ptr<TensorImpl>& implPtr() const { return impl_; }

 private:
  std::shared_ptr<TensorImpl> impl_;
};

}  // namespace endodepth
