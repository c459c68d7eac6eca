// `endodepth despecular` and `endodepth despecular-train` as a user runs them: outputs, exit codes, errors.
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include "data/image_io.h"
#include "data/synth.h"
#include "tests/support/cli_run.h"

#ifndef ENDODEPTH_BINARY
#define ENDODEPTH_BINARY "endodepth"
#endif

namespace fs = std::filesystem;

namespace {

using Result = endodepth::testing::CliResult;

Result run(const std::string& args) {
  return endodepth::testing::runCli(ENDODEPTH_BINARY, args);
}

bool contains(const std::string& s, const std::string& part) {
  return s.find(part) != std::string::npos;
}

class DespecularCli : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = fs::temp_directory_path() / ("endodepth_despecular_cli_" + std::to_string(::getpid()));
    fs::create_directories(dir_);
    endodepth::data::SynthParams sp;
    sp.width = 64;
    sp.height = 64;
    endodepth::data::writeSynthDataset(dir_ / "synth", sp, 3, 5, 1);
  }
  static void TearDownTestSuite() { fs::remove_all(dir_); }
  static fs::path dir_;
};
fs::path DespecularCli::dir_;

TEST_F(DespecularCli, HelpListsOptions) {
  const Result h = run("despecular --help");
  EXPECT_EQ(h.status, 0);
  for (const char* opt :
       {"--method", "--in", "--out", "--mask-out", "--weights", "--device", "--abs-threshold"})
    EXPECT_TRUE(contains(h.out, opt)) << opt << "\n" << h.out;
  const Result t = run("despecular-train --help");
  EXPECT_EQ(t.status, 0);
  for (const char* opt : {"--data", "--out", "--steps", "--crop", "--seed"})
    EXPECT_TRUE(contains(t.out, opt)) << opt;
}

TEST_F(DespecularCli, ClassicalWritesImageAndMask) {
  const fs::path in = dir_ / "synth" / "left" / "000000.png";
  const Result r = run("despecular --method classical --in " + in.string() + " --out " +
                       (dir_ / "c.png").string() + " --mask-out " + (dir_ / "cm.png").string());
  ASSERT_EQ(r.status, 0) << r.out;
  EXPECT_TRUE(contains(r.out, "highlight pixels")) << r.out;
  const cv::Mat out = endodepth::data::readRgb8(dir_ / "c.png");
  const cv::Mat mask = endodepth::data::readMask8(dir_ / "cm.png");
  EXPECT_EQ(out.size(), cv::Size(64, 64));
  EXPECT_EQ(mask.size(), cv::Size(64, 64));
}

TEST_F(DespecularCli, Errors) {
  const std::string out = " --out " + (dir_ / "x.png").string();
  Result r = run("despecular --method classical --in " + (dir_ / "nope.png").string() + out);
  EXPECT_NE(r.status, 0);
  EXPECT_TRUE(contains(r.out, "nope.png")) << r.out;
  const std::string in = " --in " + (dir_ / "synth" / "left" / "000000.png").string();
  r = run("despecular --method net" + in + out);
  EXPECT_NE(r.status, 0);
  EXPECT_TRUE(contains(r.out, "--weights")) << r.out;
  r = run("despecular --method net --weights " + (dir_ / "missing.safetensors").string() + in + out);
  EXPECT_NE(r.status, 0);
  EXPECT_TRUE(contains(r.out, "missing.safetensors")) << r.out;
  EXPECT_NE(run("despecular --method magic" + in + out).status, 0);
  EXPECT_NE(run("despecular --method classical" + in).status, 0);  // no --out
  r = run("despecular --method classical --rel-ratio 0.5" + in + out);
  EXPECT_NE(r.status, 0);
  EXPECT_TRUE(contains(r.out, "rel_ratio")) << r.out;
  r = run("despecular-train --data " + (dir_ / "none").string() + " --out " + (dir_ / "run").string());
  EXPECT_NE(r.status, 0);
  EXPECT_TRUE(contains(r.out, "none")) << r.out;
  r = run("despecular-train --data " + (dir_ / "synth").string() + " --out " + (dir_ / "run").string() +
          " --crop 60x64");
  EXPECT_NE(r.status, 0);
  EXPECT_TRUE(contains(r.out, "multiples")) << r.out;
  EXPECT_NE(run("despecular-train --data " + (dir_ / "synth").string() + " --out " + (dir_ / "run").string() +
                " --crop 128x128")
                .status,
            0);  // larger than the images
}

// A tiny run end to end: training writes weights, log and metrics; the net method then uses the weights.
TEST_F(DespecularCli, TrainThenRunNet) {
  const fs::path run_dir = dir_ / "run";
  const Result t = run("despecular-train --data " + (dir_ / "synth").string() + " --out " + run_dir.string() +
                       " --steps 3 --crop 32x32 --batch 2 --depth 3 --base-channels 4 --max-channels 8 "
                       "--checkpoint-every 2 --log-every 1 --seed 3");
  ASSERT_EQ(t.status, 0) << t.out;
  EXPECT_TRUE(contains(t.out, "step     3/3")) << t.out;
  EXPECT_TRUE(contains(t.out, "ETA")) << t.out;
  EXPECT_TRUE(contains(t.out, "held-out")) << t.out;
  for (const char* f : {"weights.safetensors", "checkpoint.safetensors", "log.csv", "metrics.json"})
    EXPECT_TRUE(fs::exists(run_dir / f)) << f;
  std::ifstream log(run_dir / "log.csv");
  std::string header;
  std::getline(log, header);
  EXPECT_EQ(header, "step,loss,bce,l1,lr,grad_norm,seconds");
  const fs::path in = dir_ / "synth" / "right" / "000001.png";
  const Result r =
      run("despecular --method net --weights " + (run_dir / "weights.safetensors").string() + " --in " +
          in.string() + " --out " + (dir_ / "n.png").string() + " --mask-out " + (dir_ / "nm.png").string());
  ASSERT_EQ(r.status, 0) << r.out;
  EXPECT_EQ(endodepth::data::readRgb8(dir_ / "n.png").size(), cv::Size(64, 64));
}

}  // namespace
