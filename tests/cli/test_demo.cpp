// `endodepth demo` (the Quick start's main job) and `endodepth ablation` (the paper's Table 1) through the real
// command, on tiny synthetic sets and budgets: what they print and the files they leave. Whether L_OP beats the
// baseline is a measurement (docs/ablation.md), not something a few-step test can show.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>
#include <string>

#include "runtime/safetensors.h"
#include "tests/support/cli_run.h"

#ifndef ENDODEPTH_BINARY
#define ENDODEPTH_BINARY "endodepth"
#endif

namespace fs = std::filesystem;

namespace endodepth {
namespace {

testing::CliResult run(const std::string& args) {
  return testing::runCli(ENDODEPTH_BINARY, args);
}

fs::path tempDir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("endodepth_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  return d;
}

std::string slurp(const fs::path& p) {
  std::ifstream f(p);
  return {std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>()};
}

std::size_t countFiles(const fs::path& dir, const std::string& ext) {
  std::size_t n = 0;
  if (!fs::exists(dir)) return 0;
  for (const auto& e : fs::recursive_directory_iterator(dir)) n += e.path().extension() == ext ? 1 : 0;
  return n;
}

TEST(Demo, TrainsEvaluatesAndLeavesPicturesAndPointClouds) {
  const fs::path out = tempDir("demo");
  const testing::CliResult r =
      run("demo --out " + out.string() + " --size 128x128 --train-pairs 4 --test-pairs 2 --steps 12 --quiet");
  ASSERT_EQ(r.status, 0) << r.out;
  EXPECT_NE(r.out.find("demo OK"), std::string::npos) << r.out;
  for (const char* row :
       {"STTR-light, untrained", "STTR-light + L_OP", "STTR-light, shipped", "StereoSGBM"}) {
    EXPECT_NE(r.out.find(row), std::string::npos) << row << "\n" << r.out;
  }
  EXPECT_TRUE(fs::exists(out / "eval" / "shipped" / "metrics.json")) << "the shipped model, from models/";
  EXPECT_NE(r.out.find("test depth MAE"), std::string::npos) << r.out;
  EXPECT_EQ(countFiles(out / "data" / "train" / "left", ".png"), 4u);
  EXPECT_EQ(countFiles(out / "data" / "test" / "left", ".png"), 2u);
  EXPECT_TRUE(fs::exists(out / "run" / "curves.png"));
  EXPECT_TRUE(fs::exists(out / "run" / "log.csv"));
  EXPECT_TRUE(fs::exists(out / "run" / "final.safetensors"));
  EXPECT_TRUE(fs::exists(out / "eval" / "sttr" / "metrics.json"));
  EXPECT_TRUE(fs::exists(out / "eval" / "sgbm" / "metrics.csv"));
  EXPECT_GE(countFiles(out / "eval" / "sttr", ".ply"), 2u) << "a coloured point cloud per saved frame";
  EXPECT_GE(countFiles(out / "eval" / "sttr", ".png"), 4u) << "depth colour maps and error maps";
  const auto j = nlohmann::json::parse(slurp(out / "eval" / "sttr" / "metrics.json"));
  EXPECT_EQ(j.dump().find("null"), std::string::npos) << "no NaN figure in metrics.json";
  fs::remove_all(out);
}

TEST(Demo, BadArgumentsAreClearErrors) {
  testing::CliResult r = run("demo --size 100x128 --out " + tempDir("demo_bad").string());
  EXPECT_NE(r.status, 0);
  EXPECT_NE(r.out.find("--size 100x128"), std::string::npos) << r.out;
  r = run("demo --size 12O --out " + tempDir("demo_bad").string());
  EXPECT_NE(r.status, 0);
  EXPECT_NE(r.out.find("expected WxH"), std::string::npos) << r.out;
  r = run("demo --train-pairs 0");
  EXPECT_NE(r.status, 0);
  EXPECT_NE(r.out.find("--train-pairs"), std::string::npos) << r.out;
}

// Four variants with the same seed and budget: four rows, four run folders and evaluations; the variants' losses
// differ (the OP terms were switched on and off), so their weights differ.
TEST(Ablation, TrainsTheFourVariantsAndWritesTheTable) {
  const fs::path dir = tempDir("ablation");
  ASSERT_EQ(
      run("synth --out " + (dir / "data").string() + " --kind endo --count 3 --size 128x128 --seed 4 --quiet")
          .status,
      0);
  const testing::CliResult r = run("ablation --data " + (dir / "data").string() + " --out " +
                                   (dir / "out").string() + " --steps 2 --test-split 0.34 --quiet");
  ASSERT_EQ(r.status, 0) << r.out;
  const std::string md = slurp(dir / "out" / "ablation.md");
  for (const char* label : {"STTR", "STTR+L_p2p", "STTR+L_n2n", "STTR+L_OP"}) {
    EXPECT_NE(r.out.find(label), std::string::npos) << label << "\n" << r.out;
    EXPECT_NE(md.find(std::string("| ") + label), std::string::npos) << label << "\n" << md;
  }
  EXPECT_NE(md.find("2 steps per variant"), std::string::npos) << md;
  EXPECT_NE(md.find("seed 1"), std::string::npos) << md;
  const auto j = nlohmann::json::parse(slurp(dir / "out" / "ablation.json"));
  ASSERT_EQ(j["variants"].size(), 4u);
  std::set<std::string> digests;
  for (const auto& v : j["variants"]) {
    EXPECT_EQ(v["steps"].get<int>(), 2);
    EXPECT_TRUE(v["mae_mm"].is_number()) << v.dump();
    EXPECT_GT(v["mae_mm"].get<double>(), 0.0);
    const std::string key = v["variant"].get<std::string>();
    EXPECT_TRUE(fs::exists(dir / "out" / key / "eval" / "metrics.json")) << key;
    const SafetensorsFile w = readSafetensors(v["weights"].get<std::string>());
    const HostTensor& t = w.tensors.at("transformer.cross_attn_layers.0.cross_attn.in_proj_weight");
    digests.insert(std::string(reinterpret_cast<const char*>(t.data.data()), t.data.size()));
  }
  EXPECT_EQ(digests.size(), 4u) << "each variant trained with its own loss";
  EXPECT_NE(slurp(dir / "out" / "ablation.csv").find("op,STTR+L_OP,"), std::string::npos);

  const testing::CliResult again = run("ablation --data " + (dir / "data").string() + " --out " +
                                       (dir / "out").string() + " --steps 2 --test-split 0.34 --quiet");
  EXPECT_NE(again.status, 0) << "a finished ablation is not overwritten";
  EXPECT_NE(again.out.find("already holds a training run"), std::string::npos) << again.out;

  const testing::CliResult bad = run("ablation --data " + (dir / "data").string() + " --only sttr,foo");
  EXPECT_NE(bad.status, 0);
  EXPECT_NE(bad.out.find("unknown variant 'foo'"), std::string::npos) << bad.out;
  fs::remove_all(dir);
}

}  // namespace
}  // namespace endodepth
