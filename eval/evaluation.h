// Evaluation of a stereo depth method on a dataset with ground truth (docs/design.md, "Evaluation"; the paper's
// Table 1): depth MAE / RMSE in mm per sequence and over ALL, disparity EPE and 3-px error, occlusion IoU, written as
// metrics.json, metrics.csv and frames.csv, with error maps and point clouds for a few frames. `endodepth eval`
// (cli/cmd_eval.cpp) wraps it; `endodepth ablation` prints several results as the rows of one table.
//
//   auto model = nets::loadSttrModel("w.safetensors");
//   SttrPredictor sttr(std::move(model));                 // or SgbmPredictor sgbm(SgbmParams{});
//   EvalOptions o;  o.max_depth = defaultMaxDepth("scared");  o.out = "runs/eval";
//   EvalResult r = evaluate(*data::openDataset(root, "scared"), sttr, o);
//   writeEvalOutputs("runs/eval", r);                     // metrics.json, metrics.csv, frames.csv
//   fmt::print("{}", formatTable({{"STTR", r}, {"STTR+L_OP", r_op}}));
//
// Merging: every figure of a sequence and of ALL is pixel-weighted (the sums and counts of all its frames' pixels,
// loss/metrics.h). The frame-weighted variant (the mean over frames of each frame's MAE / RMSE / EPE / 3-px error,
// frames without an evaluated pixel left out) is kept alongside (SequenceResult::frame_mean) and is what a table
// shows with TableOptions::weighting = Frame. docs/evaluation.md has the rules (sequences, SGBM, invalid pixels).
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "data/datasets.h"
#include "eval/predict.h"
#include "loss/metrics.h"
#include "nets/sttr.h"
#include "specular/stage.h"

namespace endodepth::eval {

// One frame's prediction: CV_32FC1 maps of the image size.
struct Prediction {
  cv::Mat disparity;  // px
  cv::Mat depth;      // mm; <= 0 = no depth (scored against GT as 0), NaN = left out (counted as invalid)
  cv::Mat occlusion;  // probability, > 0.5 = occluded; empty when the method predicts none (SGBM: no IoU)
  cv::Mat
      predicted;  // CV_8UC1, 255 where the method produced a value itself (before any fill); empty = wherever
                  // depth is finite and > 0
};

// A stereo method under evaluation.
class Predictor {
 public:
  virtual ~Predictor() = default;
  // The default row label of the table ("sttr-light", "sgbm").
  virtual std::string name() const = 0;
  // The method's parameters as a JSON object (metrics.json "predictor"); "{}" when none.
  virtual std::string configJson() const { return "{}"; }
  // Predicts one rectified frame (views CV_8UC3 RGB, already despecularised). A method may read the sample's GT
  // only to size a search range (SGBM's automatic numDisparities); errors are endodepth::Error.
  virtual Prediction predict(const data::Sample& sample) = 0;
};

// STTR-light in the official eval() mode (predictSttr): disparity after the context adjustment layer, occlusion,
// depth fx * B / (d + doffs) (0 where d + doffs <= 0.01 px).
class SttrPredictor final : public Predictor {
 public:
  // `scale`: the input scale of predictSttr (1 = the frame as it is). `fill_occluded`: fillOccluded (the
  // pixels it fills count as no prediction of the model's own, as SGBM's invalid pixels do).
  // `memory`: the chunking of predictSttr (nets::SttrInferOptions; the same values at any budget).
  explicit SttrPredictor(std::shared_ptr<nets::SttrLight> model, std::string name = "sttr-light",
                         double scale = 1.0, bool fill_occluded = false, nets::SttrInferOptions memory = {});
  std::string name() const override { return name_; }
  std::string configJson() const override;
  Prediction predict(const data::Sample& sample) override;

