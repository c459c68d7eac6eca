// Evaluation (eval/evaluation.h) and `endodepth eval` on a tiny synthetic set written by `endodepth synth`: exact
// metrics of an oracle and of a constant disparity offset against a host double reference, pixel-weighted merging
// of sequences of different sizes, the sequence rule and the table, SGBM and STTR-light through the real command
// (files, and SGBM far better than a zero-disparity guess), and errors that name the flag or file.
#include <fmt/format.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "data/datasets.h"
#include "data/io_depth.h"
#include "eval/evaluation.h"
#include "eval/predict.h"
#include "runtime/error.h"
#include "tests/support/cli_run.h"

#ifndef ENDODEPTH_BINARY
#define ENDODEPTH_BINARY "endodepth"
#endif

namespace fs = std::filesystem;

namespace endodepth::eval {
namespace {

using RunResult = testing::CliResult;

std::string slurp(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>()};
}

// stdout and stderr apart.
RunResult runCli(const std::string& args, const fs::path& /*dir*/) {
  return testing::runCli(ENDODEPTH_BINARY, args, "", true);
}

std::size_t countLines(const std::string& s) {
  return static_cast<std::size_t>(std::count(s.begin(), s.end(), '\n'));
}

// The GT itself (delta 0: disparity, depth and occlusion copied) or GT disparity + delta px with its depth.
class OffsetPredictor final : public Predictor {
 public:
  explicit OffsetPredictor(float delta) : delta_(delta) {}
  std::string name() const override { return delta_ == 0.0f ? "oracle" : "offset"; }
  Prediction predict(const data::Sample& s) override {
    Prediction p;
    if (delta_ == 0.0f) {
      p.disparity = s.disparity_px.clone();
      p.depth = s.depth_mm.clone();
    } else {
      p.disparity = s.disparity_px + delta_;
      p.depth = depthFromDisparity(p.disparity, s.camera);
    }
    if (!s.occlusion.empty()) s.occlusion.convertTo(p.occlusion, CV_32F, 1.0 / 255.0);
    return p;
  }

 private:
  float delta_;
};

// Host reference in double of the offset predictor's metrics over a set of samples (pixel-weighted).
struct Reference {
  double sum_abs = 0, sum_sq = 0, disp_abs = 0;
  std::int64_t count = 0, disp_count = 0, disp_bad = 0;
  double mae() const { return sum_abs / static_cast<double>(count); }
  double rmse() const { return std::sqrt(sum_sq / static_cast<double>(count)); }
};
void addReference(Reference& r, const data::Sample& s, double delta, double max_depth = 0.0) {
  const double fb = s.camera.fx * s.camera.baseline_mm;
  for (int y = 0; y < s.depth_mm.rows; ++y) {
    for (int x = 0; x < s.depth_mm.cols; ++x) {
      const double z = s.depth_mm.at<float>(y, x), d = s.disparity_px.at<float>(y, x);
      if (z > 0 && (max_depth <= 0 || z <= max_depth)) {
        const double e = fb / (d + delta + s.camera.doffs) - z;
        r.sum_abs += std::fabs(e);
        r.sum_sq += e * e;
        ++r.count;
      }
      const bool occ = !s.occlusion.empty() && s.occlusion.at<std::uint8_t>(y, x) != 0;
      if (d > 0 && !occ) {
        ++r.disp_count;
        r.disp_abs += std::fabs(delta);
        if (std::fabs(delta) > 3.0) ++r.disp_bad;
      }
    }
  }
}

// Renames the samples of a dataset ("<seq>/<stem>") and crops some of them, so that sequences differ in size.
class SequencedDataset final : public data::Dataset {
 public:
  SequencedDataset(const data::Dataset& base, std::vector<std::string> seqs, std::vector<bool> crop)
      : base_(base), seqs_(std::move(seqs)), crop_(std::move(crop)) {}
  std::string kind() const override { return "folder"; }
  std::size_t size() const override { return seqs_.size(); }
  std::string name(std::size_t i) const override { return seqs_[i] + "/" + base_.name(i); }
  data::Sample load(std::size_t i) const override {
    data::Sample s = base_.load(i);
    s.name = name(i);
    if (crop_[i]) {  // the top-left 160 x 96
      const cv::Rect r(0, 0, 160, 96);
      for (cv::Mat* m : {&s.left, &s.right, &s.depth_mm, &s.disparity_px, &s.valid, &s.occlusion})
        if (!m->empty()) *m = (*m)(r).clone();
      s.camera.width = r.width;
      s.camera.height = r.height;
    }
    return s;
  }

