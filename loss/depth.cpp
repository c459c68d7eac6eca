#include "loss/depth.h"

#include <fmt/format.h>

#include <cmath>

#include "loss/rows.h"
#include "runtime/autograd.h"
#include "runtime/error.h"
#include "runtime/ops.h"

namespace endodepth {

using loss_detail::kLocal;

void StereoRig::validate(const char* what) const {
  auto check = [&](const char* name, float v, bool positive) {
    if (!std::isfinite(v) || (positive && v <= 0.0f)) {
      throw Error(
          fmt::format("{}: {} must be {}, got {}", what, name, positive ? "finite and > 0" : "finite", v));
    }
  };
  check("fx", fx, true);
  check("baseline", baseline, true);
  check("doffs", doffs, false);
  check("disp_min", disp_min, true);
}

Tensor dispToDepth(const Tensor& disp, const StereoRig& rig) {
  const char* op = "dispToDepth";
  rig.validate(op);
  if (!disp.defined()) throw Error("dispToDepth: the disparity is undefined");
  const int n = detail::toInt(disp.numel(), op);
  const float fB = rig.fx * rig.baseline;
  Tensor Z = Tensor::empty(disp.shape());
  launch1d({"geometry.cl", "disp_to_depth_fwd"}, n, kLocal, disp.buffer(), n, fB, rig.doffs, rig.disp_min,
           Z.buffer());
  if (needsGrad({disp})) {
    record(op, {disp}, {Z}, [disp, n, fB, rig](const std::vector<Tensor>& g) {
      GradSlot s = gradSlot(disp);
      launch1d({"geometry.cl", "disp_to_depth_bwd"}, n, kLocal, g[0].buffer(), disp.buffer(), n, fB,
               rig.doffs, rig.disp_min, s.beta, s.grad.buffer());
    });
  }
  return Z;
}

Tensor depthToDisp(const Tensor& depth, const StereoRig& rig) {
  const char* op = "depthToDisp";
  rig.validate(op);
  if (!depth.defined()) throw Error("depthToDisp: the depth is undefined");
  const int n = detail::toInt(depth.numel(), op);
  const float fB = rig.fx * rig.baseline;
  Tensor D = Tensor::empty(depth.shape());
  launch1d({"geometry.cl", "depth_to_disp_fwd"}, n, kLocal, depth.buffer(), n, fB, rig.doffs, D.buffer());
  if (needsGrad({depth})) {
    record(op, {depth}, {D}, [depth, n, fB](const std::vector<Tensor>& g) {
      GradSlot s = gradSlot(depth);
      launch1d({"geometry.cl", "depth_to_disp_bwd"}, n, kLocal, g[0].buffer(), depth.buffer(), n, fB, s.beta,
               s.grad.buffer());
    });
  }
  return D;
}

}  // namespace endodepth