 private:
  std::shared_ptr<nets::SttrLight> model_;
  std::string name_;
  double scale_ = 1.0;
  bool fill_occluded_ = false;
  nets::SttrInferOptions memory_;
};

// OpenCV's StereoSGBM, the classical baseline. 0 = derived from the frame (documented in docs/evaluation.md).
enum class SgbmInvalid {
  Fill,  // invalid pixels take the nearest valid disparity to their left in the row (right at the left border)
  Skip,  // invalid pixels are NaN: left out of every metric and counted as invalid predictions
};
struct SgbmParams {
  int num_disparities =
      0;               // multiple of 16; 0 = per frame: 1.1 x the frame's max GT disparity, rounded up to 16
  int block_size = 0;  // odd, 1..11; 0 = from the image width (sgbmBlockSize)
  int p1 = 0, p2 = 0;  // 0 = 8 * 3 * bs^2 and 32 * 3 * bs^2 (3 channels)
  int min_disparity = 0;
  int uniqueness = 10;       // uniquenessRatio, %
  int speckle_window = 100;  // speckleWindowSize (0 = no speckle filter)
  int speckle_range = 2;     // speckleRange (x16 inside OpenCV)
  int disp12_max_diff = 1;   // left-right check, px (< 0 = off)
  int pre_filter_cap = 63;
  std::string mode = "sgbm";  // sgbm | hh | 3way | hh4 (cv::StereoSGBM::MODE_*)
  SgbmInvalid invalid = SgbmInvalid::Fill;

  // Throws endodepth::Error naming the --sgbm-* flag that is out of range.
  void validate() const;
};
SgbmInvalid parseSgbmInvalid(const std::string& name);  // "fill" | "skip"; throws naming --sgbm-invalid
std::string sgbmInvalidName(SgbmInvalid v);
// Default block size for an image width: odd(width / 160) clamped to [3, 11] (192 px: 3, 640: 5, 1280: 9).
int sgbmBlockSize(int width);
// numDisparities for a frame: p.num_disparities when set, else ceil(1.1 * max GT disparity - min_disparity) rounded
// up to a multiple of 16, at least 16, at most the largest multiple of 16 below the width.
int sgbmNumDisparities(const SgbmParams& p, const data::Sample& sample);

class SgbmPredictor final : public Predictor {
 public:
  explicit SgbmPredictor(SgbmParams params = {});
  std::string name() const override { return "sgbm"; }
  std::string configJson() const override;
  Prediction predict(const data::Sample& sample) override;
  const SgbmParams& params() const { return params_; }

 private:
  SgbmParams params_;
};

// The sequence a sample belongs to. scared: the name up to and including its first "keyframe*" component, else the
// whole name (each keyframe folder is one sample); any other kind: the name's folder part (everything before the
// last '/', e.g. Hamlyn "rectified01"), or `whole` when the name has no '/' (a folder dataset is one sequence).
std::string sequenceOf(const std::string& kind, const std::string& sample_name, const std::string& whole);
// docs/design.md, "Evaluation": 150 mm for scared and scared-sequence, 300 mm for hamlyn, 0 (none) otherwise.
float defaultMaxDepth(const std::string& kind);

struct EvalOptions {
  float max_depth = 0.0f;      // mm; GT beyond it is not evaluated (0 = no cap)
  float max_disp = 0.0f;       // px; GT disparity at or beyond it is left out of EPE / 3-px (0 = no cap)
  std::string kind_label;      // the dataset kind for the outputs ("synthetic"); empty = dataset.kind()
  std::string whole_sequence;  // the sequence of samples whose names carry none; empty = kind_label
  std::string dataset_root;    // for metrics.json only
  const specular::Despecularizer* despecular =
      nullptr;                  // applied to both views before predicting (nullptr = none)
  std::filesystem::path out;    // where frames/ goes; empty = no per-frame files
  int save_frames = 3;          // frames (evenly spread) with maps, error maps and PLYs under out/frames/
  float error_scale_mm = 0.0f;  // colour scale of the error PNGs; 0 = each frame's 98th percentile of |error|
  std::size_t stride = 1;       // evaluate frames 0, stride, 2 * stride, ...
  std::size_t max_frames = 0;   // at most this many (0 = all)
  bool progress = true;         // "frame k/n ... ETA" lines on stderr
  double progress_interval_s = 2.0;
};

// Sums of some frames (pixel-weighted merge) and the frame-weighted means.
struct SequenceResult {
  std::string name;
  int frames = 0;
  DepthMetrics depth;
  DisparityMetrics disp;
  std::int64_t gt_pixels = 0;      // GT pixels the depth metrics cover (valid, <= max_depth)
  std::int64_t no_prediction = 0;  // ... of them without a prediction of the method's own
  struct FrameMean {
    int frames = 0;  // frames with at least one evaluated depth pixel
    double mae = 0, rmse = 0, epe = 0, bad3 = 0;
  } frame_mean;  // means over frames (sums while accumulating; see finish())

