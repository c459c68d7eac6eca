// `endodepth eval --dataset scared-sequence` (cli/cmd_eval.cpp over data/scared_sequence.h) on two keyframe
// sequences made here from synthetic pairs: the table has one column per keyframe sequence and ALL, frames
// without GT are left out and listed, and a corrupt archive or a truncated video is an error naming the file,
// with exit status 1 and no output folder.
#include <fmt/format.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "data/calib.h"
#include "data/fs.h"
#include "data/scared_sequence.h"
#include "data/synth.h"
#include "tests/data/scared_fixture.h"
#include "tests/support/cli_run.h"
#include "tests/support/fixtures.h"

#ifndef ENDODEPTH_BINARY
#define ENDODEPTH_BINARY "endodepth"
#endif

namespace endodepth {
namespace {

namespace fs = std::filesystem;

testing::CliResult run(const std::string& args) {
  return testing::runCli(ENDODEPTH_BINARY, args, "", true);
}

class EvalSequences : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = fs::temp_directory_path() / ("endodepth_evalseq_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    data::SynthParams p;
    p.width = 160;
    p.height = 128;
    p.rig = "fixed";
    for (int kf = 1; kf <= 2; ++kf) {
      std::vector<data::ScaredSequenceFrame> frames;
      data::StereoCalib calib;
      for (int i = 0; i < 3; ++i) {
        const data::SynthPair s = data::renderSynthPair(p, 60 + kf, static_cast<std::size_t>(i));
        // keyframe_2's last frame has no GT.
        const cv::Mat xyz =
            kf == 2 && i == 2 ? cv::Mat::zeros(s.depth_mm.size(), CV_32FC3) : data::test::pointsOf(s);
        frames.push_back({s.left, s.right, xyz, cv::Matx44d::eye()});
        calib = data::test::identityCalib(s.camera);
      }
      data::writeScaredSequence(dir_ / "dataset_1" / fmt::format("keyframe_{}", kf), calib, frames);
    }
  }
  static void TearDownTestSuite() { fs::remove_all(dir_); }
  static std::string at(const std::string& name) { return (dir_ / name).string(); }
  static fs::path dir_;
};
fs::path EvalSequences::dir_;

TEST_F(EvalSequences, OneColumnPerKeyframeSequenceAndFramesWithoutGtListed) {
  const auto r = run(fmt::format("eval --dataset scared-sequence --data {} --model sgbm --out {} --quiet",
                                 at("dataset_1"), at("out")));
  ASSERT_EQ(r.status, 0) << r.out << r.err;
  EXPECT_NE(r.out.find("KF1"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("KF2"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("ALL"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("1 of the 6 selected frames left out"), std::string::npos) << r.out;
  const auto j = nlohmann::json::parse(testing::readFileBytes(dir_ / "out" / "metrics.json"));
  EXPECT_EQ(j["dataset"]["kind"], "scared-sequence");
  EXPECT_EQ(j["dataset"]["frames_evaluated"], 5);
  EXPECT_EQ(j["dataset"]["frames_skipped"], 1);
  EXPECT_EQ(j["skipped_frames"][0]["name"], "keyframe_2/000002");  // relative to --data
  EXPECT_EQ(j["max_depth_mm"], 150.0);
  ASSERT_EQ(j["sequences"].size(), 2U);
  EXPECT_EQ(j["sequences"][1]["name"], "keyframe_2");
  EXPECT_EQ(j["sequences"][1]["frames"], 2);
  // The GT filter runs and is reported through the same outputs.
  const auto f =
      run(fmt::format("eval --dataset scared-sequence --data {} --model sgbm --out {} --quiet --gt-filter "
                      "bilateral --stride 2",
                      at("dataset_1"), at("out_filtered")));
  ASSERT_EQ(f.status, 0) << f.out << f.err;
  const auto jf = nlohmann::json::parse(testing::readFileBytes(dir_ / "out_filtered" / "metrics.json"));
  EXPECT_EQ(jf["dataset"]["frames_evaluated"], 3);  // frames 0 and 2 of keyframe_1, 1 of keyframe_2
}

TEST_F(EvalSequences, DamagedSequencesAreClearErrorsAndWriteNothing) {
  const fs::path copy = dir_ / "damaged";
  fs::remove_all(copy);
  fs::copy(dir_ / "dataset_1", copy, fs::copy_options::recursive);
  const fs::path points = copy / "keyframe_1" / "data" / "scene_points.tar.gz";
  std::string bytes = testing::readFileBytes(points);
  const std::string whole = bytes;
  bytes.resize(bytes.size() / 2);
  std::ofstream(points, std::ios::binary | std::ios::trunc) << bytes;
  auto r = run(fmt::format("eval --dataset scared-sequence --data {} --model sgbm --out {} --quiet",
                           copy.string(), at("out_bad")));
  EXPECT_EQ(r.status, 1) << r.out << r.err;
  EXPECT_NE(r.err.find("scene_points.tar.gz"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir_ / "out_bad"));
  std::ofstream(points, std::ios::binary | std::ios::trunc) << whole;
  fs::remove(copy / "keyframe_2" / "data" / "frame_data.tar.gz");
  r = run(fmt::format("eval --dataset scared-sequence --data {} --model sgbm --out {} --quiet", copy.string(),
                      at("out_bad")));
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.err.find("frame_data.tar.gz"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir_ / "out_bad"));
  r =
      run(fmt::format("eval --dataset scared-sequence --data {} --model sgbm --out {} --gt-filter bilateral "
                      "--gt-bf-sigma-depth 0",
                      at("dataset_1"), at("out_bad")));
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.err.find("--gt-bf-sigma-depth"), std::string::npos) << r.err;
  r = run(fmt::format("eval --dataset scared-sequence --data {} --model sgbm --out {} --min-gt 2",
                      at("dataset_1"), at("out_bad")));
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.err.find("--min-gt"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir_ / "out_bad"));
}

}  // namespace
}  // namespace endodepth
