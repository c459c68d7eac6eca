// `endodepth synth` and `endodepth rectify` end to end through the binary: outputs, exit status, messages.
#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>

#include "data/calib.h"
#include "data/datasets.h"
#include "tests/data/data_test_util.h"
#include "tests/support/cli_run.h"

#ifndef ENDODEPTH_BINARY
#error "ENDODEPTH_BINARY must name the endodepth executable"
#endif

namespace endodepth::data {
namespace {

using test::ScratchDir;

// Runs the binary with `args`; returns the exit status and the combined output.
int run(const std::string& args, std::string& output, const ScratchDir& /*dir*/) {
  const testing::CliResult r = testing::runCli(ENDODEPTH_BINARY, args);
  output = r.out;
  return r.status;
}

TEST(DataCli, SynthWritesADataset) {
  ScratchDir dir;
  std::string out;
  ASSERT_EQ(run("synth --out " + (dir / "s").string() + " --count 3 --size 96x64 --seed 4 --quiet", out, dir),
            0)
      << out;
  const auto ds = openDataset(dir / "s");
  ASSERT_EQ(ds->size(), 3u);
  EXPECT_EQ(ds->load(2).left.size(), cv::Size(96, 64));
  ASSERT_EQ(
      run("synth --kind things --out " + (dir / "th").string() + " --count 2 --size 96x64 --quiet", out, dir),
      0)
      << out;
  EXPECT_EQ(openDataset(dir / "th")->load(1).left.size(), cv::Size(96, 64));
  EXPECT_NE(run("synth --kind forest --out " + (dir / "t").string() + " --count 2", out, dir), 0);
  EXPECT_NE(run("synth --out " + (dir / "t").string() + " --count 2 --size 96by64", out, dir), 0);
  EXPECT_NE(out.find("--size must look like WxH"), std::string::npos) << out;
  EXPECT_NE(run("synth --out " + (dir / "t").string() + " --count 2 --depth-min 50 --depth-max 40", out, dir),
            0);
  EXPECT_NE(out.find("depth range"), std::string::npos) << out;
}

TEST(DataCli, RectifyErrorsNameTheFile) {
  ScratchDir dir;
  std::ofstream(dir / "c.yaml") << "%YAML:1.0\n---\nM1: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
                                   "   data: [ 1000, 0, 32, 0, 1000, 32, 0, 0, 1 ]\n";
  std::string out;
  EXPECT_EQ(run("rectify --calib " + (dir / "c.yaml").string() + " --left " + (dir / "l.png").string() +
                    " --right " + (dir / "r.png").string() + " --out " + (dir / "o").string(),
                out, dir),
            1);
  EXPECT_NE(out.find("l.png"), std::string::npos) << out;
  EXPECT_NE(out.find("not found"), std::string::npos) << out;
}

TEST(DataCliFixtures, RectifyScaredAndCheck) {
  ENDODEPTH_REQUIRE_FIXTURE(d, "scared_ds1_kf1_raw_and_rectified");
  ScratchDir dir;
  std::string out;
  ASSERT_EQ(run("rectify --calib " + (d / "endoscope_calibration.yaml").string() + " --left " +
                    (d / "raw" / "Left_Image.png").string() + " --right " +
                    (d / "raw" / "Right_Image.png").string() + " --out " + (dir / "o").string() +
                    " --crop-x 100:1180 --strict",
                out, dir),
            0)
      << out;
  EXPECT_NE(out.find("vertical offset"), std::string::npos) << out;
  const RectifiedCalib c = readCalibJson(dir / "o" / "calib.json");
  EXPECT_NEAR(c.camera.fx, 1035.033325, 1e-3);
  EXPECT_NEAR(c.camera.baseline_mm, 4.143459, 1e-5);
  EXPECT_EQ(c.P2.cols, 4);
  EXPECT_EQ(c.Q.rows, 4);
  EXPECT_TRUE(fs::is_regular_file(dir / "o" / "left.png"));
  EXPECT_TRUE(fs::is_regular_file(dir / "o" / "right.png"));
}

TEST(DataCliFixtures, RectifyStrictFailsOnScaredDataset5) {
  ENDODEPTH_REQUIRE_FIXTURE(d, "scared_ds5_kf1_toolkit");
  ScratchDir dir;
  std::string out;
  EXPECT_EQ(run("rectify --calib " + (d / "endoscope_calibration.yaml").string() + " --left " +
                    (d / "left_51.png").string() + " --right " + (d / "right_51.png").string() + " --out " +
                    (dir / "o").string() + " --strict",
                out, dir),
            1);
  EXPECT_NE(out.find("FAILED"), std::string::npos) << out;
  EXPECT_NE(out.find("endoscope_calibration.yaml"), std::string::npos) << out;
}

}  // namespace
}  // namespace endodepth::data
