#include "runtime/tensor.h"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include "runtime/autograd.h"
#include "runtime/context.h"
#include "runtime/error.h"
#include "runtime/ops.h"

namespace endodepth {

std::string shapeString(const Shape& s) {
  return fmt::format("[{}]", fmt::join(s, ","));
}

std::int64_t shapeNumel(const Shape& s) {
  std::int64_t n = 1;
  for (auto d : s) n *= d;
  return n;
}

namespace {

void checkShape(const Shape& shape, const char* who) {
  for (auto d : shape) {
    if (d < 0) throw Error(fmt::format("{}: negative dimension in shape {}", who, shapeString(shape)));
  }
}

const TensorImpl& need(const std::shared_ptr<TensorImpl>& impl, const char* who) {
  if (!impl) throw Error(fmt::format("{}: the tensor is undefined", who));
  return *impl;
}

}  // namespace

Tensor Tensor::empty(const Shape& shape, bool requires_grad) {
  checkShape(shape, "Tensor::empty");
  auto impl = std::make_shared<TensorImpl>();
  impl->shape = shape;
  const std::size_t bytes = static_cast<std::size_t>(shapeNumel(shape)) * sizeof(float);
  impl->storage = std::make_shared<Storage>(Context::global().pool(), bytes);
  impl->requires_grad = requires_grad;
  return Tensor(std::move(impl));
}

Tensor Tensor::zeros(const Shape& shape, bool requires_grad) {
  return full(shape, 0.0f, requires_grad);
}

Tensor Tensor::full(const Shape& shape, float value, bool requires_grad) {
  Tensor t = empty(shape, requires_grad);
  fillInto(t, value);
  return t;
}

Tensor Tensor::fromHost(const std::vector<float>& data, const Shape& shape, bool requires_grad) {
  checkShape(shape, "Tensor::fromHost");
  if (static_cast<std::int64_t>(data.size()) != shapeNumel(shape)) {
    throw Error(fmt::format("Tensor::fromHost: {} values given for shape {} ({} elements)", data.size(),
                            shapeString(shape), shapeNumel(shape)));
  }
  Tensor t = empty(shape, requires_grad);
  t.copyFromHost(data);
  return t;
}

const Shape& Tensor::shape() const {
  return need(impl_, "Tensor::shape").shape;
}

std::int64_t Tensor::size(int i) const {
  const int n = ndim();
  const int j = i < 0 ? i + n : i;
  if (j < 0 || j >= n)
    throw Error(fmt::format("Tensor::size: dimension {} out of range for shape {}", i, shapeStr()));
  return shape()[static_cast<std::size_t>(j)];
}

const cl::Buffer& Tensor::buffer() const {
  const TensorImpl& impl = need(impl_, "Tensor::buffer");
  if (!impl.storage) {
    throw Error(fmt::format("Tensor::buffer: tensor {}{} is a gradient handle without data", shapeStr(),
                            impl.name.empty() ? "" : " (" + impl.name + ")"));
  }
  return impl.storage->buffer();
}

std::vector<float> Tensor::toHost() const {
  need(impl_, "Tensor::toHost");
  std::vector<float> out(static_cast<std::size_t>(numel()));
  if (!out.empty()) {
    Context::global().queue().enqueueReadBuffer(buffer(), CL_TRUE, 0, out.size() * sizeof(float), out.data());
  }
  return out;
}

void Tensor::copyFromHost(const std::vector<float>& data) const {
  need(impl_, "Tensor::copyFromHost");
  if (static_cast<std::int64_t>(data.size()) != numel()) {
    throw Error(fmt::format("Tensor::copyFromHost: {} values given for shape {}", data.size(), shapeStr()));
  }
  if (!data.empty()) {
    Context::global().queue().enqueueWriteBuffer(buffer(), CL_TRUE, 0, data.size() * sizeof(float),
                                                 data.data());
  }
}

float Tensor::item() const {
  if (numel() != 1) throw Error(fmt::format("Tensor::item: tensor {} has more than one element", shapeStr()));
  return toHost()[0];
}

Tensor& Tensor::setRequiresGrad(bool on) {
  need(impl_, "Tensor::setRequiresGrad");
  if (!impl_->is_leaf && !on)
    throw Error("Tensor::setRequiresGrad: cannot turn off grad of a non-leaf; use detach()");
  impl_->requires_grad = on;
  return *this;
}

Tensor Tensor::grad() const {
  need(impl_, "Tensor::grad");
  return impl_->grad_cell && impl_->grad_cell->grad ? Tensor(impl_->grad_cell->grad) : Tensor();
}

void Tensor::zeroGrad() const {
  if (impl_ && impl_->grad_cell) impl_->grad_cell->grad.reset();
}

Tensor Tensor::detach() const {
  need(impl_, "Tensor::detach");
  auto impl = std::make_shared<TensorImpl>();
  impl->shape = impl_->shape;
  impl->storage = impl_->storage;
  impl->name = impl_->name;
  return Tensor(std::move(impl));
}

Tensor Tensor::gradHandle() const {
  need(impl_, "Tensor::gradHandle");
  auto impl = std::make_shared<TensorImpl>();
  impl->shape = impl_->shape;
  impl->requires_grad = impl_->requires_grad;
  impl->is_leaf = impl_->is_leaf;
  impl_->cell();
  impl->grad_cell = impl_->grad_cell;
  impl->name = impl_->name;
  return Tensor(std::move(impl));
}

Tensor Tensor::clone() const {
  need(impl_, "Tensor::clone");
  Tensor out = empty(shape());
  const std::size_t bytes = static_cast<std::size_t>(numel()) * sizeof(float);
  if (bytes > 0) Context::global().queue().enqueueCopyBuffer(buffer(), out.buffer(), 0, 0, bytes);
  return out;
}

Tensor& Tensor::setName(std::string n) {
  need(impl_, "Tensor::setName");
  impl_->name = std::move(n);
  return *this;
}

void Tensor::backward() const {
  need(impl_, "Tensor::backward");
  if (numel() != 1) {
    throw Error(fmt::format("backward: tensor {} is not a scalar; pass its gradient explicitly", shapeStr()));
  }
  Tensor one;
  {
    NoGradGuard guard;
    one = full(shape(), 1.0f);
  }
  runBackward(*this, one);
}

void Tensor::backward(const Tensor& grad_output) const {
  runBackward(*this, grad_output);
}

}  // namespace endodepth