 private:
  const data::Dataset& base_;
  std::vector<std::string> seqs_;
  std::vector<bool> crop_;
};

class Eval : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new fs::path(fs::temp_directory_path() / ("endodepth_eval_" + std::to_string(::getpid())));
    fs::create_directories(*dir_);
    const RunResult r = runCli("synth --out " + (*dir_ / "synth").string() +
                                   " --kind endo --size 192x128 --count 3 --seed 4 --quiet",
                               *dir_);
    ASSERT_EQ(r.status, 0) << r.err;
  }
  static void TearDownTestSuite() {
    std::error_code ec;
    fs::remove_all(*dir_, ec);
    delete dir_;
  }
  static fs::path synth() { return *dir_ / "synth"; }
  static std::string d() { return dir_->string() + "/"; }
  static EvalOptions quiet() {
    EvalOptions o;
    o.progress = false;
    return o;
  }
  static fs::path* dir_;
};
fs::path* Eval::dir_ = nullptr;

TEST_F(Eval, OracleIsExactlyZeroAndAnOffsetMatchesTheHostReference) {
  const auto ds = data::openDataset(synth(), "folder");
  ASSERT_EQ(ds->size(), 3u);
  OffsetPredictor oracle(0.0f);
  const EvalResult o = evaluate(*ds, oracle, quiet());
  EXPECT_EQ(o.frames.size(), 3u);
  EXPECT_GT(o.all.depth.count, 3 * 192 * 128 / 2);
  EXPECT_EQ(o.all.depth.mae(), 0.0);
  EXPECT_EQ(o.all.depth.rmse(), 0.0);
  EXPECT_EQ(o.all.disp.epe(), 0.0);
  EXPECT_EQ(o.all.disp.badRate(), 0.0);
  ASSERT_TRUE(o.all.disp.has_occlusion);
  EXPECT_EQ(o.all.disp.iou(), 1.0);
  EXPECT_EQ(o.all.no_prediction, 0);

  for (const double delta : {0.5, 4.0}) {
    for (const float cap : {0.0f, 90.0f}) {
      OffsetPredictor off(static_cast<float>(delta));
      EvalOptions opt = quiet();
      opt.max_depth = cap;
      const EvalResult r = evaluate(*ds, off, opt);
      Reference ref;
      for (std::size_t i = 0; i < ds->size(); ++i) addReference(ref, ds->load(i), delta, cap);
      ASSERT_GT(ref.count, 0);
      EXPECT_EQ(r.all.depth.count, ref.count) << "delta " << delta << " cap " << cap;
      EXPECT_EQ(r.all.gt_pixels, ref.count);
      EXPECT_GT(ref.mae(), 0.1);
      EXPECT_NEAR(r.all.depth.mae(), ref.mae(), 2e-5 * ref.mae()) << "delta " << delta << " cap " << cap;
      EXPECT_NEAR(r.all.depth.rmse(), ref.rmse(), 2e-5 * ref.rmse());
      EXPECT_EQ(r.all.disp.count, ref.disp_count);
      EXPECT_NEAR(r.all.disp.epe(), delta, 1e-5);
      EXPECT_EQ(r.all.disp.bad_pixels, ref.disp_bad);  // 0 at 0.5 px, every pixel at 4 px
    }
  }
}

