// Disparity regression: kernels/regression.cl.
#include "runtime/ops_regression.h"

#include <fmt/format.h>

#include "runtime/autograd.h"
#include "runtime/context.h"
#include "runtime/error.h"
#include "runtime/ops.h"

namespace endodepth {
namespace {

constexpr const char* kFile = "regression.cl";
constexpr std::size_t kLocal = 64;

}  // namespace

DisparityRegression disparityRegression(const Tensor& plan, const Tensor& occ_mask, float scale,
                                        bool dustbins) {
  const char* op = "disparityRegression";
  if (!plan.defined()) throw Error("disparityRegression: plan is undefined");
  if (plan.ndim() < 2 || plan.size(-1) != plan.size(-2)) {
    throw Error(fmt::format("{}: plan must be [..., W+1, W+1] (or [..., W, W] without dustbins), got {}", op,
                            plan.shapeStr()));
  }
  const int ld = detail::toInt(plan.size(-1), op);
  const int W = dustbins ? ld - 1 : ld;
  if (W < 1) throw Error(fmt::format("{}: plan {} has no pixel", op, plan.shapeStr()));
  const int rows = ld;
  const int S = detail::toInt(plan.numel() / (static_cast<std::int64_t>(ld) * ld), op);
  Shape out_shape(plan.shape().begin(), plan.shape().end() - 1);
  out_shape.back() = W;
  const bool has_mask = occ_mask.defined();
  if (has_mask && occ_mask.shape() != out_shape) {
    throw Error(fmt::format("{}: occ_mask must be {} for plan {}, got {}", op, shapeString(out_shape),
                            plan.shapeStr(), occ_mask.shapeStr()));
  }
  Tensor disp = Tensor::empty(out_shape);
  Tensor occ = Tensor::empty(out_shape);
  launch1d({kFile, "disp_regress_fwd"}, static_cast<std::int64_t>(S) * W, kLocal, plan.buffer(),
           has_mask ? occ_mask.buffer() : plan.buffer(), has_mask ? 1 : 0, disp.buffer(), occ.buffer(), S, W,
           rows, ld, scale);
  if (needsGrad({plan})) {
    record(op, {plan}, {disp, occ},
           [plan, occ_mask, has_mask, S, W, rows, ld, scale](const std::vector<Tensor>& g) {
             GradSlot s = gradSlot(plan);
             const bool gd = g[0].defined(), go = g[1].defined();
             launch1d({kFile, "disp_regress_bwd"}, static_cast<std::int64_t>(S) * rows, kLocal, plan.buffer(),
                      has_mask ? occ_mask.buffer() : plan.buffer(), has_mask ? 1 : 0,
                      gd ? g[0].buffer() : plan.buffer(), gd ? 1 : 0, go ? g[1].buffer() : plan.buffer(),
                      go ? 1 : 0, s.beta, s.grad.buffer(), S, W, rows, ld, scale);
           });
  }
  return {disp, occ};
}

}  // namespace endodepth
