// `endodepth demo` (the Quick start's main job) and `endodepth ablation` (the paper's Table 1) through the real
// command, on tiny synthetic sets and budgets: what they print and the files they leave. Whether L_OP beats the
// baseline is a measurement (docs/ablation.md), not something a few-step test can show.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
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
    // Without --val-every the test frames are evaluated once, after training: no validation row in the log.
    std::istringstream log(slurp(dir / "out" / key / "log.csv"));
    std::string line;
    std::getline(log, line);
    ASSERT_NE(line.find(",val_mae,"), std::string::npos) << line;
    int rows = 0;
    for (; std::getline(log, line); ++rows) {
      EXPECT_TRUE(line.ends_with(",,,,")) << key << ": a validation in " << line;
    }
    EXPECT_GT(rows, 0) << key;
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

double num(const nlohmann::json& j) {
  return j.is_null() ? std::nan("") : j.get<double>();
}

// Two seeds: a run folder per variant and seed, the report's aggregates recomputed from its own per-seed
// figures; --seeds N with one seed is --seed N (the same figures and files); bad --seeds are errors before
// anything runs.
TEST(Ablation, SeveralSeedsGiveMeansStdsAndPairedDifferences) {
  const fs::path dir = tempDir("ablation_seeds");
  const std::string data = (dir / "data").string();
  ASSERT_EQ(run("synth --out " + data + " --kind endo --count 6 --size 128x128 --seed 5 --quiet").status, 0);
  const std::string common = "ablation --data " + data + " --steps 2 --test-split 0.34 --quiet";
  // Two variants keep it short; the four variants' own test is the one above.
  const testing::CliResult r =
      run(common + " --out " + (dir / "two").string() + " --only sttr,op --seeds 1,2");
  ASSERT_EQ(r.status, 0) << r.out;
  const fs::path two = dir / "two";
  for (const char* f : {"ablation.md", "ablation.json", "ablation.csv", "ablation.png", "init.safetensors"})
    EXPECT_TRUE(fs::exists(two / f)) << f;
  for (const char* key : {"sttr", "op"})
    for (const char* seed : {"seed1", "seed2"})
      EXPECT_TRUE(fs::exists(two / key / seed / "eval" / "metrics.json")) << key << "/" << seed;

  const auto j = nlohmann::json::parse(slurp(two / "ablation.json"));
  EXPECT_EQ(j["seeds"], nlohmann::json::array({1, 2}));
  EXPECT_EQ(j["baseline"], "sttr");
  EXPECT_EQ(j["bootstrap"]["resamples"].get<int>(), 2000);
  ASSERT_EQ(j["variants"].size(), 2u);
  const auto& base = j["variants"][0];
  ASSERT_EQ(base["variant"], "sttr");
  for (const auto& v : j["variants"]) {
    ASSERT_EQ(v["runs"].size(), 2u) << v.dump();
    for (const char* m : {"mae_mm", "rmse_mm", "epe_px", "bad3"}) {
      const double a = v["runs"][0][m].get<double>(), b = v["runs"][1][m].get<double>();
      EXPECT_NEAR(num(v[m]["mean"]), (a + b) / 2, 1e-12) << v["variant"] << " " << m;
      // Sample std of two values: |a - b| / sqrt(2).
      EXPECT_NEAR(num(v[m]["std"]), std::fabs(a - b) / std::sqrt(2.0), 1e-12) << v["variant"] << " " << m;
    }
    EXPECT_EQ(v["runs"][0]["seed"].get<int>(), 1);
    EXPECT_EQ(v["runs"][1]["seed"].get<int>(), 2);
    if (v["variant"] == "sttr") {
      EXPECT_FALSE(v.contains("paired_mae_diff_mm"));
      continue;
    }
    const auto& d = v["paired_mae_diff_mm"];
    double mean = 0;
    for (std::size_t s = 0; s < 2; ++s) {
      const double diff = v["runs"][s]["mae_mm"].get<double>() - base["runs"][s]["mae_mm"].get<double>();
      EXPECT_NEAR(d["per_seed"][s].get<double>(), diff, 1e-9);
      mean += diff / 2;
    }
    EXPECT_NEAR(d["mean"].get<double>(), mean, 1e-9);
    EXPECT_LE(d["ci_low"].get<double>(), d["ci_high"].get<double>());
    EXPECT_NEAR(d["baseline_mae_std_mm"].get<double>(), num(base["mae_mm"]["std"]), 1e-12);
    const bool excludes0 = d["ci_low"].get<double>() > 0 || d["ci_high"].get<double>() < 0;
    EXPECT_EQ(d["exceeds_noise"].get<bool>(), excludes0 && std::fabs(mean) > num(base["mae_mm"]["std"]))
        << "the rule of docs/ablation.md";
  }
  const std::string md = slurp(two / "ablation.md");
  EXPECT_NE(md.find("seeds 1, 2"), std::string::npos) << md;
  EXPECT_NE(md.find("2000 resamples"), std::string::npos) << md;
  EXPECT_NE(md.find("STTR+L_OP: depth MAE"), std::string::npos) << md;
  EXPECT_NE(slurp(two / "ablation.csv").find("op,STTR+L_OP,mean,"), std::string::npos);

  // One seed through --seeds and through --seed: today's layout and the same figures.
  const std::string sub = common + " --only sttr";
  ASSERT_EQ(run(sub + " --out " + (dir / "list").string() + " --seeds 1").status, 0);
  ASSERT_EQ(run(sub + " --out " + (dir / "one").string() + " --seed 1").status, 0);
  const auto a = nlohmann::json::parse(slurp(dir / "list" / "ablation.json"));
  const auto b = nlohmann::json::parse(slurp(dir / "one" / "ablation.json"));
  EXPECT_EQ(a["seed"], b["seed"]);
  ASSERT_EQ(a["variants"].size(), 1u);
  ASSERT_EQ(b["variants"].size(), 1u);
  for (const char* m : {"mae_mm", "rmse_mm", "epe_px", "bad3", "steps"}) {
    EXPECT_EQ(a["variants"][0][m], b["variants"][0][m]) << m;
    // The first seed of the two-seed study started from the same weights (drawn with seed 1, kept in
    // init.safetensors) with the same sample order.
    EXPECT_EQ(a["variants"][0][m], j["variants"][0]["runs"][0][m]) << m;
  }
  EXPECT_EQ(slurp(dir / "list" / "ablation.csv"), slurp(dir / "one" / "ablation.csv"));
  EXPECT_FALSE(fs::exists(dir / "one" / "ablation.png")) << "one seed: the outputs as they always were";
  EXPECT_FALSE(fs::exists(dir / "list" / "ablation.png"));
  EXPECT_TRUE(fs::exists(dir / "list" / "sttr" / "eval" / "metrics.json")) << "one seed: OUT/<variant>/";

  for (const char* bad : {"--seeds 1,x", "--seeds 1,1", "--seeds 1,", "--seeds -2"}) {
    const testing::CliResult e = run(common + " --out " + (dir / "bad").string() + " " + bad);
    EXPECT_EQ(e.status, 1) << bad;
    EXPECT_NE(e.out.find("--seeds"), std::string::npos) << bad << "\n" << e.out;
    EXPECT_FALSE(fs::exists(dir / "bad")) << bad << ": nothing written";
  }
  const testing::CliResult both = run(common + " --out " + (dir / "bad").string() + " --seed 3 --seeds 1,2");
  EXPECT_EQ(both.status, 1);
  EXPECT_NE(both.out.find("--seed"), std::string::npos) << both.out;
  fs::remove_all(dir);
}

}  // namespace
}  // namespace endodepth