TEST_F(Eval, SequencesAndAllArePixelWeighted) {
  const auto base = data::openDataset(synth(), "folder");
  // seqA: frames 0 and 1 at 192 x 128; seqB: frame 2 cropped to 160 x 96.
  const SequencedDataset ds(*base, {"seqA", "seqA", "seqB"}, {false, false, true});
  OffsetPredictor off(1.5f);
  const EvalResult r = evaluate(ds, off, quiet());
  ASSERT_EQ(r.sequences.size(), 2u);
  EXPECT_EQ(r.sequences[0].name, "seqA");
  EXPECT_EQ(r.sequences[1].name, "seqB");
  EXPECT_EQ(r.sequences[0].frames, 2);
  EXPECT_EQ(r.sequences[1].frames, 1);
  EXPECT_EQ(r.frames[2].sequence, "seqB");
  Reference a, b, all;
  std::vector<Reference> per_frame(3);
  for (std::size_t i = 0; i < 3; ++i) {
    const data::Sample s = ds.load(i);
    addReference(i < 2 ? a : b, s, 1.5);
    addReference(all, s, 1.5);
    addReference(per_frame[i], s, 1.5);
  }
  EXPECT_EQ(r.sequences[0].depth.count, a.count);
  EXPECT_EQ(r.sequences[1].depth.count, b.count);
  EXPECT_EQ(r.all.depth.count, a.count + b.count);
  EXPECT_NEAR(r.sequences[0].depth.mae(), a.mae(), 2e-5 * a.mae());
  EXPECT_NEAR(r.sequences[1].depth.mae(), b.mae(), 2e-5 * b.mae());
  EXPECT_NEAR(r.all.depth.mae(), all.mae(), 2e-5 * all.mae());
  EXPECT_NEAR(r.all.depth.rmse(), all.rmse(), 2e-5 * all.rmse());
  // Pixel weighting differs measurably from the mean of the sequences and from the mean over frames.
  const double seq_mean = 0.5 * (a.mae() + b.mae());
  const double frame_mean = (per_frame[0].mae() + per_frame[1].mae() + per_frame[2].mae()) / 3.0;
  ASSERT_GT(std::fabs(all.mae() - seq_mean), 1e-3 * all.mae());
  ASSERT_GT(std::fabs(all.mae() - frame_mean), 1e-3 * all.mae());
  EXPECT_EQ(r.all.frame_mean.frames, 3);
  EXPECT_NEAR(r.all.frame_mean.mae, frame_mean, 2e-5 * frame_mean);
  EXPECT_NEAR(r.sequences[0].frame_mean.mae, 0.5 * (per_frame[0].mae() + per_frame[1].mae()), 2e-5 * a.mae());

  // The table shows the pixel-weighted figures (or, asked, the frame means).
  const std::string t = formatTable(r);
  EXPECT_NE(t.find(fmt::format("{:.2f}", all.mae())), std::string::npos) << t;
  EXPECT_NE(t.find("seqA"), std::string::npos) << t;
  TableOptions fo;
  fo.weighting = AllWeighting::Frame;
  EXPECT_NE(formatTable(r, fo).find(fmt::format("{:.2f}", frame_mean)), std::string::npos);
}

TEST(EvalRules, SequencesMaxDepthAndHeaders) {
  EXPECT_EQ(sequenceOf("scared", "dataset_8/keyframe_1", "x"), "dataset_8/keyframe_1");
  EXPECT_EQ(sequenceOf("scared", "dataset_8/keyframe_2/data/000123", "x"), "dataset_8/keyframe_2");
  EXPECT_EQ(sequenceOf("scared", "keyframe_3", "x"), "keyframe_3");
  EXPECT_EQ(sequenceOf("scared", "my_pair", "x"), "my_pair");
  EXPECT_EQ(sequenceOf("hamlyn", "rectified01/0000000123", "x"), "rectified01");
  EXPECT_EQ(sequenceOf("folder", "000001", "synth"), "synth");
  EXPECT_EQ(sequenceOf("folder", "a/b/000001", "synth"), "a/b");
  EXPECT_EQ(defaultMaxDepth("scared"), 150.0f);
  EXPECT_EQ(defaultMaxDepth("hamlyn"), 300.0f);
  EXPECT_EQ(defaultMaxDepth("folder"), 0.0f);
  EXPECT_EQ(sequenceHeader("keyframe_1"), "KF1");
  EXPECT_EQ(sequenceHeader("dataset_8/keyframe_2"), "d8/KF2");
  EXPECT_EQ(sequenceHeader("rectified01"), "rectified01");
}

