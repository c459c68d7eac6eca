// `endodepth loss` as a user runs it: JSON fields and values against the PyTorch reference (1e-4 relative on
// the losses, 1e-3 relative (max |error| / max |gradient|) on the --grad image), PFM / EXR (channel Z or Y) /
// 16-bit PNG inputs, and clear errors with a non-zero exit.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <string>

#include "data/io_depth.h"
#include "tests/support/cli_run.h"
#include "tests/support/compare.h"
#include "tests/support/fixtures.h"

#ifndef ENDODEPTH_BINARY
#define ENDODEPTH_BINARY "endodepth"
#endif

namespace fs = std::filesystem;

namespace endodepth {
namespace {

constexpr const char* kFix = "oploss.safetensors";

using Result = testing::CliResult;

// stdout (the JSON) and stderr apart.
Result run(const std::string& args, const fs::path& /*dir*/) {
  return testing::runCli(ENDODEPTH_BINARY, args, "", true);
}

class LossCli : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("endodepth_loss_cli_" + std::to_string(::getpid()));
    fs::create_directories(dir_);
    const Shape s = testing::fixtureShape(kFix, "op_a.pred");  // [1, H, W]
    H_ = static_cast<int>(s[1]);
    W_ = static_cast<int>(s[2]);
    pred_ = mat("op_a.pred");
    gt_ = mat("op_a.gt");
    data::writePfm(dir_ / "pred.pfm", pred_);
    data::writePfm(dir_ / "gt.pfm", gt_);
    const auto k = testing::fixtureValues(kFix, "op_a.K");
    intr_ = fmt(k[0]) + "," + fmt(k[1]) + "," + fmt(k[2]) + "," + fmt(k[3]);
  }
  void TearDown() override { fs::remove_all(dir_); }

  static std::string fmt(float v) {
    char b[64];
    std::snprintf(b, sizeof b, "%.9g", v);
    return b;
  }
  cv::Mat mat(const std::string& name) const {
    const auto v = testing::fixtureValues(kFix, name);
    return cv::Mat(H_, W_, CV_32FC1, const_cast<float*>(v.data())).clone();
  }
  std::string path(const std::string& f) const { return (dir_ / f).string(); }

  void expectReference(const nlohmann::json& j) const {
    for (const char* k : {"p2p", "n2n", "op"}) {
      ASSERT_TRUE(j.contains(k)) << k;
      const double e = testing::fixtureValues(kFix, std::string("op_a.") + k)[0];
      EXPECT_LT(std::fabs(j[k].get<double>() - e), 1e-4 * std::fabs(e)) << k << " " << j[k] << " vs " << e;
    }
    const auto cnt = testing::fixtureValues(kFix, "op_a.counts");
    EXPECT_EQ(j["valid_pixels"].get<std::int64_t>(), static_cast<std::int64_t>(cnt[0]));
    EXPECT_EQ(j["valid_normals"].get<std::int64_t>(), static_cast<std::int64_t>(cnt[1]));
  }

  fs::path dir_;
  int H_ = 0, W_ = 0;
  cv::Mat pred_, gt_;
  std::string intr_;
};

TEST_F(LossCli, JsonAndGradientMatchPyTorch) {
  for (const char* ext : {".pfm", ".exr"}) {
    const std::string grad = path(std::string("grad") + ext);
    const Result r = run("loss --pred " + path("pred.pfm") + " --gt " + path("gt.pfm") + " --intrinsics " +
                             intr_ + " --grad " + grad,
                         dir_);
    ASSERT_EQ(r.status, 0) << r.err;
    const auto j = nlohmann::json::parse(r.out);
    expectReference(j);
    for (const char* k : {"alpha1", "alpha2", "beta", "n2n_alignment", "n2n_smoothness", "normal_pairs"})
      EXPECT_TRUE(j.contains(k)) << k;
    const cv::Mat g = data::readFloatMap(grad);
    ASSERT_EQ(g.rows, H_);
    ASSERT_EQ(g.cols, W_);
    const std::vector<float> gv(g.ptr<float>(), g.ptr<float>() + g.total());
    const double e =
        testing::maxRelativeError(gv, testing::toDouble(testing::fixtureValues(kFix, "op_a.grad_op")));
    EXPECT_LT(e, 1e-3) << ext;
    std::printf("endodepth loss vs PyTorch (%s gradient): max relative gradient error %.3g\n", ext, e);
  }
}

