// Inference of STTR-light on one rectified pair and the metrics of one frame (eval/predict.h).
#include "eval/predict.h"

#include <fmt/core.h>

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "runtime/autograd.h"
#include "runtime/error.h"

namespace endodepth::eval {

std::vector<std::uint8_t> imageBytes(const cv::Mat& m) {
  const cv::Mat c = m.isContinuous() ? m : m.clone();
  return {c.datastart, c.dataend};
}

void appendFloats(std::vector<float>& dst, const cv::Mat& m) {
  cv::Mat f;
  m.convertTo(f, CV_32F);
  if (!f.isContinuous()) f = f.clone();
  dst.insert(dst.end(), f.ptr<float>(), f.ptr<float>() + f.total());
}

namespace {

cv::Mat toMat(const std::vector<float>& v, int h, int w) {
  cv::Mat m(h, w, CV_32FC1);
  std::copy(v.begin(), v.end(), m.ptr<float>());
  return m;
}

}  // namespace

SttrPrediction predictSttr(const nets::SttrLight& model, const cv::Mat& left, const cv::Mat& right,
                           const data::Camera& camera, const nets::SttrInferOptions& memory) {
  nets::checkSttrInputSize(left.rows, left.cols, right.rows, right.cols);
  NoGradGuard no_grad;
  const int H = left.rows, W = left.cols;
  const Tensor l = nets::sttrNormalizeImages({imageBytes(left)}, H, W);
  const Tensor r = nets::sttrNormalizeImages({imageBytes(right)}, H, W);
  SttrPrediction p;
  const nets::SttrOutput out = model.infer(l, r, memory, &p.memory);
  p.disparity = toMat(out.disp.toHost(), H, W);
  p.occlusion = toMat(out.occ.toHost(), H, W);
  // Finite weights and 8-bit images give finite outputs; anything else is a defect to report, never a result.
  for (const auto& [what, m] : {std::pair<const char*, const cv::Mat*>{"disparity", &p.disparity},
                                std::pair<const char*, const cv::Mat*>{"occlusion", &p.occlusion}}) {
    cv::Point at;
    if (!cv::checkRange(*m, true, &at)) {
      throw Error(
          fmt::format("STTR-light produced a non-finite {} at pixel ({}, {}) of the {}x{} pair; "
                      "the weights or the device's kernels are broken",
                      what, at.x, at.y, W, H));
    }
  }
  p.depth = depthFromDisparity(p.disparity, camera);
  return p;
}

SttrPrediction predictSttr(const nets::SttrLight& model, const cv::Mat& left, const cv::Mat& right,
                           const data::Camera& camera, double scale, const nets::SttrInferOptions& memory) {
  if (!(scale > 0.0) || !std::isfinite(scale)) throw Error(fmt::format("--scale {}: must be > 0", scale));
  if (scale == 1.0) return predictSttr(model, left, right, camera, memory);
  const int W = left.cols, H = left.rows;
  const cv::Size small(std::max(1, static_cast<int>(std::lround(W * scale))),
                       std::max(1, static_cast<int>(std::lround(H * scale))));
  if (small.width < nets::kSttrMinSize || small.height < nets::kSttrMinSize) {
    throw Error(fmt::format("--scale {}: {}x{} becomes {}x{}, below STTR-light's {}x{}", scale, W, H,
                            small.width, small.height, nets::kSttrMinSize, nets::kSttrMinSize));
  }
  const int interp = scale < 1.0 ? cv::INTER_AREA : cv::INTER_LINEAR;
  cv::Mat l, r;
  cv::resize(left, l, small, 0, 0, interp);
  cv::resize(right, r, small, 0, 0, interp);
  SttrPrediction p = predictSttr(model, l, r, camera, memory);
  cv::Mat disp, occ;
  cv::resize(p.disparity, disp, left.size(), 0, 0, cv::INTER_LINEAR);
  cv::resize(p.occlusion, occ, left.size(), 0, 0, cv::INTER_LINEAR);
  p.disparity = disp * (static_cast<double>(W) / small.width);
  p.occlusion = occ;
  p.depth = depthFromDisparity(p.disparity, camera);
  return p;
}

void fillDisparityFromLeft(cv::Mat& disp, const cv::Mat& valid) {
  for (int y = 0; y < disp.rows; ++y) {
    float* d = disp.ptr<float>(y);
    const std::uint8_t* v = valid.ptr<std::uint8_t>(y);
    int first = -1;
    for (int x = 0; x < disp.cols; ++x) {
      if (v[x]) {
        first = x;
        break;
      }
    }
    if (first < 0) {
      std::fill(d, d + disp.cols, 0.0f);
      continue;
    }
    float last = d[first];
    for (int x = 0; x < disp.cols; ++x) {
      if (v[x]) {
        last = d[x];
      } else {
        d[x] = last;  // x < first: the first valid value
      }
    }
  }
}

cv::Mat fillOccluded(SttrPrediction& p, const data::Camera& camera) {
  const cv::Mat kept = p.occlusion <= 0.5f;
  fillDisparityFromLeft(p.disparity, kept);
  p.depth = depthFromDisparity(p.disparity, camera);
  return kept;
}

cv::Mat depthFromDisparity(const cv::Mat& disparity, const data::Camera& camera, float disp_min) {
  CV_Assert(disparity.type() == CV_32FC1);
  cv::Mat depth(disparity.size(), CV_32FC1, cv::Scalar(0));
  const double fb = camera.fx * camera.baseline_mm;
  for (int y = 0; y < disparity.rows; ++y) {
    const float* d = disparity.ptr<float>(y);
    float* z = depth.ptr<float>(y);
    for (int x = 0; x < disparity.cols; ++x) {
      const double dd = static_cast<double>(d[x]) + camera.doffs;
      z[x] = std::isfinite(dd) && dd > disp_min ? static_cast<float>(fb / dd) : 0.0f;
    }
  }
  return depth;
}

FrameMetrics frameMetrics(const cv::Mat& disparity, const cv::Mat& depth, const cv::Mat& occlusion,
                          const data::Sample& sample, float max_depth, float max_disp) {
  if (!sample.hasGt()) throw Error(fmt::format("{}: no ground truth to evaluate against", sample.name));
  const int H = sample.left.rows, W = sample.left.cols;
  auto check = [&](const cv::Mat& m, const char* what) {
    if (m.rows != H || m.cols != W || m.type() != CV_32FC1) {
      throw Error(fmt::format("{}: the predicted {} is {}x{} (type {}) but the sample is {}x{} CV_32FC1",
                              sample.name, what, m.cols, m.rows, m.type(), W, H));
    }
  };
  check(disparity, "disparity");
  check(depth, "depth");
  auto tensorOf = [&](const cv::Mat& m) {
    std::vector<float> v;
    appendFloats(v, m);
    return Tensor::fromHost(v, {H, W});
  };
  NoGradGuard no_grad;
  FrameMetrics f;
  f.depth = depthMetrics(tensorOf(depth), tensorOf(sample.depth_mm), max_depth);
  const Tensor gt_disp = tensorOf(sample.disparity_px);
  // Occluded GT pixels are left out of EPE / 3-px. Without the dataset's mask, the official rule marks the left
  // pixels whose GT match x - d falls outside the right image; that partial mask gives no IoU.
  const bool derived = sample.occlusion.empty();
  cv::Mat occ_gt = sample.occlusion;
  if (derived) {
    occ_gt = cv::Mat(H, W, CV_8UC1, cv::Scalar(0));
    for (int y = 0; y < H; ++y) {
      const float* d = sample.disparity_px.ptr<float>(y);
      for (int x = 0; x < W; ++x) {
        if (d[x] > 0.0f && static_cast<float>(x) - d[x] < 0.0f) occ_gt.at<std::uint8_t>(y, x) = 255;
      }
    }
  }
  const bool has_pred = !occlusion.empty() && !derived;
  if (!occlusion.empty()) check(occlusion, "occlusion");
  const Tensor occ_pred = has_pred ? tensorOf(occlusion) : Tensor::zeros({H, W});
  f.disp = disparityMetrics(tensorOf(disparity), gt_disp, occ_pred, tensorOf(occ_gt), max_disp);
  if (!has_pred) {
    f.disp.has_occlusion = false;
    f.disp.inter_occ = f.disp.union_occ = f.disp.inter_noc = f.disp.union_noc = 0;
  }
  return f;
}

}  // namespace endodepth::eval
