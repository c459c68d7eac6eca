// Full reductions: kernels/reduce.cl (two deterministic passes, no atomics).
#include <fmt/format.h>

#include "runtime/autograd.h"
#include "runtime/context.h"
#include "runtime/error.h"
#include "runtime/ops.h"

namespace endodepth {
namespace {

constexpr const char* kFile = "reduce.cl";
constexpr int kPartials = 256;  // must equal REDUCE_PARTIALS in reduce.cl
constexpr std::size_t kLocal = 64;

// out = scale * sum(x) as a scalar tensor.
Tensor reduceSum(const char* op, const Tensor& x, bool mean_of) {
  if (!x.defined()) throw Error(fmt::format("{}: operand is undefined", op));
  const int n = detail::toInt(x.numel(), op);
  const float s = mean_of ? (n > 0 ? 1.0f / static_cast<float>(n) : 0.0f) : 1.0f;
  Tensor partials = Tensor::empty({kPartials});
  Tensor y = Tensor::empty({});
  launch1d({kFile, "sum_partial"}, kPartials, kLocal, x.buffer(), n, partials.buffer(), 0);
  launch1d({kFile, "sum_final"}, 1, 1, partials.buffer(), kPartials, s, y.buffer());
  if (needsGrad({x})) {
    record(op, {x}, {y}, [x = x.gradHandle(), n, s](const std::vector<Tensor>& g) {
      GradSlot slot = gradSlot(x);
      launch1d({kFile, "sum_bwd"}, n, kLocal, g[0].buffer(), s, slot.beta, slot.grad.buffer(), n);
    });
  }
  return y;
}

}  // namespace

Tensor sum(const Tensor& x) {
  return reduceSum("sum", x, false);
}

Tensor mean(const Tensor& x) {
  if (x.defined() && x.numel() == 0) throw Error("mean: the tensor is empty");
  return reduceSum("mean", x, true);
}

Tensor sumOfSquares(const std::vector<Tensor>& xs) {
  const int count = detail::toInt(static_cast<std::int64_t>(xs.size()) * kPartials, "sumOfSquares");
  Tensor y = Tensor::empty({});
  if (xs.empty()) {
    fillInto(y, 0.0f);
    return y;
  }
  Tensor partials = Tensor::empty({count});
  for (std::size_t i = 0; i < xs.size(); ++i) {
    if (!xs[i].defined()) throw Error(fmt::format("sumOfSquares: tensor {} is undefined", i));
    const int n = detail::toInt(xs[i].numel(), "sumOfSquares");
    launch1d({kFile, "sumsq_partial"}, kPartials, kLocal, xs[i].buffer(), n, partials.buffer(),
             static_cast<int>(i) * kPartials);
  }
  launch1d({kFile, "sum_final"}, 1, 1, partials.buffer(), count, 1.0f, y.buffer());
  return y;
}

}  // namespace endodepth
