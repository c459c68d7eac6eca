// Host wrapper of STTR's losses (kernels/loss.cl).
#include "loss/sttr_loss.h"

#include <fmt/format.h>

#include "loss/rows.h"
#include "runtime/autograd.h"
#include "runtime/error.h"
#include "runtime/ops.h"

namespace endodepth {
namespace {

using loss_detail::kLocal;
constexpr const char* kFile = "loss.cl";
constexpr int kRows = 8;  // STTR_ROWS

void requireShape(const Tensor& t, const Shape& s, const char* which) {
  if (!t.defined()) throw Error(fmt::format("sttrLosses: {} is undefined", which));
  if (t.shape() != s) {
    throw Error(fmt::format("sttrLosses: {} must be {}, got {}", which, shapeString(s), t.shapeStr()));
  }
}

}  // namespace

SttrLosses sttrLosses(const SttrLossInputs& in, const SttrLossOptions& o) {
  const char* op = "sttrLosses";
  if (!in.gt_disp.defined() || in.gt_disp.ndim() != 3) {
    throw Error(fmt::format("sttrLosses: gt_disp must be [N, H, W], got {}",
                            in.gt_disp.defined() ? in.gt_disp.shapeStr() : "undefined"));
  }
  if (o.downsample < 1) throw Error("sttrLosses: downsample must be >= 1");
  const int B = detail::toInt(in.gt_disp.size(0), op), H = detail::toInt(in.gt_disp.size(1), op),
            W = detail::toInt(in.gt_disp.size(2), op);
  const int s = o.downsample, h = (H + s - 1) / s, w = (W + s - 1) / s;
  const Shape full{B, H, W};
  requireShape(in.attn, {B, h, w + 1, w + 1}, "attn");
  requireShape(in.disp_low, {B, h, w}, "disp_low");
  requireShape(in.disp, full, "disp");
  requireShape(in.occ, full, "occ");
  Tensor occ_l = in.occ_mask.defined() ? in.occ_mask : Tensor::zeros(full);
  Tensor occ_r = in.occ_mask_right.defined() ? in.occ_mask_right : Tensor::zeros(full);
  requireShape(occ_l, full, "occ_mask");
  requireShape(occ_r, full, "occ_mask_right");
  const int n = detail::toInt(static_cast<std::int64_t>(B) * H * W * kRows, op) / kRows;
  const int HW = H * W;

  // Per-sample valid counts (samples without a valid pixel are skipped).
  Tensor ind = Tensor::empty({std::max(n, 1)});
  launch1d({kFile, "sttr_valid"}, n, kLocal, in.gt_disp.buffer(), n, o.max_disp, ind.buffer());
  Tensor counts = loss_detail::rowSums(ind, B, HW);

  Tensor terms = Tensor::empty({kRows, std::max(n, 1)});
  launch1d({kFile, "sttr_terms"}, n, kLocal, in.attn.buffer(), in.disp_low.buffer(), in.disp.buffer(),
           in.occ.buffer(), in.gt_disp.buffer(), occ_l.buffer(), occ_r.buffer(), counts.buffer(), B, H, W, h,
           w, s, o.max_disp, terms.buffer());
  Tensor sums = loss_detail::rowSums(terms, kRows, n);
  SttrLosses out{Tensor::empty({}), Tensor::empty({}), Tensor::empty({}),
                 Tensor::empty({}), Tensor::empty({}), Tensor::empty({4})};
  launch1d({kFile, "sttr_finalize"}, 1, 1, sums.buffer(), o.w_rr, o.w_l1_raw, o.w_l1, o.w_occ_be,
           out.rr.buffer(), out.l1_raw.buffer(), out.l1.buffer(), out.occ_be.buffer(), out.total.buffer(),
           out.counts.buffer());

  if (needsGrad({in.attn, in.disp_low, in.disp, in.occ})) {
    const Tensor stats = out.counts;
    const SttrLossInputs inp = in;
    record(op, {in.attn, in.disp_low, in.disp, in.occ}, {out.rr, out.l1_raw, out.l1, out.occ_be, out.total},
           [inp, occ_l, occ_r, counts, stats, o, B, H, W, h, w, s, n, HW](const std::vector<Tensor>& g) {
             const Tensor& zero = loss_detail::zeroScalar();
             auto gr = [&](int k) -> const Tensor& { return g[k].defined() ? g[k] : zero; };
             Tensor wts = Tensor::empty({4});
             launch1d({kFile, "sttr_bwd_weights"}, 1, 1, gr(0).buffer(), gr(1).buffer(), gr(2).buffer(),
                      gr(3).buffer(), gr(4).buffer(), stats.buffer(), o.w_rr, o.w_l1_raw, o.w_l1, o.w_occ_be,
                      wts.buffer());
             if (inp.attn.requiresGrad()) {
               GradSlot sl = gradSlot(inp.attn);
               launch1d({kFile, "sttr_bwd_attn"}, inp.attn.numel(), kLocal, inp.attn.buffer(),
                        inp.gt_disp.buffer(), occ_l.buffer(), occ_r.buffer(), counts.buffer(), wts.buffer(),
                        B, H, W, h, w, s, o.max_disp, sl.beta, sl.grad.buffer());
             }
             if (inp.disp_low.requiresGrad()) {
               GradSlot sl = gradSlot(inp.disp_low);
               launch1d({kFile, "sttr_bwd_disp_low"}, inp.disp_low.numel(), kLocal, inp.disp_low.buffer(),
                        inp.gt_disp.buffer(), counts.buffer(), wts.buffer(), B, H, W, h, w, s, o.max_disp,
                        sl.beta, sl.grad.buffer());
             }
             const int wd = inp.disp.requiresGrad() ? 1 : 0, wo = inp.occ.requiresGrad() ? 1 : 0;
             if (wd || wo) {
               GradSlot sd, so;
               if (wd) sd = gradSlot(inp.disp);
               if (wo) so = gradSlot(inp.occ);
               const cl::Buffer& bd = wd ? sd.grad.buffer() : inp.disp.buffer();
               const cl::Buffer& bo = wo ? so.grad.buffer() : inp.occ.buffer();
               launch1d({kFile, "sttr_bwd_full"}, n, kLocal, inp.disp.buffer(), inp.occ.buffer(),
                        inp.gt_disp.buffer(), occ_l.buffer(), counts.buffer(), wts.buffer(), B, HW,
                        o.max_disp, wd, sd.beta, bd, wo, so.beta, bo);
             }
           });
  }
  return out;
}

}  // namespace endodepth
