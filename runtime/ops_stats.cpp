// Tensor-wide statistics: kernels/stats.cl (deterministic two-pass reductions).
#include "runtime/ops_stats.h"

#include <fmt/format.h>

#include "runtime/autograd.h"
#include "runtime/context.h"
#include "runtime/error.h"
#include "runtime/ops.h"

namespace endodepth {
namespace {

constexpr const char* kFile = "stats.cl";
constexpr int kPartials = 256;  // must equal STATS_PARTIALS in stats.cl
constexpr std::size_t kLocal = 64;

}  // namespace

Tensor stddev(const Tensor& x) {
  if (!x.defined()) throw Error("stddev: x is undefined");
  const int n = detail::toInt(x.numel(), "stddev");
  if (n < 2) throw Error(fmt::format("stddev: needs at least 2 elements, x is {}", x.shapeStr()));
  const Tensor partials = Tensor::empty({kPartials});
  Tensor m = Tensor::empty({});
  Tensor sd = Tensor::empty({});
  launch1d({kFile, "stats_sum_partial"}, kPartials, kLocal, x.buffer(), n, partials.buffer());
  launch1d({kFile, "stats_mean_final"}, 1, 1, partials.buffer(), n, m.buffer());
  launch1d({kFile, "stats_sqdev_partial"}, kPartials, kLocal, x.buffer(), n, m.buffer(), partials.buffer());
  launch1d({kFile, "stats_std_final"}, 1, 1, partials.buffer(), n, sd.buffer());
  if (needsGrad({x})) {
    record("stddev", {x}, {sd}, [x, m, sd, n](const std::vector<Tensor>& g) {
      GradSlot s = gradSlot(x);
      launch1d({kFile, "stats_std_bwd"}, n, kLocal, x.buffer(), m.buffer(), sd.buffer(), g[0].buffer(),
               s.beta, s.grad.buffer(), n);
    });
  }
  return sd;
}

Tensor maskedMean(const Tensor& x, const Tensor& mask) {
  if (!x.defined() || !mask.defined()) throw Error("maskedMean: x or mask is undefined");
  if (x.shape() != mask.shape()) {
    throw Error(
        fmt::format("maskedMean: x {} and mask {} have different shapes", x.shapeStr(), mask.shapeStr()));
  }
  const int n = detail::toInt(x.numel(), "maskedMean");
  const Tensor partials = Tensor::empty({2 * kPartials});
  Tensor y = Tensor::empty({});
  Tensor count = Tensor::empty({});
  launch1d({kFile, "stats_masked_partial"}, kPartials, kLocal, x.buffer(), mask.buffer(), n,
           partials.buffer());
  launch1d({kFile, "stats_masked_final"}, 1, 1, partials.buffer(), y.buffer(), count.buffer());
  if (needsGrad({x})) {
    record("maskedMean", {x}, {y}, [x = x.gradHandle(), mask, count, n](const std::vector<Tensor>& g) {
      GradSlot s = gradSlot(x);
      launch1d({kFile, "stats_masked_bwd"}, n, kLocal, mask.buffer(), count.buffer(), g[0].buffer(), s.beta,
               s.grad.buffer(), n);
    });
  }
  return y;
}

}  // namespace endodepth