  double noPredictionShare() const {
    return gt_pixels > 0 ? static_cast<double>(no_prediction) / static_cast<double>(gt_pixels) : 0.0;
  }
};

struct FrameResult {
  std::size_t index = 0;  // in the dataset
  std::string name, sequence;
  FrameMetrics metrics;
  std::int64_t gt_pixels = 0, no_prediction = 0;
  double load_s = 0, predict_s = 0;
};

struct SavedFrame {
  std::string name;
  std::filesystem::path dir;
  float error_scale_mm = 0;
  std::size_t points = 0;  // vertices of points.ply
};

// A selected frame left out of the evaluation (data::Sample::skip: too little GT, or none).
struct SkippedFrame {
  std::size_t index = 0;  // in the dataset
  std::string name, reason;
};

struct EvalResult {
  std::string model;             // Predictor::name()
  std::string predictor_config;  // Predictor::configJson()
  std::string dataset_kind, dataset_root, despecular = "none";
  float max_depth = 0, max_disp = 0;
  std::size_t dataset_frames = 0;  // frames in the dataset (before stride / max_frames)
  std::vector<FrameResult> frames;
  std::vector<SkippedFrame> skipped;      // selected but left out, in dataset order
  std::vector<SequenceResult> sequences;  // in order of first appearance
  SequenceResult all;                     // every frame, name "ALL"
  std::vector<SavedFrame> saved;
  double seconds = 0;
};

// Runs the predictor on every selected frame. A frame the dataset marks Sample::skip is left out and listed in
// EvalResult::skipped. Throws endodepth::Error naming the sample when it has no GT or the prediction fails, and
// when no frame is selected. Every selected frame is loaded and checked before the first prediction, except
// for a streaming dataset (a video), whose frames are checked as they come.
EvalResult evaluate(const data::Dataset& dataset, Predictor& predictor, const EvalOptions& options);

// Outputs (atomic writes). metrics.json: everything; metrics.csv: one row per sequence then ALL; frames.csv: one row
// per frame. Columns are listed in docs/evaluation.md.
void writeMetricsJson(const std::filesystem::path& path, const EvalResult& r);
void writeMetricsCsv(const std::filesystem::path& path, const EvalResult& r);
void writeFramesCsv(const std::filesystem::path& path, const EvalResult& r);
void writeEvalOutputs(const std::filesystem::path& dir, const EvalResult& r);  // the three above into dir

// The paper's Table 1 layout: one row per model / variant; columns MAE per sequence ..., ALL, RMSE per sequence
// ..., ALL, EPE (ALL), 3-px error in % (ALL). Sequences are the union over the rows in order of first appearance;
// a row without a sequence shows "-". Header names drop the prefix all sequences share and abbreviate
// "keyframe_N" to "KFN" and "dataset_N" to "dN".
enum class AllWeighting { Pixel, Frame };
enum class TableStyle { Text, Markdown, Latex };
struct TableOptions {
  AllWeighting weighting = AllWeighting::Pixel;
  TableStyle style = TableStyle::Text;
  int precision = 2;
};
struct TableRow {
  std::string label;
  EvalResult result;
};
std::string formatTable(const std::vector<TableRow>& rows, const TableOptions& options = {});
std::string formatTable(const EvalResult& result,
                        const TableOptions& options = {});  // one row, label = model
// A table's column header for a sequence name (the abbreviation rule above, without the common prefix).
std::string sequenceHeader(const std::string& name);

}  // namespace endodepth::eval
