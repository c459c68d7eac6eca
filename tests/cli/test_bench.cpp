// `endodepth bench` as a user runs it: the JSON of a whole STTR-light inference and training step at 128x128
// (fields present and sane, never a speed), and errors naming the flag for bad --what / --size / --repeat.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <string>

#include "nets/sttr.h"
#include "tests/support/cli_run.h"

#ifndef ENDODEPTH_BINARY
#define ENDODEPTH_BINARY "endodepth"
#endif

namespace {

using Result = endodepth::testing::CliResult;

// stdout only (the JSON), or stdout and stderr together when `merge`.
Result run(const std::string& args, bool merge) {
  return endodepth::testing::runCli(ENDODEPTH_BINARY, args, "", !merge);
}

nlohmann::json benchJson(const std::string& args) {
  const Result r = run(args, false);
  EXPECT_EQ(r.status, 0) << args << "\n" << r.out;
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(r.out);
  } catch (const std::exception& e) {
    ADD_FAILURE() << "not one JSON object: " << e.what() << "\n" << r.out;
  }
  return j;
}

void expectCommonFields(const nlohmann::json& j, const std::string& what, int repeat) {
  ASSERT_TRUE(j.is_object()) << j.dump();
  EXPECT_EQ(j.value("what", ""), what);
  EXPECT_EQ(j.value("size", ""), "128x128");
  EXPECT_EQ(j.value("height", 0), 128);
  EXPECT_EQ(j.value("width", 0), 128);
  EXPECT_FALSE(j.value("device", "").empty()) << j.dump();
  EXPECT_EQ(j.value("repeat", 0), repeat);
  ASSERT_TRUE(j.contains("times_s") && j["times_s"].is_array()) << j.dump();
  ASSERT_EQ(j["times_s"].size(), static_cast<std::size_t>(repeat));
  double lo = 1e300, hi = 0;
  for (const auto& t : j["times_s"]) {
    ASSERT_TRUE(t.is_number());
    const double v = t.get<double>();
    EXPECT_GT(v, 0.0);
    lo = std::min(lo, v);
    hi = std::max(hi, v);
  }
  for (const char* k : {"median_s", "mean_s", "min_s", "max_s", "warmup_s"}) {
    ASSERT_TRUE(j.contains(k) && j[k].is_number()) << k << " " << j.dump();
    EXPECT_GT(j[k].get<double>(), 0.0) << k;
  }
  ASSERT_TRUE(j.contains("median_cpu_s") && j["median_cpu_s"].is_number()) << j.dump();
  EXPECT_GE(j["median_cpu_s"].get<double>(), 0.0);
  EXPECT_DOUBLE_EQ(j["min_s"].get<double>(), lo);
  EXPECT_DOUBLE_EQ(j["max_s"].get<double>(), hi);
  EXPECT_LE(j["min_s"].get<double>(), j["median_s"].get<double>());
  EXPECT_LE(j["median_s"].get<double>(), j["max_s"].get<double>());
  for (const char* k :
       {"peak_device_bytes", "device_bytes_persistent", "device_bytes_held", "host_peak_rss_bytes"}) {
    ASSERT_TRUE(j.contains(k) && j[k].is_number_integer()) << k << " " << j.dump();
  }
  const auto peak = j["peak_device_bytes"].get<std::int64_t>();
  // At least the parameters (2,333,347 floats) are on the device; the peak includes what is alive throughout.
  EXPECT_GE(peak, endodepth::nets::kSttrParameterCount * 4);
  EXPECT_GE(peak, j["device_bytes_persistent"].get<std::int64_t>());
  EXPECT_GE(j["device_bytes_held"].get<std::int64_t>(), peak);
  EXPECT_GT(j["host_peak_rss_bytes"].get<std::int64_t>(), 0);
  EXPECT_EQ(j.value("parameters", std::int64_t{0}), endodepth::nets::kSttrParameterCount);
}

TEST(Bench, InferJson) {
  const nlohmann::json j = benchJson("bench --what infer --size 128x128 --repeat 1");
  expectCommonFields(j, "infer", 1);
  ASSERT_TRUE(j.contains("mean_disparity_px") && j["mean_disparity_px"].is_number()) << j.dump();
  EXPECT_TRUE(std::isfinite(j["mean_disparity_px"].get<double>()));
}

