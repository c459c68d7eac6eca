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
    sp.kind = endodepth::data::SynthKind::Endo;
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
  // without --weights: the shipped network; where there is none, the error names it and the search path
  fs::create_directories(dir_ / "no_models");
  r = endodepth::testing::runCli(ENDODEPTH_BINARY, "despecular --method net" + in + out,
                                 "ENDODEPTH_MODELS=" + (dir_ / "no_models").string());
  EXPECT_NE(r.status, 0);
  EXPECT_TRUE(contains(r.out, "shipped model 'specular-net.safetensors' not found")) << r.out;
  EXPECT_TRUE(contains(r.out, (dir_ / "no_models").string())) << r.out;
  r = run("despecular --method net" + in + out);
  ASSERT_EQ(r.status, 0) << r.out;
  EXPECT_TRUE(contains(r.out, "models/specular-net.safetensors")) << r.out;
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
  EXPECT_TRUE(contains(t.out, "step 3/3")) << t.out;
  EXPECT_TRUE(contains(t.out, "ETA")) << t.out;
  EXPECT_TRUE(contains(t.out, "held-out")) << t.out;
  for (const char* f : {"weights.safetensors", "ckpt_00000002.safetensors", "ckpt_00000003.safetensors",
                        "log.csv", "metrics.json"})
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

// Stopped after 2 steps and resumed to 4, the run ends with the uninterrupted run's weights bit for bit (the same
// crops, flips and AdamW state), and its log reads as the uninterrupted one's.
TEST_F(DespecularCli, ResumeIsExact) {
  const std::string common = " --data " + (dir_ / "synth").string() +
                             " --crop 32x32 --batch 2 --depth 3 --base-channels 4 --max-channels 8 "
                             "--checkpoint-every 2 --log-every 1 --seed 5";
  const fs::path full = dir_ / "full", part = dir_ / "part";
  ASSERT_EQ(run("despecular-train --out " + full.string() + " --steps 4" + common).status, 0);
  ASSERT_EQ(run("despecular-train --out " + part.string() + " --steps 4 --stop-after 2" + common).status, 0);
  EXPECT_FALSE(fs::exists(part / "weights.safetensors"));  // stopped: checkpoints only
  const Result again = run("despecular-train --out " + part.string() + " --steps 4" + common);
  EXPECT_NE(again.status, 0);  // a run folder with checkpoints needs --resume
  EXPECT_TRUE(contains(again.out, "--resume")) << again.out;
  const Result r = run("despecular-train --resume " + part.string() + " --steps 4" + common);
  ASSERT_EQ(r.status, 0) << r.out;
  auto bytes = [](const fs::path& p) {
    std::ifstream in(p, std::ios::binary);
    return std::string(std::istreambuf_iterator<char>(in), {});
  };
  // The weight files carry the same metadata (config, step, seed), so the whole files agree; so do the last
  // checkpoints (weights, AdamW moments, RNG state).
  EXPECT_TRUE(bytes(full / "weights.safetensors") == bytes(part / "weights.safetensors"));
  EXPECT_TRUE(bytes(full / "ckpt_00000004.safetensors") == bytes(part / "ckpt_00000004.safetensors"));
  auto steps = [](const fs::path& log) {
    std::ifstream in(log);
    std::string line, out;
    std::getline(in, line);
    while (std::getline(in, line)) out += line.substr(0, line.find(',')) + " ";
    return out;
  };
  EXPECT_EQ(steps(part / "log.csv"), "1 2 3 4 ");
  EXPECT_EQ(steps(full / "log.csv"), steps(part / "log.csv"));
}

}  // namespace
