// Host wrapper of the OP loss kernels (kernels/oploss.cl): a GT-only count pass, then one fused pass over pred
// and gt that computes the loss terms and, when a gradient is wanted, the gradient of op for an upstream 1; the
// usual backward (only op differentiated) scales it by g_op. No atomics; every sum in a fixed order.
#include "loss/oploss.h"

#include <fmt/format.h>

#include <cmath>

#include "loss/rows.h"
#include "runtime/autograd.h"
#include "runtime/error.h"
#include "runtime/ops.h"

namespace endodepth {
namespace {

constexpr const char* kFile = "oploss.cl";
constexpr int kOut = 12;             // OP_OUT: output columns per work-item
constexpr int kRows = 64;            // rows per work-item of op_counts / op_fused (any value >= 1)
constexpr int kLanes = 16;           // OP_LANES: values per work-item of op_bwd_scale
constexpr std::size_t kLocalX = 16;  // fixed work-group width of the strip kernels (1 was slower on PoCL)

// The strip tiling of op_counts / op_fused: (strips, chunks, B); one work-item per strip x chunk x image.
struct Tiling {
  int strips = 0, chunks = 0, nwi = 0;
};
Tiling tiling(const DepthDims& d) {
  Tiling t;
  t.strips = (d.W + kOut - 1) / kOut;
  t.chunks = (d.H + kRows - 1) / kRows;
  t.nwi = d.B * t.strips * t.chunks;
  return t;
}

template <typename... Args>
void launchStrips(const char* name, const DepthDims& d, const Tiling& t, const Args&... args) {
  auto& ctx = Context::global();
  ctx.run({kFile, name},
          cl::NDRange(roundUp(static_cast<std::size_t>(t.strips), kLocalX),
                      static_cast<std::size_t>(t.chunks), static_cast<std::size_t>(d.B)),
          cl::NDRange(kLocalX, 1, 1), args...);
}

// A scalar tensor holding 1 (the upstream gradient of the gradient op_fused writes in the forward).
const Tensor& oneScalar() {
  static const Tensor one = Tensor::full({}, 1.0f);
  return one;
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
  const Tiling t = tiling(d);
  const bool grad = needsGrad({pred});
  // csum = [valid pixels, normal-valid pixels, pairs], lsum = [p2p, alignment, smoothness sums].
  Tensor csum, lsum;
  // With a gradient wanted, the fused pass also writes F, the gradient of op w.r.t. pred for an upstream 1:
  // the backward of the usual case (only op differentiated) is then g_op F.
  Tensor F = grad && N > 0 ? Tensor::empty({N}) : Tensor();
  // op_fused over pred and gt; want_grad writes the gradient for the upstream scalars (g_op, g_p2p, g_n2n)
  // into dst with acc_beta.
  const auto fused = [d, t, K, o](const Tensor& p, const Tensor& g, const Tensor& counts,
                                  const Tensor& partials, bool want_grad, const Tensor& g_op,
                                  const Tensor& g_p2p, const Tensor& g_n2n, float acc_beta,
                                  const Tensor& dst) {
    launchStrips("op_fused", d, t, p.buffer(), g.buffer(), counts.buffer(), d.B, d.H, d.W, t.strips, t.chunks,
                 kRows, K.fx, K.fy, K.cx, K.cy, o.alpha1, o.alpha2, o.beta, want_grad ? 1 : 0, g_op.buffer(),
                 g_p2p.buffer(), g_n2n.buffer(), acc_beta, partials.buffer(), dst.buffer());
  };
  if (N == 0) {
    csum = Tensor::zeros({3});
    lsum = Tensor::zeros({3});
  } else {
    Tensor counts = Tensor::empty({3, t.nwi});
    launchStrips("op_counts", d, t, gt.buffer(), d.B, d.H, d.W, t.strips, t.chunks, kRows, counts.buffer());
    csum = loss_detail::rowSums(counts, 3, t.nwi);
    Tensor partials = Tensor::empty({3, t.nwi});
    const Tensor& zero = loss_detail::zeroScalar();
    fused(pred, gt, csum, partials, grad, grad ? oneScalar() : zero, zero, zero, 0.0f, grad ? F : partials);
    lsum = loss_detail::rowSums(partials, 3, t.nwi);
  }
  OPLoss out{Tensor::empty({}), Tensor::empty({}), Tensor::empty({}), Tensor::empty({5})};
  launch1d({kFile, "op_finalize"}, 1, 1, csum.buffer(), lsum.buffer(), o.alpha1, o.alpha2, o.beta,
           out.op.buffer(), out.p2p.buffer(), out.n2n.buffer(), out.stats.buffer());
  if (grad) {
    record(op, {pred}, {out.op, out.p2p, out.n2n},
           [pred, gt, F, csum, t, N, fused](const std::vector<Tensor>& g) {
             GradSlot s = gradSlot(pred);
             if (N == 0) return;
             if (g[0].defined() && !g[1].defined() && !g[2].defined()) {
               const auto n16 = static_cast<std::size_t>((N + kLanes - 1) / kLanes);
               launch1d({kFile, "op_bwd_scale"}, n16, loss_detail::kLocal, F.buffer(), g[0].buffer(), N,
                        s.beta, s.grad.buffer());
               return;
             }
             // p2p or n2n has its own upstream gradient: run the fused pass again with these weights,
             // straight into the gradient (its partial sums go to a scratch buffer).
             const Tensor& zero = loss_detail::zeroScalar();
             Tensor scratch = Tensor::empty({3, t.nwi});
             fused(pred, gt, csum, scratch, true, g[0].defined() ? g[0] : zero, g[1].defined() ? g[1] : zero,
                   g[2].defined() ? g[2] : zero, s.beta, s.grad);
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