TEST_F(LossCli, WeightsChangeTheResult) {
  const Result r = run("loss --pred " + path("pred.pfm") + " --gt " + path("gt.pfm") + " --intrinsics " +
                           intr_ + " --alpha1 0.5 --alpha2 2 --beta 0.3",
                       dir_);
  ASSERT_EQ(r.status, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_NEAR(j["op"].get<double>(), 0.5 * j["p2p"].get<double>() + 2.0 * j["n2n"].get<double>(), 1e-5);
  EXPECT_NEAR(j["n2n"].get<double>(),
              j["n2n_alignment"].get<double>() + 0.3 * j["n2n_smoothness"].get<double>(), 1e-6);
}

TEST_F(LossCli, ExrChannelYOrZAndPng16) {
  // EXR with channel Z (our writer) and with channel Y (as OpenCV writes a one-channel EXR).
  data::writeExr(dir_ / "gt_z.exr", gt_);
  Result r =
      run("loss --pred " + path("pred.pfm") + " --gt " + path("gt_z.exr") + " --intrinsics " + intr_, dir_);
  ASSERT_EQ(r.status, 0) << r.err;
  expectReference(nlohmann::json::parse(r.out));
  ::setenv("OPENCV_IO_ENABLE_OPENEXR", "1", 1);
  bool wrote = false;
  try {
    wrote = cv::imwrite(path("pred_y.exr"), pred_, {cv::IMWRITE_EXR_TYPE, cv::IMWRITE_EXR_TYPE_FLOAT});
  } catch (const cv::Exception&) {
    wrote = false;
  }
  if (wrote) {
    r = run("loss --pred " + path("pred_y.exr") + " --gt " + path("gt.pfm") + " --intrinsics " + intr_, dir_);
    ASSERT_EQ(r.status, 0) << r.err;
    expectReference(nlohmann::json::parse(r.out));
  } else {
    std::printf("OpenCV cannot write EXR here: the channel-Y case is not exercised\n");
  }
  // 16-bit PNG, value / S = mm: a smooth plane quantised at S = 256 against itself gives p2p 0.
  cv::Mat d(20, 24, CV_32FC1);
  for (int y = 0; y < d.rows; ++y)
    for (int x = 0; x < d.cols; ++x) d.at<float>(y, x) = 60.0f + 0.5f * x + 0.25f * y;
  data::writePng16(dir_ / "d.png", d, 256.0);
  r = run("loss --pred " + path("d.png") + " --gt " + path("d.png") +
              " --depth-scale 256 --intrinsics 30,30,12,10",
          dir_);
  ASSERT_EQ(r.status, 0) << r.err;
  auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["p2p"].get<double>(), 0.0);
  EXPECT_EQ(j["valid_pixels"].get<int>(), 20 * 24);
  EXPECT_NEAR(j["n2n_alignment"].get<double>(), 0.0, 1e-6);
  // The same PNG read as PFM values times 1/256: pred shifted by 1 mm in the PFM gives p2p > 0 and the PNG's
  // scale is honoured (without --depth-scale the depths are 256x larger and the p2p against the PFM is huge).
  data::writePfm(dir_ / "d.pfm", d);
  r = run("loss --pred " + path("d.png") + " --gt " + path("d.pfm") +
              " --depth-scale 256 --intrinsics 30,30,12,10",
          dir_);
  ASSERT_EQ(r.status, 0) << r.err;
  j = nlohmann::json::parse(r.out);
  EXPECT_LT(j["p2p"].get<double>(), 0.01) << "quantisation at 1/256 mm only";
}

TEST_F(LossCli, ClearErrorsAndNonZeroExit) {
  cv::Mat small(H_ - 1, W_, CV_32FC1, cv::Scalar(50.0f));
  data::writePfm(dir_ / "small.pfm", small);
  {
    std::FILE* f = std::fopen(path("junk.pfm").c_str(), "w");
    std::fputs("this is not a PFM file", f);
    std::fclose(f);
  }
  struct Case {
    std::string args, message;
  };
  const std::string base = "loss --pred " + path("pred.pfm") + " --gt ";
  const std::vector<Case> cases = {
      {base + path("small.pfm") + " --intrinsics " + intr_, "size mismatch"},
      {base + path("missing.pfm") + " --intrinsics " + intr_, "missing.pfm"},
      {base + path("junk.pfm") + " --intrinsics " + intr_, "junk.pfm"},
      {base + path("gt.pfm") + " --intrinsics nan,30,10,10", "fx must be finite and > 0"},
      {base + path("gt.pfm") + " --intrinsics 30,inf,10,10", "fy must be finite and > 0"},
      {base + path("gt.pfm") + " --intrinsics 0,30,10,10", "fx must be finite and > 0"},
      {base + path("gt.pfm") + " --intrinsics -30,30,10,10", "fx must be finite and > 0"},
      {base + path("gt.pfm") + " --intrinsics 30,30,10", "expected 4"},
      {base + path("gt.pfm") + " --intrinsics 30,abc,10,10", "'abc' is not a number"},
      {base + path("gt.pfm") + " --intrinsics " + intr_ + " --grad " + path("g.png"), "PFM or EXR"},
  };
  for (const Case& c : cases) {
    const Result r = run(c.args, dir_);
    EXPECT_NE(r.status, 0) << c.args;
    EXPECT_NE(r.err.find(c.message), std::string::npos) << c.args << "\n" << r.err;
    EXPECT_TRUE(r.out.empty()) << "no JSON on failure: " << r.out;
  }
  EXPECT_NE(run("loss --gt " + path("gt.pfm") + " --intrinsics " + intr_, dir_).status, 0)
      << "--pred is required";
}

}  // namespace
}  // namespace endodepth
