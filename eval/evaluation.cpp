#include "eval/evaluation.h"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/calib3d.hpp>
#include <tuple>

#include "data/fs.h"
#include "data/image_io.h"
#include "data/io_depth.h"
#include "data/run_log.h"
#include "data/visualize.h"
#include "runtime/error.h"
#include "specular/stage.h"

namespace endodepth::eval {
namespace fs = std::filesystem;

namespace {

using Clock = std::chrono::steady_clock;
double secondsSince(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

bool startsWith(const std::string& s, const std::string& prefix) {
  return s.rfind(prefix, 0) == 0;
}

// ----------------------------------------------------------------------------------------------- accumulation
void addFrame(SequenceResult& s, const FrameResult& f) {
  ++s.frames;
  s.depth.merge(f.metrics.depth);
  s.disp.merge(f.metrics.disp);
  s.gt_pixels += f.gt_pixels;
  s.no_prediction += f.no_prediction;
  if (f.metrics.depth.count > 0) {
    ++s.frame_mean.frames;
    s.frame_mean.mae += f.metrics.depth.mae();
    s.frame_mean.rmse += f.metrics.depth.rmse();
    s.frame_mean.epe += f.metrics.disp.epe();
    s.frame_mean.bad3 += f.metrics.disp.badRate();
  }
}

void finishMeans(SequenceResult& s) {
  if (s.frame_mean.frames == 0) return;
  const double n = s.frame_mean.frames;
  s.frame_mean.mae /= n;
  s.frame_mean.rmse /= n;
  s.frame_mean.epe /= n;
  s.frame_mean.bad3 /= n;
}

// GT pixels the depth metrics cover, and those of them without a prediction of the method's own.
std::pair<std::int64_t, std::int64_t> coverage(const Prediction& p, const data::Sample& s, float max_depth) {
  std::int64_t gt = 0, missing = 0;
  for (int y = 0; y < s.depth_mm.rows; ++y) {
    const float* g = s.depth_mm.ptr<float>(y);
    const float* z = p.depth.ptr<float>(y);
    const std::uint8_t* m = p.predicted.empty() ? nullptr : p.predicted.ptr<std::uint8_t>(y);
    for (int x = 0; x < s.depth_mm.cols; ++x) {
      if (!(std::isfinite(g[x]) && g[x] > 0.0f && (max_depth <= 0.0f || g[x] <= max_depth))) continue;
      ++gt;
      const bool own = m != nullptr ? m[x] != 0 : (std::isfinite(z[x]) && z[x] > 0.0f);
      if (!own) ++missing;
    }
  }
  return {gt, missing};
}

std::vector<std::size_t> savedIndices(std::size_t n, int want) {
  std::vector<std::size_t> idx;
  if (want <= 0 || n == 0) return idx;
  const std::size_t k = std::min<std::size_t>(n, static_cast<std::size_t>(want));
  for (std::size_t j = 0; j < k; ++j) idx.push_back(k == 1 ? 0 : j * (n - 1) / (k - 1));
  idx.erase(std::unique(idx.begin(), idx.end()), idx.end());
  return idx;
}

std::string safeName(const std::string& name) {
  std::string s = name;
  for (char& c : s)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_' || c == '.')) c = '_';
  return s;
}

SavedFrame saveFrame(const fs::path& dir, const data::Sample& s, const cv::Mat& left_shown,
                     const Prediction& p, const EvalOptions& o) {
  data::makeDirs(dir);
  SavedFrame sf;
  sf.name = s.name;
  sf.dir = dir;
  data::writeImage8(dir / "left.png", left_shown);
  data::writePfm(dir / "disparity.pfm", p.disparity);
  data::writeExr(dir / "depth.exr", p.depth);
  data::writeExr(dir / "gt_depth.exr", s.depth_mm);
  const data::ValueRange range = data::depthPercentileRange(s.depth_mm);
  data::writeImage8(dir / "depth_color.png", data::colourDepth(p.depth, range));
  data::writeImage8(dir / "gt_depth_color.png", data::colourDepth(s.depth_mm, range));
  // the same two with their colour bar (the GT's range), and pictures of both point clouds
  data::writeImage8(dir / "depth_scale.png", data::colourDepthWithScale(p.depth, range, "depth mm"));
  data::writeImage8(dir / "gt_depth_scale.png", data::colourDepthWithScale(s.depth_mm, range, "GT mm"));
  data::writeImage8(dir / "points_view.png",
                    data::renderPointCloud(p.depth, p.occlusion, left_shown, s.camera));
  data::writeImage8(dir / "gt_points_view.png", data::renderPointCloud(s.depth_mm, {}, left_shown, s.camera));
  const cv::Mat err = data::depthErrorMap(p.depth, s.depth_mm, o.max_depth);
  data::writeExr(dir / "error_mm.exr", err);
  data::writeImage8(dir / "error_color.png", data::colourError(err, o.error_scale_mm, &sf.error_scale_mm));
  if (!p.occlusion.empty()) data::writePfm(dir / "occlusion.pfm", p.occlusion);
  sf.points = data::writePly(dir / "points.ply", p.depth, p.occlusion, left_shown, s.camera,
                             "endodepth eval prediction, units mm");
  data::writePly(dir / "gt_points.ply", s.depth_mm, {}, left_shown, s.camera,
                 "endodepth eval ground truth, units mm");
  return sf;
}

void checkPrediction(const Prediction& p, const data::Sample& s) {
  auto check = [&](const cv::Mat& m, const char* what, bool optional) {
    if (optional && m.empty()) return;
    if (m.rows != s.left.rows || m.cols != s.left.cols || m.type() != CV_32FC1) {
      throw Error(fmt::format("{}: the predicted {} is {}x{} (type {}) but the frame is {}x{} CV_32FC1",
                              s.name, what, m.cols, m.rows, m.type(), s.left.cols, s.left.rows));
    }
  };
  check(p.disparity, "disparity", false);
  check(p.depth, "depth", false);
  check(p.occlusion, "occlusion", true);
  if (!p.predicted.empty() && (p.predicted.size() != s.left.size() || p.predicted.type() != CV_8UC1))
    throw Error(fmt::format("{}: the prediction mask must be CV_8UC1 of the frame's size", s.name));
}

// Loads every selected frame once before the first is evaluated, so that a missing or truncated file, a pair of
// different sizes or a frame without GT stops the run before any result is written.
void checkFrames(const data::Dataset& dataset, const std::vector<std::size_t>& selected, bool progress) {
  const auto t0 = Clock::now();
  for (std::size_t k = 0; k < selected.size(); ++k) {
    const std::size_t i = selected[k];
    data::Sample s;
    try {
      s = dataset.load(i);
    } catch (const Error& e) {
      throw Error(fmt::format("{} frame {} ('{}'): {}", dataset.kind(), i, dataset.name(i), e.what()));
    }
    if (!s.skip.empty()) continue;
    if (!s.hasGt()) {
      throw Error(fmt::format("{} sample '{}' (frame {}): no ground truth to evaluate against",
                              dataset.kind(), s.name, i));
    }
    if (s.right.size() != s.left.size()) {
      throw Error(fmt::format("{} sample '{}' (frame {}): the left view is {}x{} but the right is {}x{}",
                              dataset.kind(), s.name, i, s.left.cols, s.left.rows, s.right.cols,
                              s.right.rows));
    }
    for (const auto& [what, m] : {std::pair<const char*, const cv::Mat*>{"depth", &s.depth_mm},
                                  std::pair<const char*, const cv::Mat*>{"disparity", &s.disparity_px}}) {
      if (!m->empty() && m->size() != s.left.size()) {
        throw Error(fmt::format("{} sample '{}' (frame {}): the GT {} is {}x{} but the images are {}x{}",
                                dataset.kind(), s.name, i, what, m->cols, m->rows, s.left.cols, s.left.rows));
      }
    }
    if (progress && secondsSince(t0) > 2.0 && (k + 1 == selected.size() || k % 50 == 0)) {
      std::fprintf(stderr, "%s\n", fmt::format("checked {}/{} frames", k + 1, selected.size()).c_str());
    }
  }
}

// ------------------------------------------------------------------------------------------------ SGBM
int sgbmModeOf(const std::string& m) {
  if (m == "sgbm") return cv::StereoSGBM::MODE_SGBM;
  if (m == "hh") return cv::StereoSGBM::MODE_HH;
  if (m == "3way") return cv::StereoSGBM::MODE_SGBM_3WAY;
  if (m == "hh4") return cv::StereoSGBM::MODE_HH4;
  throw Error(fmt::format("--sgbm-mode {}: unknown mode (sgbm, hh, 3way, hh4)", m));
}

// --------------------------------------------------------------------------------------------- CSV / table
std::string num(double v, int precision = 6) {
  if (!std::isfinite(v)) return "nan";
  return fmt::format("{:.{}g}", v, precision);
}

std::string csvQuote(const std::string& s) {
  if (s.find_first_of(",\"\n") == std::string::npos) return s;
  std::string q = "\"";
  for (char c : s) q += c == '"' ? std::string("\"\"") : std::string(1, c);
  return q + "\"";
}

nlohmann::json metricsJson(const SequenceResult& s) {
  nlohmann::json j;
  j["name"] = s.name;
  j["frames"] = s.frames;
  j["depth"] = {{"mae_mm", s.depth.mae()},
                {"rmse_mm", s.depth.rmse()},
                {"pixels", s.depth.count},
                {"invalid_predictions", s.depth.invalid_predictions}};
  j["disparity"] = {{"epe_px", s.disp.epe()},
                    {"bad3", s.disp.badRate()},
                    {"pixels", s.disp.count},
                    {"invalid_predictions", s.disp.invalid_predictions}};
  j["occlusion_iou"] = s.disp.has_occlusion ? nlohmann::json(s.disp.iou()) : nlohmann::json(nullptr);
  j["gt_pixels"] = s.gt_pixels;
  j["no_prediction_pixels"] = s.no_prediction;
  j["no_prediction_share"] = s.noPredictionShare();
  j["frame_mean"] = {{"frames", s.frame_mean.frames},
                     {"mae_mm", s.frame_mean.mae},
                     {"rmse_mm", s.frame_mean.rmse},
                     {"epe_px", s.frame_mean.epe},
                     {"bad3", s.frame_mean.bad3}};
  return j;
}

std::string csvRow(const SequenceResult& s) {
  return fmt::format("{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n", csvQuote(s.name), s.frames,
                     s.depth.count, num(s.depth.mae()), num(s.depth.rmse()), s.disp.count, num(s.disp.epe()),
                     num(s.disp.badRate()), s.disp.has_occlusion ? num(s.disp.iou()) : std::string(),
                     s.depth.invalid_predictions, num(s.noPredictionShare()), s.frame_mean.frames,
                     num(s.frame_mean.mae), num(s.frame_mean.rmse), num(s.frame_mean.epe));
}

double tableMae(const SequenceResult& s, AllWeighting w) {
  return w == AllWeighting::Pixel ? s.depth.mae() : s.frame_mean.mae;
}
double tableRmse(const SequenceResult& s, AllWeighting w) {
  return w == AllWeighting::Pixel ? s.depth.rmse() : s.frame_mean.rmse;
}
double tableEpe(const SequenceResult& s, AllWeighting w) {
  return w == AllWeighting::Pixel ? s.disp.epe() : s.frame_mean.epe;
}
double tableBad3(const SequenceResult& s, AllWeighting w) {
  return w == AllWeighting::Pixel ? s.disp.badRate() : s.frame_mean.bad3;
}

std::string latexEscape(const std::string& s) {
  std::string o;
  for (char c : s) {
    if (c == '_' || c == '%' || c == '&' || c == '#' || c == '$') o += '\\';
    o += c;
  }
  return o;
}

}  // namespace

// ----------------------------------------------------------------------------------------------- predictors
SttrPredictor::SttrPredictor(std::shared_ptr<nets::SttrLight> model, std::string name, double scale,
                             bool fill_occluded, nets::SttrInferOptions memory)
    : model_(std::move(model)),
      name_(std::move(name)),
      scale_(scale),
      fill_occluded_(fill_occluded),
      memory_(memory) {
  if (!model_) throw Error("SttrPredictor: no model");
  if (!(scale_ > 0.0) || !std::isfinite(scale_)) throw Error(fmt::format("--scale {}: must be > 0", scale_));
  model_->eval();
}

std::string SttrPredictor::configJson() const {
  return nlohmann::json{{"model", "sttr-light"},
                        {"mode", "eval"},
                        {"disp_min_px", 1e-2},
                        {"scale", scale_},
                        {"fill_occluded", fill_occluded_},
                        {"memory_budget_bytes", memory_.memory_budget}}
      .dump();
}

Prediction SttrPredictor::predict(const data::Sample& sample) {
  SttrPrediction s = predictSttr(*model_, sample.left, sample.right, sample.camera, scale_, memory_);
  Prediction p;
  if (fill_occluded_) p.predicted = fillOccluded(s, sample.camera) & (s.depth > 0.0f);
  p.disparity = s.disparity;
  p.occlusion = s.occlusion;
  p.depth = s.depth;
  return p;
}

void SgbmParams::validate() const {
  if (num_disparities < 0 || num_disparities % 16 != 0)
    throw Error(fmt::format("--sgbm-num-disp {}: must be a positive multiple of 16 (or 0 = from the GT)",
                            num_disparities));
  if (block_size < 0 || (block_size > 0 && (block_size % 2 == 0 || block_size > 11)))
    throw Error(fmt::format("--sgbm-block {}: must be odd and in 1..11 (or 0 = from the width)", block_size));
  if (p1 < 0 || p2 < 0 || (p1 > 0 && p2 > 0 && p2 <= p1))
    throw Error(fmt::format("--sgbm-p1 {} / --sgbm-p2 {}: must be >= 0 and P2 > P1", p1, p2));
  if (uniqueness < 0 || uniqueness > 100)
    throw Error(fmt::format("--sgbm-uniqueness {}: must be in 0..100 (%)", uniqueness));
  if (speckle_window < 0) throw Error(fmt::format("--sgbm-speckle-window {}: must be >= 0", speckle_window));
  if (speckle_range < 0) throw Error(fmt::format("--sgbm-speckle-range {}: must be >= 0", speckle_range));
  if (pre_filter_cap < 1 || pre_filter_cap > 63)
    throw Error(fmt::format("--sgbm-prefilter-cap {}: must be in 1..63", pre_filter_cap));
  sgbmModeOf(mode);
}

SgbmInvalid parseSgbmInvalid(const std::string& name) {
  if (name == "fill") return SgbmInvalid::Fill;
  if (name == "skip") return SgbmInvalid::Skip;
  throw Error(fmt::format("--sgbm-invalid {}: unknown rule (fill, skip)", name));
}

std::string sgbmInvalidName(SgbmInvalid v) {
  return v == SgbmInvalid::Fill ? "fill" : "skip";
}

int sgbmBlockSize(int width) {
  int b = width / 160;
  if (b % 2 == 0) ++b;
  return std::clamp(b, 3, 11);
}

int sgbmNumDisparities(const SgbmParams& p, const data::Sample& s) {
  if (p.num_disparities > 0) return p.num_disparities;
  double max_d = 0;
  if (!s.disparity_px.empty()) {
    for (int y = 0; y < s.disparity_px.rows; ++y) {
      const float* d = s.disparity_px.ptr<float>(y);
      for (int x = 0; x < s.disparity_px.cols; ++x)
        if (std::isfinite(d[x]) && d[x] > 0) max_d = std::max(max_d, static_cast<double>(d[x]));
    }
  }
  const int need = static_cast<int>(std::ceil(1.1 * max_d)) - p.min_disparity;
  int n = std::max(16, (need + 15) / 16 * 16);
  const int cap = std::max(16, (s.left.cols - 1) / 16 * 16);
  return std::min(n, cap);
}

SgbmPredictor::SgbmPredictor(SgbmParams params) : params_(std::move(params)) {
  params_.validate();
}

std::string SgbmPredictor::configJson() const {
  const SgbmParams& p = params_;
  return nlohmann::json{
      {"method", "cv::StereoSGBM"},
      {"num_disparities", p.num_disparities == 0 ? nlohmann::json("auto (1.1 x max GT, x16)")
                                                 : nlohmann::json(p.num_disparities)},
      {"block_size",
       p.block_size == 0 ? nlohmann::json("auto (odd(width/160), 3..11)") : nlohmann::json(p.block_size)},
      {"p1", p.p1 == 0 ? nlohmann::json("8*3*bs^2") : nlohmann::json(p.p1)},
      {"p2", p.p2 == 0 ? nlohmann::json("32*3*bs^2") : nlohmann::json(p.p2)},
      {"min_disparity", p.min_disparity},
      {"uniqueness_ratio", p.uniqueness},
      {"speckle_window_size", p.speckle_window},
      {"speckle_range", p.speckle_range},
      {"disp12_max_diff", p.disp12_max_diff},
      {"pre_filter_cap", p.pre_filter_cap},
      {"mode", p.mode},
      {"invalid", sgbmInvalidName(p.invalid)}}
      .dump();
}

Prediction SgbmPredictor::predict(const data::Sample& s) {
  const SgbmParams& p = params_;
  const int bs = p.block_size > 0 ? p.block_size : sgbmBlockSize(s.left.cols);
  const int nd = sgbmNumDisparities(p, s);
  const int p1 = p.p1 > 0 ? p.p1 : 8 * 3 * bs * bs;
  const int p2 = p.p2 > 0 ? p.p2 : 32 * 3 * bs * bs;
  auto sgbm = cv::StereoSGBM::create(p.min_disparity, nd, bs, p1, std::max(p2, p1 + 1), p.disp12_max_diff,
                                     p.pre_filter_cap, p.uniqueness, p.speckle_window, p.speckle_range,
                                     sgbmModeOf(p.mode));
  cv::Mat raw;  // CV_16S, disparity x 16; invalid = (min_disparity - 1) * 16
  sgbm->compute(s.left, s.right, raw);
  Prediction out;
  raw.convertTo(out.disparity, CV_32F, 1.0 / 16.0);
  out.predicted = raw >= static_cast<short>(p.min_disparity * 16);
  if (p.invalid == SgbmInvalid::Fill) {
    fillDisparityFromLeft(out.disparity, out.predicted);
  } else {
    out.disparity.setTo(std::numeric_limits<float>::quiet_NaN(), out.predicted == 0);
  }
  out.depth = depthFromDisparity(out.disparity, s.camera);
  if (p.invalid == SgbmInvalid::Skip)
    out.depth.setTo(std::numeric_limits<float>::quiet_NaN(), out.predicted == 0);
  return out;
}

// -------------------------------------------------------------------------------------------------- rules
std::string sequenceOf(const std::string& kind, const std::string& name, const std::string& whole) {
  if (kind == "scared") {
    std::size_t start = 0;
    while (start <= name.size()) {
      const std::size_t end = std::min(name.find('/', start), name.size());
      if (startsWith(name.substr(start, end - start), "keyframe")) return name.substr(0, end);
      if (end == name.size()) break;
      start = end + 1;
    }
    return name;
  }
  const std::size_t slash = name.rfind('/');
  return slash == std::string::npos || slash == 0 ? whole : name.substr(0, slash);
}

float defaultMaxDepth(const std::string& kind) {
  if (kind == "scared" || kind == "scared-sequence") return 150.0f;
  if (kind == "hamlyn") return 300.0f;
  return 0.0f;
}

// ---------------------------------------------------------------------------------------------- evaluate
EvalResult evaluate(const data::Dataset& dataset, Predictor& predictor, const EvalOptions& o) {
  const auto t_start = Clock::now();
  EvalResult r;
  r.model = predictor.name();
  r.predictor_config = predictor.configJson();
  r.dataset_kind = o.kind_label.empty() ? dataset.kind() : o.kind_label;
  r.dataset_root = o.dataset_root;
  r.despecular = o.despecular != nullptr ? specular::despecularMethodName(o.despecular->method()) : "none";
  r.max_depth = o.max_depth;
  r.max_disp = o.max_disp;
  r.dataset_frames = dataset.size();
  r.all.name = "ALL";
  const std::string whole = o.whole_sequence.empty() ? r.dataset_kind : o.whole_sequence;

  std::vector<std::size_t> selected;
  const std::size_t stride = std::max<std::size_t>(1, o.stride);
  for (std::size_t i = 0; i < dataset.size(); i += stride) {
    if (o.max_frames > 0 && selected.size() >= o.max_frames) break;
    selected.push_back(i);
  }
  if (selected.empty()) throw Error("evaluate: the dataset has no frame to evaluate");
  if (!dataset.streaming()) checkFrames(dataset, selected, o.progress);
  const std::vector<std::size_t> save =
      o.out.empty() ? std::vector<std::size_t>{} : savedIndices(selected.size(), o.save_frames);
  std::map<std::string, std::size_t> seq_index;
  auto last_print = Clock::now();
  const std::size_t n = selected.size();
  for (std::size_t k = 0; k < n; ++k) {
    const std::size_t i = selected[k];
    FrameResult f;
    f.index = i;
    auto t0 = Clock::now();
    data::Sample s;
    try {
      s = dataset.load(i);
    } catch (const Error& e) {
      throw Error(fmt::format("{} frame {} ('{}'): {}", dataset.kind(), i, dataset.name(i), e.what()));
    }
    if (!s.skip.empty()) {
      r.skipped.push_back(SkippedFrame{i, s.name, s.skip});
      continue;
    }
    if (!s.hasGt()) {
      throw Error(fmt::format("{} sample '{}' (frame {}): no ground truth to evaluate against",
                              dataset.kind(), s.name, i));
    }
    const cv::Mat left_shown = s.left;
    if (o.despecular != nullptr && o.despecular->enabled()) {
      s.left = o.despecular->apply(s.left);
      s.right = o.despecular->apply(s.right);
    }
    f.load_s = secondsSince(t0);
    t0 = Clock::now();
    Prediction p;
    try {
      p = predictor.predict(s);
      checkPrediction(p, s);
    } catch (const Error& e) {
      throw Error(fmt::format("{} on '{}' (frame {}): {}", predictor.name(), s.name, i, e.what()));
    }
    f.predict_s = secondsSince(t0);
    f.name = s.name;
    f.sequence = sequenceOf(dataset.kind(), s.name, whole);
    f.metrics = frameMetrics(p.disparity, p.depth, p.occlusion, s, o.max_depth, o.max_disp);
    std::tie(f.gt_pixels, f.no_prediction) = coverage(p, s, o.max_depth);

    auto [it, fresh] = seq_index.emplace(f.sequence, r.sequences.size());
    if (fresh) {
      r.sequences.emplace_back();
      r.sequences.back().name = f.sequence;
    }
    addFrame(r.sequences[it->second], f);
    addFrame(r.all, f);
    if (std::find(save.begin(), save.end(), k) != save.end()) {
      r.saved.push_back(
          saveFrame(o.out / "frames" / fmt::format("{:04d}_{}", i, safeName(s.name)), s, left_shown, p, o));
    }
    r.frames.push_back(std::move(f));

    if (o.progress) {
      const bool last = k + 1 == n;
      if (k == 0 || last || secondsSince(last_print) >= o.progress_interval_s) {
        last_print = Clock::now();
        const double per = secondsSince(t_start) / static_cast<double>(k + 1);
        const FrameResult& fr = r.frames.back();
        std::fprintf(
            stderr, "%s\n",
            fmt::format("frame {}/{}  {}  MAE {:.3f} mm  running MAE {:.3f} RMSE {:.3f} mm  EPE {:.3f} px"
                        "  {:.2f} s/frame  ETA {}",
                        k + 1, n, fr.name, fr.metrics.depth.mae(), r.all.depth.mae(), r.all.depth.rmse(),
                        r.all.disp.epe(), per,
                        data::Progress::formatDuration(per * static_cast<double>(n - k - 1)))
                .c_str());
        std::fflush(stderr);
      }
    }
  }
  if (r.frames.empty()) {
    throw Error(fmt::format("{}: every one of the {} selected frame(s) was left out (first: '{}': {})", whole,
                            n, r.skipped.front().name, r.skipped.front().reason));
  }
  if (r.all.depth.count == 0 && r.all.disp.count == 0) {
    throw Error(
        fmt::format("{}: no pixel of the {} evaluated frame(s) had valid ground truth{} to score {} against",
                    whole, r.frames.size(),
                    o.max_depth > 0 ? fmt::format(" within {} mm", o.max_depth) : std::string(), r.model));
  }
  for (SequenceResult& s : r.sequences) finishMeans(s);
  finishMeans(r.all);
  r.seconds = secondsSince(t_start);
  return r;
}

// ------------------------------------------------------------------------------------------------ outputs
void writeMetricsJson(const fs::path& path, const EvalResult& r) {
  nlohmann::json j;
  j["model"] = r.model;
  j["predictor"] = nlohmann::json::parse(r.predictor_config);
  j["dataset"] = {{"kind", r.dataset_kind},
                  {"root", r.dataset_root},
                  {"frames_in_dataset", r.dataset_frames},
                  {"frames_evaluated", r.frames.size()},
                  {"frames_skipped", r.skipped.size()}};
  j["skipped_frames"] = nlohmann::json::array();
  for (const SkippedFrame& f : r.skipped)
    j["skipped_frames"].push_back({{"index", f.index}, {"name", f.name}, {"reason", f.reason}});
  j["despecular"] = r.despecular;
  j["max_depth_mm"] = r.max_depth;
  j["max_disp_px"] = r.max_disp;
  j["weighting"] =
      "sequences and ALL are pixel-weighted (sums over all frames' pixels); frame_mean = mean over frames";
  j["sequences"] = nlohmann::json::array();
  for (const SequenceResult& s : r.sequences) j["sequences"].push_back(metricsJson(s));
  j["all"] = metricsJson(r.all);
  j["saved_frames"] = nlohmann::json::array();
  for (const SavedFrame& s : r.saved) {
    j["saved_frames"].push_back({{"name", s.name},
                                 {"dir", s.dir.string()},
                                 {"error_scale_mm", s.error_scale_mm},
                                 {"points", s.points}});
  }
  j["seconds"] = r.seconds;
  data::writeFileAtomic(path, j.dump(2) + "\n");
}

void writeMetricsCsv(const fs::path& path, const EvalResult& r) {
  std::string csv =
      "sequence,frames,depth_pixels,mae_mm,rmse_mm,disp_pixels,epe_px,bad3,occ_iou,invalid_predictions,"
      "no_prediction_share,frame_mean_frames,frame_mean_mae_mm,frame_mean_rmse_mm,frame_mean_epe_px\n";
  for (const SequenceResult& s : r.sequences) csv += csvRow(s);
  csv += csvRow(r.all);
  data::writeFileAtomic(path, csv);
}

void writeFramesCsv(const fs::path& path, const EvalResult& r) {
  std::string csv =
      "index,name,sequence,depth_pixels,mae_mm,rmse_mm,disp_pixels,epe_px,bad3,occ_iou,invalid_predictions,"
      "no_prediction_share,load_s,predict_s\n";
  for (const FrameResult& f : r.frames) {
    const FrameMetrics& m = f.metrics;
    const double share =
        f.gt_pixels > 0 ? static_cast<double>(f.no_prediction) / static_cast<double>(f.gt_pixels) : 0.0;
    csv += fmt::format("{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n", f.index, csvQuote(f.name),
                       csvQuote(f.sequence), m.depth.count, num(m.depth.mae()), num(m.depth.rmse()),
                       m.disp.count, num(m.disp.epe()), num(m.disp.badRate()),
                       m.disp.has_occlusion ? num(m.disp.iou()) : std::string(), m.depth.invalid_predictions,
                       num(share), num(f.load_s, 4), num(f.predict_s, 4));
  }
  data::writeFileAtomic(path, csv);
}

void writeEvalOutputs(const fs::path& dir, const EvalResult& r) {
  data::makeDirs(dir);
  writeMetricsJson(dir / "metrics.json", r);
  writeMetricsCsv(dir / "metrics.csv", r);
  writeFramesCsv(dir / "frames.csv", r);
}

// -------------------------------------------------------------------------------------------------- table
std::string sequenceHeader(const std::string& name) {
  std::string out;
  std::size_t start = 0;
  while (true) {
    const std::size_t end = std::min(name.find('/', start), name.size());
    std::string part = name.substr(start, end - start);
    static const std::pair<const char*, const char*> kAbbrev[] = {
        {"keyframe_", "KF"}, {"keyframe", "KF"}, {"dataset_", "d"}};
    for (const auto& [from_c, to] : kAbbrev) {
      const std::string from = from_c;
      if (startsWith(part, from) && part.size() > from.size()) {
        part = to + part.substr(from.size());
        break;
      }
    }
    out += part;
    if (end == name.size()) break;
    out += '/';
    start = end + 1;
  }
  return out;
}

std::string formatTable(const EvalResult& result, const TableOptions& options) {
  return formatTable({TableRow{result.model, result}}, options);
}

std::string formatTable(const std::vector<TableRow>& rows, const TableOptions& o) {
  std::vector<std::string> seqs;
  for (const TableRow& row : rows)
    for (const SequenceResult& s : row.result.sequences)
      if (std::find(seqs.begin(), seqs.end(), s.name) == seqs.end()) seqs.push_back(s.name);
  // Drop the '/'-terminated prefix every sequence shares (only with more than one sequence).
  std::size_t common = 0;
  if (seqs.size() > 1) {
    common = seqs[0].size();
    for (const std::string& s : seqs) {
      std::size_t k = 0;
      while (k < common && k < s.size() && s[k] == seqs[0][k]) ++k;
      common = k;
    }
    const std::size_t slash = seqs[0].rfind('/', common == 0 ? 0 : common - 1);
    common = slash == std::string::npos || common == 0 ? 0 : slash + 1;
    for (const std::string& s : seqs)
      if (s.size() <= common) common = 0;
  }
  std::vector<std::string> heads;
  for (const std::string& s : seqs) heads.push_back(sequenceHeader(s.substr(common)));
  heads.push_back("ALL");

  // Cells: label | MAE seqs..., ALL | RMSE seqs..., ALL | EPE | 3px
  const AllWeighting w = o.weighting;
  auto f = [&](double v) {
    return std::isfinite(v) ? fmt::format("{:.{}f}", v, o.precision) : std::string("nan");
  };
  std::vector<std::vector<std::string>> body;
  for (const TableRow& row : rows) {
    std::vector<std::string> c{row.label};
    auto seqOf = [&](const std::string& name) -> const SequenceResult* {
      for (const SequenceResult& s : row.result.sequences)
        if (s.name == name) return &s;
      return nullptr;
    };
    for (int metric = 0; metric < 2; ++metric) {
      for (const std::string& name : seqs) {
        const SequenceResult* s = seqOf(name);
        c.push_back(s == nullptr          ? "-"
                    : s->depth.count == 0 ? "n/a"
                                          : f(metric == 0 ? tableMae(*s, w) : tableRmse(*s, w)));
      }
      c.push_back(row.result.all.depth.count == 0
                      ? "n/a"
                      : f(metric == 0 ? tableMae(row.result.all, w) : tableRmse(row.result.all, w)));
    }
    // No scored pixel is "n/a", never a perfect 0.
    const bool disp = row.result.all.disp.count > 0;
    c.push_back(disp ? f(tableEpe(row.result.all, w)) : "n/a");
    c.push_back(disp ? f(100.0 * tableBad3(row.result.all, w)) : "n/a");
    body.push_back(std::move(c));
  }
  const std::size_t k = heads.size();  // columns per depth metric
  const std::string weighting =
      w == AllWeighting::Pixel ? "pixel-weighted" : "frame-weighted: the mean over frames";

  if (o.style == TableStyle::Latex) {
    std::string t =
        "\\begin{tabular}{l|" + std::string(k, 'c') + "|" + std::string(k, 'c') + "|c|c}\n\\hline\n";
    t += fmt::format(
        " & \\multicolumn{{{0}}}{{c|}}{{MAE (mm)}} & \\multicolumn{{{0}}}{{c|}}{{RMSE (mm)}} & EPE (px) "
        "& 3px (\\%) \\\\\n",
        k);
    t += "Split";
    for (int rep = 0; rep < 2; ++rep)
      for (const std::string& h : heads) t += " & " + latexEscape(h);
    t += " & ALL & ALL \\\\\n\\hline\n";
    for (const auto& c : body) {
      t += latexEscape(c[0]);
      for (std::size_t i = 1; i < c.size(); ++i) t += " & " + c[i];
      t += " \\\\\n";
    }
    t += "\\hline\n\\end{tabular}\n";
    return t;
  }

  std::vector<std::string> head2{"model"};
  for (int rep = 0; rep < 2; ++rep) head2.insert(head2.end(), heads.begin(), heads.end());
  head2.push_back("ALL");
  head2.push_back("ALL");
  const std::size_t ncol = head2.size();
  std::vector<std::size_t> width(ncol, 0);
  for (std::size_t i = 0; i < ncol; ++i) width[i] = std::max<std::size_t>(head2[i].size(), i == 0 ? 5 : 6);
  for (const auto& c : body)
    for (std::size_t i = 0; i < ncol; ++i) width[i] = std::max(width[i], c[i].size());
  // The group headers must fit over their columns.
  auto groupWidth = [&](std::size_t from, std::size_t count) {
    std::size_t s = 0;
    for (std::size_t i = from; i < from + count; ++i) s += width[i];
    return s + 2 * (count - 1);
  };
  const std::string g_mae = "MAE (mm)", g_rmse = "RMSE (mm)", g_epe = "EPE (px)", g_bad = "3px (%)";
  while (groupWidth(1, k) < g_mae.size()) ++width[k];
  while (groupWidth(1 + k, k) < g_rmse.size()) ++width[2 * k];
  width[2 * k + 1] = std::max(width[2 * k + 1], g_epe.size());
  width[2 * k + 2] = std::max(width[2 * k + 2], g_bad.size());

  if (o.style == TableStyle::Markdown) {
    std::string t = "| model";
    for (std::size_t i = 1; i <= k; ++i) t += " | MAE " + heads[i - 1];
    for (std::size_t i = 1; i <= k; ++i) t += " | RMSE " + heads[i - 1];
    t += " | EPE (px) | 3px (%) |\n|---";
    for (std::size_t i = 1; i < ncol; ++i) t += "|---:";
    t += "|\n";
    for (const auto& c : body) {
      t += "| " + c[0];
      for (std::size_t i = 1; i < c.size(); ++i) t += " | " + c[i];
      t += " |\n";
    }
    return t;
  }

  auto pad = [](const std::string& s, std::size_t n, bool right) {
    const std::string sp(n > s.size() ? n - s.size() : 0, ' ');
    return right ? sp + s : s + sp;
  };
  auto centre = [](const std::string& s, std::size_t n) {
    const std::size_t extra = n > s.size() ? n - s.size() : 0;
    return std::string(extra / 2, ' ') + s + std::string(extra - extra / 2, ' ');
  };
  std::string t = fmt::format(
      "Depth error in mm over GT pixels (ALL {}), disparity EPE in px and 3-px error in %\n", weighting);
  t += pad("", width[0], false) + " | " + centre(g_mae, groupWidth(1, k)) + " | " +
       centre(g_rmse, groupWidth(1 + k, k)) + " | " + centre(g_epe, width[2 * k + 1]) + " | " +
       centre(g_bad, width[2 * k + 2]) + "\n";
  auto line = [&](const std::vector<std::string>& c, const char* group_sep, const char* sep) {
    std::string s = pad(c[0], width[0], false);
    for (std::size_t i = 1; i < ncol; ++i) {
      const bool group_start = i == 1 || i == 1 + k || i == 1 + 2 * k || i == 2 + 2 * k;
      s += (group_start ? group_sep : sep) + pad(c[i], width[i], true);
    }
    return s + "\n";
  };
  t += line(head2, " | ", "  ");
  std::vector<std::string> dashes;
  for (std::size_t i = 0; i < ncol; ++i) dashes.emplace_back(width[i], '-');
  t += line(dashes, "-+-", "--");
  for (const auto& c : body) t += line(c, " | ", "  ");
  return t;
}

}  // namespace endodepth::eval
