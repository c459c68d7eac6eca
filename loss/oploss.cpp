// Host wrapper of the OP loss kernels (kernels/geometry.cl): normals, per-pixel terms, deterministic row
// sums, means; the backward gathers per-pixel contributions (normals, then depth) with no atomics.
#include "loss/oploss.h"

#include <fmt/format.h>

#include <cmath>

#include "loss/rows.h"
#include "runtime/autograd.h"
#include "runtime/error.h"
#include "runtime/ops.h"

namespace endodepth {
namespace {

using loss_detail::launch1d;
using loss_detail::launchSingle;
constexpr const char* kFile = "geometry.cl";
constexpr int kAuxPlanes = 14;  // OP_AUX_PLANES
constexpr int kTermRows = 6;    // OP_TERM_ROWS

// A per-pixel kernel over (x, y, b) = (get_global_id(0), 1, 2), x padded to the work-group width: no index
// division per pixel, and consecutive work-items read consecutive pixels (PoCL vectorises across them).
template <typename... Args>
void launchPixels(const char* name, const DepthDims& d, const Args&... args) {
  if (d.B == 0 || d.H == 0 || d.W == 0) return;
  auto& ctx = Context::global();
  cl::Kernel k = ctx.kernel(kFile, name);
  ctx.launch(name, k,
             cl::NDRange(roundUp(static_cast<std::size_t>(d.W), loss_detail::kLocal),
                         static_cast<std::size_t>(d.H), static_cast<std::size_t>(d.B)),
             cl::NDRange(loss_detail::kLocal, 1, 1), args...);
}

}  // namespace

OPLoss opLoss(const Tensor& pred, const Tensor& gt, const Intrinsics& K, const OPLossOptions& o) {
  const char* op = "opLoss";
  K.validate(op);
  if (!pred.defined() || !gt.defined()) throw Error("opLoss: pred or gt is undefined");
  if (pred.shape() != gt.shape()) {
    throw Error(fmt::format("opLoss: pred {} and gt {} differ in shape", pred.shapeStr(), gt.shapeStr()));
  }
  for (float v : {o.alpha1, o.alpha2, o.beta}) {
    if (!std::isfinite(v)) throw Error("opLoss: alpha1, alpha2 and beta must be finite");
  }
  const DepthDims d = depthDims(pred, op);
  const int N = d.B * d.H * d.W;
  Tensor aux = Tensor::empty({kAuxPlanes, std::max(N, 1)});
  // The terms are summed per image row by op_terms; the row sums of those partials are small.
  const int nrows = std::max(d.B * d.H, 1);
  Tensor partials = Tensor::empty({kTermRows, nrows});
  launchPixels("op_normals", d, pred.buffer(), gt.buffer(), d.B, d.H, d.W, K.fx, K.fy, K.cx, K.cy,
               aux.buffer());
  launch1d(kFile, "op_terms", nrows, pred.buffer(), gt.buffer(), aux.buffer(), d.B, d.H, d.W, K.fx, K.fy,
           K.cx, K.cy, partials.buffer());
  Tensor sums = loss_detail::rowSums(partials, kTermRows, nrows);
  OPLoss out{Tensor::empty({}), Tensor::empty({}), Tensor::empty({}), Tensor::empty({5})};
  launchSingle(kFile, "op_finalize", sums.buffer(), o.alpha1, o.alpha2, o.beta, out.op.buffer(),
               out.p2p.buffer(), out.n2n.buffer(), out.stats.buffer());
  if (needsGrad({pred})) {
    const Tensor stats = out.stats;
    record(op, {pred}, {out.op, out.p2p, out.n2n},
           [pred, gt, aux, stats, d, N, K, o](const std::vector<Tensor>& g) {
             const Tensor& zero = loss_detail::zeroScalar();
             const Tensor& g_op = g[0].defined() ? g[0] : zero;
             const Tensor& g_p2p = g[1].defined() ? g[1] : zero;
             const Tensor& g_n2n = g[2].defined() ? g[2] : zero;
             Tensor w = Tensor::empty({3});
             launchSingle(kFile, "op_bwd_weights", g_op.buffer(), g_p2p.buffer(), g_n2n.buffer(),
                          stats.buffer(), o.alpha1, o.alpha2, o.beta, w.buffer());
             Tensor gG = Tensor::empty({6, std::max(N, 1)});
             launchPixels("op_bwd_normals", d, aux.buffer(), w.buffer(), d.B, d.H, d.W, gG.buffer());
             GradSlot s = gradSlot(pred);
             launchPixels("op_bwd_depth", d, pred.buffer(), gt.buffer(), gG.buffer(), w.buffer(), d.B, d.H,
                          d.W, K.fx, K.fy, K.cx, K.cy, s.beta, s.grad.buffer());
           });
  }
  return out;
}

OPLossStats opLossStats(const OPLoss& loss) {
  const std::vector<float> s = loss.stats.toHost();
  OPLossStats r;
  r.valid_pixels = static_cast<std::int64_t>(std::llround(s[0]));
  r.valid_normals = static_cast<std::int64_t>(std::llround(s[1]));
  r.pairs = static_cast<std::int64_t>(std::llround(s[2]));
  r.alignment = s[3];
  r.smoothness = s[4];
  return r;
}

}  // namespace endodepth
