#include "loss/metrics.h"

#include <fmt/format.h>

#include <cmath>

#include "loss/rows.h"
#include "runtime/error.h"
#include "runtime/ops.h"

namespace endodepth {
namespace {

using loss_detail::kLocal;

std::int64_t asCount(float v) {
  return static_cast<std::int64_t>(std::llround(v));
}

void requireSame(const Tensor& a, const Tensor& b, const char* op, const char* an, const char* bn) {
  if (!a.defined() || !b.defined()) throw Error(fmt::format("{}: {} or {} is undefined", op, an, bn));
  if (a.shape() != b.shape()) {
    throw Error(fmt::format("{}: {} {} and {} {} differ in shape", op, an, a.shapeStr(), bn, b.shapeStr()));
  }
}

}  // namespace

double DepthMetrics::rmse() const {
  return count > 0 ? std::sqrt(sum_sq / static_cast<double>(count)) : 0.0;
}

void DepthMetrics::merge(const DepthMetrics& o) {
  count += o.count;
  invalid_predictions += o.invalid_predictions;
  sum_abs += o.sum_abs;
  sum_sq += o.sum_sq;
}

double DisparityMetrics::iou() const {
  const std::int64_t u = union_occ + union_noc;
  return has_occlusion && u > 0 ? static_cast<double>(inter_occ + inter_noc) / static_cast<double>(u) : 0.0;
}

void DisparityMetrics::merge(const DisparityMetrics& o) {
  count += o.count;
  invalid_predictions += o.invalid_predictions;
  bad_pixels += o.bad_pixels;
  sum_abs += o.sum_abs;
  inter_occ += o.inter_occ;
  union_occ += o.union_occ;
  inter_noc += o.inter_noc;
  union_noc += o.union_noc;
  has_occlusion = has_occlusion || o.has_occlusion;
}

DepthMetrics depthMetrics(const Tensor& pred, const Tensor& gt, float max_depth) {
  const char* op = "depthMetrics";
  requireSame(pred, gt, op, "pred", "gt");
  const int n = detail::toInt(pred.numel() * 4, op) / 4;
  Tensor rows = Tensor::empty({4, std::max(n, 1)});
  launch1d({"loss.cl", "metrics_depth"}, n, kLocal, pred.buffer(), gt.buffer(), n, max_depth, rows.buffer());
  const std::vector<float> s = loss_detail::rowSums(rows, 4, n).toHost();
  DepthMetrics m;
  m.count = asCount(s[0]);
  m.sum_abs = s[1];
  m.sum_sq = s[2];
  m.invalid_predictions = asCount(s[3]);
  return m;
}

DisparityMetrics disparityMetrics(const Tensor& pred, const Tensor& gt, const Tensor& occ_pred,
                                  const Tensor& occ_mask, float max_disp, float threshold) {
  const char* op = "disparityMetrics";
  requireSame(pred, gt, op, "pred", "gt");
  if (occ_pred.defined() != occ_mask.defined()) {
    throw Error("disparityMetrics: give both occ_pred and occ_mask, or neither");
  }
  const bool has_occ = occ_pred.defined();
  if (has_occ) {
    requireSame(pred, occ_pred, op, "pred", "occ_pred");
    requireSame(pred, occ_mask, op, "pred", "occ_mask");
  }
  const int n = detail::toInt(pred.numel() * 8, op) / 8;
  Tensor rows = Tensor::empty({8, std::max(n, 1)});
  const Tensor& op_buf = has_occ ? occ_pred : pred;
  const Tensor& om_buf = has_occ ? occ_mask : pred;
  launch1d({"loss.cl", "metrics_disp"}, n, kLocal, pred.buffer(), gt.buffer(), op_buf.buffer(),
           om_buf.buffer(), n, max_disp, threshold, has_occ ? 1 : 0, rows.buffer());
  const std::vector<float> s = loss_detail::rowSums(rows, 8, n).toHost();
  DisparityMetrics m;
  m.count = asCount(s[0]);
  m.sum_abs = s[1];
  m.bad_pixels = asCount(s[2]);
  m.inter_occ = asCount(s[3]);
  m.union_occ = asCount(s[4]);
  m.inter_noc = asCount(s[5]);
  m.union_noc = asCount(s[6]);
  m.invalid_predictions = asCount(s[7]);
  m.has_occlusion = has_occ;
  return m;
}

}  // namespace endodepth
