#include "train/objective.h"

#include <fmt/core.h>

#include <cmath>
#include <sstream>

#include "eval/predict.h"
#include "runtime/autograd.h"
#include "runtime/context.h"
#include "runtime/error.h"
#include "runtime/ops.h"
#include "runtime/ops_tensor.h"

namespace endodepth::train {
namespace {

StereoRig rigOf(const data::Camera& c, float disp_min) {
  StereoRig r;
  r.fx = static_cast<float>(c.fx);
  r.baseline = static_cast<float>(c.baseline_mm);
  r.doffs = static_cast<float>(c.doffs);
  r.disp_min = disp_min;
  return r;
}

}  // namespace

namespace {
int training_pool_bounds = 0;  // TrainingPoolBound objects alive
}  // namespace

TrainingPoolBound::TrainingPoolBound() {
  if (training_pool_bounds++ == 0) Context::global().pool()->setCacheSlack(std::size_t{32} << 20, 16);
}

TrainingPoolBound::~TrainingPoolBound() {
  if (--training_pool_bounds == 0) Context::global().pool()->setCacheSlack(0, 0);
}

SttrBatch makeSttrBatch(const std::vector<data::Sample>& samples) {
  if (samples.empty()) throw Error("makeSttrBatch: no sample");
  SttrBatch b;
  b.n = static_cast<int>(samples.size());
  b.height = samples[0].left.rows;
  b.width = samples[0].left.cols;
  std::vector<std::vector<std::uint8_t>> lefts, rights;
  std::vector<float> disp, depth, occ;
  for (const data::Sample& s : samples) {
    if (s.left.rows != b.height || s.left.cols != b.width || s.right.size() != s.left.size()) {
      throw Error(fmt::format("{}: the views are {}x{} / {}x{} but the batch is {}x{} (width x height)",
                              s.name, s.left.cols, s.left.rows, s.right.cols, s.right.rows, b.width,
                              b.height));
    }
    if (!s.hasGt()) throw Error(fmt::format("{}: no ground truth (a training sample needs GT)", s.name));
    nets::checkSttrInputSize(s.left.rows, s.left.cols, s.right.rows, s.right.cols);
    lefts.push_back(eval::imageBytes(s.left));
    rights.push_back(eval::imageBytes(s.right));
    eval::appendFloats(disp, s.disparity_px);
    eval::appendFloats(depth, s.depth_mm);
    if (s.occlusion.empty()) {
      occ.insert(occ.end(), s.left.total(), 0.0f);
    } else {
      for (int y = 0; y < s.occlusion.rows; ++y)
        for (int x = 0; x < s.occlusion.cols; ++x)
          occ.push_back(s.occlusion.at<std::uint8_t>(y, x) != 0 ? 1.0f : 0.0f);
    }
    b.rigs.push_back(rigOf(s.camera, 1e-2f));
    b.intrinsics.push_back(Intrinsics{static_cast<float>(s.camera.fx), static_cast<float>(s.camera.fy),
                                      static_cast<float>(s.camera.cx), static_cast<float>(s.camera.cy)});
    b.rigs.back().validate(s.name.c_str());
    b.intrinsics.back().validate(s.name);
    b.valid_pixels.push_back(cv::countNonZero(s.valid));
    b.names.push_back(s.name);
  }
  b.left = nets::sttrNormalizeImages(lefts, b.height, b.width);
  b.right = nets::sttrNormalizeImages(rights, b.height, b.width);
  b.gt_disp = Tensor::fromHost(disp, {b.n, b.height, b.width});
  b.gt_depth = Tensor::fromHost(depth, {b.n, b.height, b.width});
  b.occ_mask = Tensor::fromHost(occ, {b.n, b.height, b.width});
  return b;
}

void SttrLossConfig::parseSttrWeights(const std::string& spec) {
  std::stringstream ss(spec);
  std::string term;
  while (std::getline(ss, term, ',')) {
    if (term.empty()) continue;
    const auto colon = term.find(':');
    if (colon == std::string::npos) {
      throw Error(fmt::format("--loss '{}': term '{}' is not name:weight (names rr, l1_raw, l1, occ_be)",
                              spec, term));
    }
    const std::string name = term.substr(0, colon);
    float w = 0.0f;
    try {
      std::size_t used = 0;
      w = std::stof(term.substr(colon + 1), &used);
      if (used != term.size() - colon - 1) throw std::invalid_argument("trailing");
    } catch (const std::exception&) {
      throw Error(fmt::format("--loss '{}': the weight of '{}' is not a number", spec, name));
    }
    if (!std::isfinite(w) || w < 0) {
      throw Error(fmt::format("--loss '{}': the weight of '{}' must be finite and >= 0", spec, name));
    }
    if (name == "rr") {
      sttr.w_rr = w;
    } else if (name == "l1_raw") {
      sttr.w_l1_raw = w;
    } else if (name == "l1") {
      sttr.w_l1 = w;
    } else if (name == "occ_be") {
      sttr.w_occ_be = w;
    } else {
      throw Error(fmt::format("--loss '{}': unknown term '{}' (names rr, l1_raw, l1, occ_be)", spec, name));
    }
  }
}

std::string SttrLossConfig::sttrWeightsString() const {
  return fmt::format("rr:{},l1_raw:{},l1:{},occ_be:{}", sttr.w_rr, sttr.w_l1_raw, sttr.w_l1, sttr.w_occ_be);
}

SttrLossInputs sttrLossInputs(const nets::SttrOutput& out, const Tensor& gt_disp, const Tensor& occ_mask,
                              const Tensor& occ_mask_right) {
  SttrLossInputs in;
  in.attn = out.attn_ot;
  in.disp_low = out.disp_low;
  in.disp = out.disp;
  in.occ = out.occ;
  in.gt_disp = gt_disp;
  in.occ_mask = occ_mask;
  in.occ_mask_right = occ_mask_right;
  return in;
}

SttrObjective sttrObjective(const nets::SttrLight& model, const SttrBatch& batch, const SttrLossConfig& cfg,
                            bool always_op, const nets::SttrLight::StageHook& on_stage) {
  SttrObjective o;
  o.out = model.forward(batch.left, batch.right, batch.occ_mask, on_stage);
  o.sttr = sttrLosses(sttrLossInputs(o.out, batch.gt_disp, batch.occ_mask, batch.occ_mask_right), cfg.sttr);
  o.total = o.sttr.total;
  if (cfg.op_weight > 0.0f || always_op) {
    for (int i = 0; i < batch.n; ++i) {
      const Tensor disp_i = batch.n == 1 ? o.out.disp : narrow(o.out.disp, 0, i, 1);
      const Tensor gt_i = batch.n == 1 ? batch.gt_depth : narrow(batch.gt_depth, 0, i, 1);
      StereoRig rig = batch.rigs[static_cast<std::size_t>(i)];
      rig.disp_min = cfg.disp_min;
      const OPLoss l =
          opLoss(dispToDepth(disp_i, rig), gt_i, batch.intrinsics[static_cast<std::size_t>(i)], cfg.op);
      o.op = o.op.defined() ? add(o.op, l.op) : l.op;
      o.p2p = o.p2p.defined() ? add(o.p2p, l.p2p) : l.p2p;
      o.n2n = o.n2n.defined() ? add(o.n2n, l.n2n) : l.n2n;
    }
    if (batch.n > 1) {
      const float inv = 1.0f / static_cast<float>(batch.n);
      o.op = scale(o.op, inv);
      o.p2p = scale(o.p2p, inv);
      o.n2n = scale(o.n2n, inv);
    }
    if (cfg.op_weight > 0.0f) o.total = add(o.total, scale(o.op, cfg.op_weight));
  }
  return o;
}

}  // namespace endodepth::train
