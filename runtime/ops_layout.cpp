// Layout ops: kernels/layout.cl.
#include "runtime/ops_layout.h"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <array>

#include "runtime/autograd.h"
#include "runtime/context.h"
#include "runtime/error.h"
#include "runtime/ops.h"

namespace endodepth {
namespace {

constexpr const char* kFile = "layout.cl";
constexpr std::size_t kLocal = 64;

// x's storage seen with another shape (no autograd).
Tensor viewAs(const Tensor& x, const Shape& shape) {
  auto impl = std::make_shared<TensorImpl>();
  impl->shape = shape;
  impl->storage = x.impl()->storage;
  return Tensor(std::move(impl));
}

// Queues out = permute(x) (+ beta * out) for a 4-D padded shape.
void permuteInto(const Tensor& x, const std::array<std::int64_t, 4>& xshape, const std::array<int, 4>& dims,
                 const Tensor& out, float beta) {
  std::array<std::int64_t, 4> xstride{};
  xstride[3] = 1;
  for (int i = 2; i >= 0; --i) xstride[i] = xstride[i + 1] * xshape[i + 1];
  std::array<int, 4> od{}, os{};
  for (int i = 0; i < 4; ++i) {
    od[i] = detail::toInt(xshape[dims[i]], "permute");
    os[i] = detail::toInt(xstride[dims[i]], "permute");
  }
  const int n = detail::toInt(x.numel(), "permute");
  launch1d({kFile, "permute4"}, n, kLocal, x.buffer(), out.buffer(), n, od[1], od[2], od[3], os[0], os[1],
           os[2], os[3], beta);
}

}  // namespace

Tensor reshape(const Tensor& x, const Shape& shape) {
  if (!x.defined()) throw Error("reshape: the tensor is undefined");
  Shape s = shape;
  int infer = -1;
  std::int64_t known = 1;
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (s[i] == -1) {
      if (infer >= 0) throw Error(fmt::format("reshape: more than one -1 in {}", shapeString(shape)));
      infer = static_cast<int>(i);
    } else if (s[i] < 0) {
      throw Error(fmt::format("reshape: negative dimension in {}", shapeString(shape)));
    } else {
      known *= s[i];
    }
  }
  if (infer >= 0) {
    if (known == 0 || x.numel() % known != 0) {
      throw Error(fmt::format("reshape: cannot reshape {} into {}", x.shapeStr(), shapeString(shape)));
    }
    s[static_cast<std::size_t>(infer)] = x.numel() / known;
  }
  if (shapeNumel(s) != x.numel()) {
    throw Error(fmt::format("reshape: cannot reshape {} ({} elements) into {}", x.shapeStr(), x.numel(),
                            shapeString(shape)));
  }
  Tensor y = viewAs(x, s);
  if (needsGrad({x})) {
    record("reshape", {x}, {y}, [x = x.gradHandle()](const std::vector<Tensor>& g) {
      GradSlot slot = gradSlot(x);
      axpbyInto(1.0f, viewAs(g[0], x.shape()), slot.beta, slot.grad);
    });
  }
  return y;
}

Tensor permute(const Tensor& x, const std::vector<int>& dims) {
  if (!x.defined()) throw Error("permute: the tensor is undefined");
  const int nd = x.ndim();
  if (static_cast<int>(dims.size()) != nd || nd > 4 || nd == 0) {
    throw Error(fmt::format("permute: dims ({}) must list each of the {} dimensions of {} once (at most 4)",
                            fmt::join(dims, ","), nd, x.shapeStr()));
  }
  std::vector<bool> seen(static_cast<std::size_t>(nd), false);
  for (int d : dims) {
    if (d < 0 || d >= nd || seen[static_cast<std::size_t>(d)]) {
      throw Error(fmt::format("permute: dims ({}) is not a permutation of 0..{} for {}", fmt::join(dims, ","),
                              nd - 1, x.shapeStr()));
    }
    seen[static_cast<std::size_t>(d)] = true;
  }
  // Pad to 4-D with leading 1s.
  const int pad = 4 - nd;
  std::array<std::int64_t, 4> xs{1, 1, 1, 1};
  std::array<int, 4> d4{0, 1, 2, 3};
  for (int i = 0; i < nd; ++i) {
    xs[pad + i] = x.size(i);
    d4[pad + i] = pad + dims[static_cast<std::size_t>(i)];
  }
  Shape out_shape(static_cast<std::size_t>(nd));
  for (int i = 0; i < nd; ++i)
    out_shape[static_cast<std::size_t>(i)] = x.size(dims[static_cast<std::size_t>(i)]);
  Tensor y = Tensor::empty(out_shape);
  permuteInto(x, xs, d4, y, 0.0f);
  if (needsGrad({x})) {
    record("permute", {x}, {y}, [x = x.gradHandle(), d4, xs](const std::vector<Tensor>& g) {
      std::array<int, 4> inv{};
      std::array<std::int64_t, 4> ys{};
      for (int i = 0; i < 4; ++i) {
        inv[d4[i]] = i;
        ys[i] = xs[d4[i]];
      }
      GradSlot slot = gradSlot(x);
      permuteInto(g[0], ys, inv, slot.grad, slot.beta);
    });
  }
  return y;
}

Tensor gatherLastAxis(const Tensor& x, const Tensor& index) {
  if (!x.defined() || !index.defined()) throw Error("gatherLastAxis: an operand is undefined");
  if (x.ndim() < 1 || index.ndim() != x.ndim()) {
    throw Error(
        fmt::format("gatherLastAxis: index {} must have the rank of x {}", index.shapeStr(), x.shapeStr()));
  }
  for (int i = 0; i + 1 < x.ndim(); ++i) {
    if (x.size(i) != index.size(i)) {
      throw Error(fmt::format("gatherLastAxis: leading dimensions of x {} and index {} differ", x.shapeStr(),
                              index.shapeStr()));
    }
  }
  const int N = detail::toInt(x.size(-1), "gatherLastAxis");
  const int M = detail::toInt(index.size(-1), "gatherLastAxis");
  const int R = detail::toInt(N == 0 ? 0 : x.numel() / N, "gatherLastAxis");
  const int rows = detail::toInt(M == 0 ? 0 : index.numel() / M, "gatherLastAxis");
  Tensor y = Tensor::empty(index.shape());
  launch1d({kFile, "gather_last_fwd"}, static_cast<std::int64_t>(rows) * M, kLocal, x.buffer(),
           index.buffer(), y.buffer(), rows, N, M);
  if (needsGrad({x})) {
    record("gatherLastAxis", {x, index}, {y}, [x, index, R, N, M](const std::vector<Tensor>& g) {
      if (!x.requiresGrad()) return;
      GradSlot slot = gradSlot(x);
      launch1d({kFile, "gather_last_bwd"}, static_cast<std::int64_t>(R) * N, kLocal, g[0].buffer(),
               index.buffer(), slot.grad.buffer(), R, N, M, slot.beta);
    });
  }
  return y;
}

}  // namespace endodepth