// --memory-stages for an inference step: the peak during and the bytes in use after each of SttrLight::infer's
// stages; a budget below the unchunked peak gives several transformer chunks and CAL tiles.
TEST(Bench, InferMemoryStagesUnderABudget) {
  const nlohmann::json j =
      benchJson("bench --what infer --size 256x320 --repeat 1 --memory-stages --memory-budget 70M");
  EXPECT_EQ(j["memory_budget_bytes"], 70u << 20);
  EXPECT_GT(j["transformer_chunks"].get<int>(), 1) << j.dump();
  EXPECT_GT(j["cal_tiles"].get<int>(), 1) << j.dump();
  std::vector<std::string> stages;
  for (const auto& m : j.at("memory_stages")) {
    stages.push_back(m.at("stage").get<std::string>());
    EXPECT_GE(m.at("bytes").get<std::int64_t>(), 0) << m.dump();
  }
  const std::vector<std::string> want{
      "inputs_peak",      "inputs",      "features_peak",           "features",
      "transformer_peak", "transformer", "context_adjustment_peak", "context_adjustment"};
  EXPECT_EQ(stages, want);
  EXPECT_LE(j["peak_device_bytes"].get<std::int64_t>(), std::int64_t{70} << 20);
}

TEST(Bench, TrainStepJson) {
  const nlohmann::json j = benchJson("bench --what train-step --size 128x128 --repeat 2");
  expectCommonFields(j, "train-step", 2);
  ASSERT_TRUE(j.contains("loss") && j["loss"].is_number()) << j.dump();
  EXPECT_TRUE(std::isfinite(j["loss"].get<double>()));
  EXPECT_GT(j["loss"].get<double>(), 0.0);
  EXPECT_NEAR(j.value("op_weight", -1.0), 0.05, 1e-7);
  // A training step keeps the AdamW moments alive: more persistent memory than the parameters alone (x3).
  EXPECT_GE(j["device_bytes_persistent"].get<std::int64_t>(), 3 * endodepth::nets::kSttrParameterCount * 4);
}

// --attention-probs: keeping the attention probabilities on the tape (keep) holds more device memory at the end of
// the forward than recomputing them in the backward (the default), and the step computes the same loss.
TEST(Bench, TrainStepAttentionProbsRecomputeOrKeep) {
  const nlohmann::json a = benchJson("bench --what train-step --size 128x128 --repeat 1");
  const nlohmann::json b =
      benchJson("bench --what train-step --size 128x128 --repeat 1 --attention-probs keep");
  EXPECT_EQ(a.value("attention_probs", ""), "recompute");
  EXPECT_EQ(b.value("attention_probs", ""), "keep");
  EXPECT_EQ(a["loss"].get<double>(), b["loss"].get<double>());
  // 18 calls of [B, 4, w, w] floats at w = 32: 6 self-attention calls on both views' rows (B = 64, 6.3 MB in all)
  // and 12 cross-attention calls (B = 32, 6.3 MB).
  EXPECT_GT(b["peak_device_bytes"].get<std::int64_t>(), a["peak_device_bytes"].get<std::int64_t>() + 3000000)
      << a.dump() << "\n"
      << b.dump();
}

TEST(Bench, ProfileAddsTopKernels) {
  const Result r = run("bench --what infer --size 128x128 --repeat 1 --profile", true);
  ASSERT_EQ(r.status, 0) << r.out;
  EXPECT_NE(r.out.find("\"top_kernels\""), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("per-kernel profile"), std::string::npos) << r.out;
}

TEST(Bench, BadArgumentsNameTheFlag) {
  struct Case {
    const char* args;
    const char* flag;
  };
  for (const Case& c :
       {Case{"bench --what train --size 128x128", "--what"}, Case{"bench --what infer --size 128", "--size"},
        Case{"bench --what infer --size 128x", "--size"}, Case{"bench --what infer --size ax128", "--size"},
        Case{"bench --what infer --size 64x128", "--size"},
        Case{"bench --what infer --size -128x128", "--size"},
        Case{"bench --what infer --size 128x128 --repeat 0", "--repeat"},
        Case{"bench --what infer --size 128x128 --repeat x", "--repeat"},
        Case{"bench --size 128x128", "--what"}, Case{"bench --what infer", "--size"},
        Case{"bench --what infer --size 128x128 --memory-budget 1.5X", "--memory-budget"},
        Case{"bench --what infer --size 128x128 --memory-budget -1G", "--memory-budget"},
        Case{"bench --what infer --size 128x128 --memory-budget 1..5G", "--memory-budget"},
        Case{"bench --what train-step --size 128x128 --attention-probs drop", "--attention-probs"}}) {
    const Result r = run(c.args, true);
    EXPECT_NE(r.status, 0) << c.args << "\n" << r.out;
    EXPECT_NE(r.out.find(c.flag), std::string::npos) << c.args << "\n" << r.out;
  }
}

}  // namespace