TEST(EvalTable, ComparisonRowsInTheTable1Layout) {
  auto seq = [](const std::string& name, double mae, double rmse, std::int64_t n) {
    SequenceResult s;
    s.name = name;
    s.frames = 1;
    s.depth.count = n;
    s.depth.sum_abs = mae * static_cast<double>(n);
    s.depth.sum_sq = rmse * rmse * static_cast<double>(n);
    s.disp.count = n;
    s.disp.sum_abs = 0.25 * static_cast<double>(n);
    s.disp.bad_pixels = n / 10;
    return s;
  };
  EvalResult a, b;
  a.model = "sttr";
  a.sequences = {seq("dataset_8/keyframe_1", 57.05, 57.46, 100),
                 seq("dataset_8/keyframe_2", 76.34, 76.79, 300)};
  a.all = seq("ALL", (57.05 * 100 + 76.34 * 300) / 400, 70, 400);
  b.model = "op";
  b.sequences = {seq("dataset_8/keyframe_1", 18.72, 26.35, 100)};
  b.all = seq("ALL", 18.72, 26.35, 100);
  const std::string t = formatTable({{"STTR", a}, {"STTR+L_OP", b}});
  // Header: groups, common prefix dropped, KF abbreviations, ALL per group.
  EXPECT_NE(t.find("MAE (mm)"), std::string::npos) << t;
  EXPECT_NE(t.find("RMSE (mm)"), std::string::npos) << t;
  EXPECT_NE(t.find("EPE (px)"), std::string::npos) << t;
  EXPECT_NE(t.find("3px (%)"), std::string::npos) << t;
  EXPECT_NE(t.find("KF1"), std::string::npos) << t;
  EXPECT_EQ(t.find("dataset_8"), std::string::npos) << t;
  std::istringstream lines(t);
  std::string line, sttr_line, op_line;
  while (std::getline(lines, line)) {
    if (line.rfind("STTR+L_OP", 0) == 0) {
      op_line = line;
    } else if (line.rfind("STTR ", 0) == 0) {
      sttr_line = line;
    }
  }
  ASSERT_FALSE(sttr_line.empty()) << t;
  ASSERT_FALSE(op_line.empty()) << t;
  // Row order: MAE KF1 KF2 ALL | RMSE KF1 KF2 ALL | EPE | 3px.
  auto pos = [](const std::string& l, const std::string& v) { return l.find(v); };
  EXPECT_LT(pos(sttr_line, "57.05"), pos(sttr_line, "76.34"));
  EXPECT_LT(pos(sttr_line, "76.34"), pos(sttr_line, "71.52"));  // (57.05 + 3 * 76.34) / 4
  EXPECT_LT(pos(sttr_line, "71.52"), pos(sttr_line, "57.46"));
  EXPECT_NE(pos(sttr_line, "0.25"), std::string::npos);
  EXPECT_NE(pos(sttr_line, "10.00"), std::string::npos);
  EXPECT_NE(pos(op_line, " - "), std::string::npos) << "missing KF2 shows '-': " << op_line;
  TableOptions md;
  md.style = TableStyle::Markdown;
  EXPECT_NE(formatTable({{"STTR", a}}, md).find("| STTR | 57.05 |"), std::string::npos);
  TableOptions tex;
  tex.style = TableStyle::Latex;
  EXPECT_NE(formatTable({{"STTR+L_OP", b}}, tex).find("STTR+L\\_OP & 18.72"), std::string::npos);
}

// The occlusion fill: each occluded pixel takes the nearest kept disparity to its left, a leading run the first
// kept value to its right, a row with nothing kept 0; depth follows the filled disparity; the mask says what was
// kept.
TEST(EvalFill, OccludedPixelsTakeTheBackgroundToTheirLeft) {
  SttrPrediction p;
  p.disparity = (cv::Mat_<float>(3, 6) << 9, 9, 20, 30, 30, 30,  //
                 1, 10, 11, 40, 40, 12,                          //
                 5, 5, 5, 5, 5, 5);
  p.occlusion = (cv::Mat_<float>(3, 6) << 0.9f, 0.6f, 0.1f, 0.9f, 0.2f, 0.0f,  //
                 0.0f, 0.1f, 0.0f, 0.8f, 0.7f, 0.0f,                           //
                 1.0f, 1.0f, 1.0f, 1.0f, 1.0f, 1.0f);
  data::Camera cam;
  cam.fx = cam.fy = 100;
  cam.baseline_mm = 5;
  const cv::Mat kept = fillOccluded(p, cam);
  const cv::Mat want = (cv::Mat_<float>(3, 6) << 20, 20, 20, 20, 30, 30,  //
                        1, 10, 11, 11, 11, 12,                            //
                        0, 0, 0, 0, 0, 0);
  EXPECT_EQ(cv::norm(p.disparity, want, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::countNonZero(kept), 3 + 4 + 0);
  EXPECT_EQ(kept.at<std::uint8_t>(0, 2), 255);
  EXPECT_EQ(kept.at<std::uint8_t>(0, 0), 0);
  EXPECT_FLOAT_EQ(p.depth.at<float>(0, 0), 500.0f / 20.0f);
  EXPECT_FLOAT_EQ(p.depth.at<float>(1, 3), 500.0f / 11.0f);
  EXPECT_EQ(p.depth.at<float>(2, 0), 0.0f) << "no disparity, no depth";
}

TEST(EvalSgbm, ParametersFollowTheImageAndFlagsAreChecked) {
  EXPECT_EQ(sgbmBlockSize(192), 3);
  EXPECT_EQ(sgbmBlockSize(640), 5);
  EXPECT_EQ(sgbmBlockSize(1280), 9);
  data::Sample s;
  s.left = cv::Mat(64, 320, CV_8UC3, cv::Scalar(0));
  s.disparity_px = cv::Mat(64, 320, CV_32FC1, cv::Scalar(0));
  s.disparity_px.at<float>(3, 3) = 40.0f;  // 1.1 x 40 = 44 -> 48
  EXPECT_EQ(sgbmNumDisparities(SgbmParams{}, s), 48);
  SgbmParams p;
  p.num_disparities = 64;
  EXPECT_EQ(sgbmNumDisparities(p, s), 64);
  auto message = [](SgbmParams q) {
    try {
      q.validate();
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  SgbmParams bad;
  bad.num_disparities = 20;
  EXPECT_NE(message(bad).find("--sgbm-num-disp"), std::string::npos);
  bad = {};
  bad.block_size = 4;
  EXPECT_NE(message(bad).find("--sgbm-block"), std::string::npos);
  bad = {};
  bad.mode = "fast";
  EXPECT_NE(message(bad).find("--sgbm-mode"), std::string::npos);
  EXPECT_THROW(parseSgbmInvalid("zero"), Error);
}

TEST_F(Eval, SgbmThroughTheCommandWritesEverythingAndBeatsAZeroGuess) {
  const std::string out = d() + "sgbm";
  const RunResult r = runCli(
      "eval --dataset synthetic --data " + synth().string() + " --model sgbm --save-frames 2 --out " + out,
      *dir_);
  ASSERT_EQ(r.status, 0) << r.out << r.err;
  EXPECT_NE(r.err.find("frame 3/3"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("ETA"), std::string::npos) << r.err;
  EXPECT_NE(r.out.find("MAE (mm)"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("sgbm"), std::string::npos) << r.out;

  const nlohmann::json j = nlohmann::json::parse(slurp(fs::path(out) / "metrics.json"));
  EXPECT_EQ(j["model"], "sgbm");
  EXPECT_EQ(j["dataset"]["kind"], "synthetic");
  EXPECT_EQ(j["dataset"]["frames_evaluated"], 3);
  EXPECT_EQ(j["predictor"]["invalid"], "fill");
  ASSERT_EQ(j["sequences"].size(), 1u);
  EXPECT_EQ(j["sequences"][0]["name"], "synth");
  const double epe = j["all"]["disparity"]["epe_px"];
  const double share = j["all"]["no_prediction_share"];
  EXPECT_GT(share, 0.0);  // at least the left border band SGBM cannot match
  EXPECT_LT(share, 0.5);
  EXPECT_TRUE(j["all"]["occlusion_iou"].is_null());  // SGBM predicts no occlusion

  // A zero-disparity guess: EPE = mean GT disparity over the non-occluded GT pixels.
  const auto ds = data::openDataset(synth(), "folder");
  double sum = 0;
  std::int64_t n = 0;
  for (std::size_t i = 0; i < ds->size(); ++i) {
    const data::Sample s = ds->load(i);
    for (int y = 0; y < s.left.rows; ++y)
      for (int x = 0; x < s.left.cols; ++x) {
        const float g = s.disparity_px.at<float>(y, x);
        if (g > 0 && s.occlusion.at<std::uint8_t>(y, x) == 0) {
          sum += g;
          ++n;
        }
      }
  }
  const double zero_epe = sum / static_cast<double>(n);
  EXPECT_EQ(j["all"]["disparity"]["pixels"], n);
  EXPECT_LT(epe, 0.2 * zero_epe) << "SGBM EPE " << epe << " px vs zero guess " << zero_epe << " px";

  const std::string csv = slurp(fs::path(out) / "metrics.csv");
  EXPECT_EQ(countLines(csv), 3u) << csv;  // header, synth, ALL
  EXPECT_EQ(csv.rfind("sequence,frames,depth_pixels,mae_mm,rmse_mm", 0), 0u) << csv;
  EXPECT_NE(csv.find("\nALL,3,"), std::string::npos) << csv;
  const std::string frames = slurp(fs::path(out) / "frames.csv");
  EXPECT_EQ(countLines(frames), 4u) << frames;
  EXPECT_NE(frames.find("\n2,000002,synth,"), std::string::npos) << frames;

  ASSERT_EQ(j["saved_frames"].size(), 2u);
  for (const auto& sf : j["saved_frames"]) {
    const fs::path dir = sf["dir"].get<std::string>();
    for (const char* f : {"left.png", "disparity.pfm", "depth.exr", "depth_color.png", "gt_depth_color.png",
                          "error_mm.exr", "error_color.png", "points.ply", "gt_points.ply", "depth_scale.png",
                          "gt_depth_scale.png", "points_view.png", "gt_points_view.png"})
      EXPECT_TRUE(fs::is_regular_file(dir / f)) << dir / f;
    const std::string ply = slurp(dir / "points.ply");
    const std::size_t points = sf["points"];
    EXPECT_GT(points, 192u * 128u / 2);
    EXPECT_NE(ply.find(fmt::format("element vertex {}\n", points)), std::string::npos);
    const cv::Mat err = data::readExr(dir / "error_mm.exr");
    EXPECT_EQ(err.cols, 192);
    EXPECT_GT(cv::countNonZero(err == err), 192 * 128 / 2);  // finite (not NaN) at the GT pixels
  }
  EXPECT_TRUE(fs::is_directory(fs::path(out) / "frames" / "0002_000002"));

  // Specularity removal before matching: recorded, and it changes what SGBM sees.
  const std::string out2 = d() + "sgbm_despec";
  const RunResult r2 =
      runCli("eval --dataset synthetic --data " + synth().string() +
                 " --model sgbm --despecular classical --save-frames 0 --quiet --out " + out2,
             *dir_);
  ASSERT_EQ(r2.status, 0) << r2.out << r2.err;
  const nlohmann::json j2 = nlohmann::json::parse(slurp(fs::path(out2) / "metrics.json"));
  EXPECT_EQ(j2["despecular"], "classical");
  EXPECT_NE(j2["all"]["disparity"]["epe_px"].get<double>(), epe);
  EXPECT_FALSE(fs::exists(fs::path(out2) / "frames"));
}

TEST_F(Eval, SttrLightRunsEndToEnd) {
  RunResult r = runCli("init-weights --model sttr-light --seed 3 --out " + d() + "w.safetensors", *dir_);
  ASSERT_EQ(r.status, 0) << r.err;
  const std::string out = d() + "sttr";
  r = runCli("eval --dataset synthetic --data " + synth().string() + " --weights " + d() +
                 "w.safetensors --max-frames 1 --save-frames 1 --label STTR --out " + out,
             *dir_);
  ASSERT_EQ(r.status, 0) << r.out << r.err;
  EXPECT_NE(r.out.find("STTR "), std::string::npos) << r.out;
  const nlohmann::json j = nlohmann::json::parse(slurp(fs::path(out) / "metrics.json"));
  EXPECT_EQ(j["model"], "sttr-light");
  EXPECT_EQ(j["dataset"]["frames_evaluated"], 1);
  EXPECT_GT(j["all"]["depth"]["pixels"].get<std::int64_t>(), 0);
  EXPECT_TRUE(std::isfinite(j["all"]["depth"]["mae_mm"].get<double>()));
  EXPECT_FALSE(j["all"]["occlusion_iou"].is_null());  // STTR predicts occlusion, synth has its GT
  ASSERT_EQ(j["saved_frames"].size(), 1u);
  EXPECT_TRUE(
      fs::is_regular_file(fs::path(j["saved_frames"][0]["dir"].get<std::string>()) / "occlusion.pfm"));
}

TEST_F(Eval, BadInputNamesTheFlagOrFile) {
  const std::string data = " --data " + synth().string();
  // without --weights: the shipped model; where there is none, the error names the file and the search path
  fs::create_directories(d() + "no_models");
  RunResult r = testing::runCli(ENDODEPTH_BINARY, "eval --dataset synthetic" + data + " --out " + d() + "e1",
                                "ENDODEPTH_MODELS=" + d() + "no_models", true);
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.err.find("shipped model 'sttr-light-endo.safetensors' not found"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find(d() + "no_models"), std::string::npos) << r.err;
  r = runCli("eval --dataset synthetic" + data + " --weights " + d() + "nope.safetensors", *dir_);
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.err.find("nope.safetensors"), std::string::npos) << r.err;
  r = runCli("eval --dataset kitti" + data + " --model sgbm", *dir_);
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.err.find("--dataset kitti: unknown dataset kind"), std::string::npos) << r.err;
  r = runCli("eval --dataset synthetic --data " + d() + "missing --model sgbm", *dir_);
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.err.find("--data"), std::string::npos) << r.err;
  r = runCli("eval --dataset synthetic" + data + " --model sgbm --sgbm-num-disp 20", *dir_);
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.err.find("--sgbm-num-disp 20"), std::string::npos) << r.err;
  r = runCli("eval --dataset synthetic" + data + " --model sgbm --sgbm-invalid zero", *dir_);
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.err.find("--sgbm-invalid zero"), std::string::npos) << r.err;

  // A dataset without GT: the synthetic images and calibration only.
  const fs::path nogt = *dir_ / "nogt";
  fs::create_directories(nogt);
  fs::copy(synth() / "left", nogt / "left", fs::copy_options::recursive);
  fs::copy(synth() / "right", nogt / "right", fs::copy_options::recursive);
  fs::copy_file(synth() / "calib.json", nogt / "calib.json");
  r = runCli("eval --dataset folder --data " + nogt.string() + " --model sgbm --out " + d() + "e2", *dir_);
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.err.find("no ground truth"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find((nogt / "left" / "000000.png").string()), std::string::npos) << r.err;
  // ... and the library says so too, naming the sample.
  const auto ds = data::openDataset(nogt, "folder");
  OffsetPredictor oracle(0.0f);
  EvalOptions o;
  o.progress = false;
  try {
    evaluate(*ds, oracle, o);
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("'000000'"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace endodepth::eval
