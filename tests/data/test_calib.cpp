// Calibration files: SCARED FileStorage YAML / toolkit JSON, calib.json, Middlebury calib.txt, Hamlyn
// intrinsics.txt, and their errors (missing keys, non-finite values, wrong shapes).
#include <gtest/gtest.h>

#include <fstream>

#include "data/calib.h"
#include "runtime/error.h"
#include "tests/data/data_test_util.h"

namespace endodepth::data {
namespace {

using test::ScratchDir;

const char* kYamlHead = "%YAML:1.0\n---\n";

std::string mat(const char* key, int rows, int cols, const std::string& data) {
  return std::string(key) + ": !!opencv-matrix\n   rows: " + std::to_string(rows) +
         "\n   cols: " + std::to_string(cols) + "\n   dt: d\n   data: [ " + data + " ]\n";
}

std::string goodYaml(const std::string& skip = "", const std::string& t_data = "-4.0, 0.0, 0.0") {
  std::string s = kYamlHead;
  if (skip != "R") s += mat("R", 3, 3, "1, 0, 0, 0, 1, 0, 0, 0, 1");
  if (skip != "T") s += mat("T", 3, 1, t_data);
  if (skip != "M1") s += mat("M1", 3, 3, "1000, 0, 640, 0, 1000, 512, 0, 0, 1");
  if (skip != "D1") s += mat("D1", 1, 5, "0, 0, 0, 0, 0");
  if (skip != "M2") s += mat("M2", 3, 3, "1000, 0, 640, 0, 1000, 512, 0, 0, 1");
  if (skip != "D2") s += mat("D2", 1, 5, "0, 0, 0, 0, 0");
  return s;
}

TEST(DataCalib, LoadsSyntheticYaml) {
  ScratchDir dir;
  std::ofstream(dir / "c.yaml") << goodYaml();
  const StereoCalib c = loadStereoCalib(dir / "c.yaml");
  EXPECT_DOUBLE_EQ(c.M1.at<double>(0, 0), 1000.0);
  EXPECT_DOUBLE_EQ(c.T.at<double>(0), -4.0);
  EXPECT_EQ(c.T.rows, 3);
}

TEST(DataCalib, MissingKeysAreNamed) {
  ScratchDir dir;
  for (const std::string key : {"R", "T", "M1", "D1", "M2", "D2"}) {
    std::ofstream(dir / "c.yaml") << goodYaml(key);
    ENDODEPTH_EXPECT_ERROR(loadStereoCalib(dir / "c.yaml"), "c.yaml", "missing calibration key",
                           "'" + key + "'");
  }
}

TEST(DataCalib, NonFiniteAndMalformedValues) {
  ScratchDir dir;
  std::ofstream(dir / "nan.yaml") << goodYaml("", "-4.0, .nan, 0.0");
  ENDODEPTH_EXPECT_ERROR(loadStereoCalib(dir / "nan.yaml"), "nan.yaml", "'T'", "non-finite");
  std::ofstream(dir / "zero.yaml") << goodYaml("", "0, 0, 0");
  ENDODEPTH_EXPECT_ERROR(loadStereoCalib(dir / "zero.yaml"), "zero.yaml", "'T'");
  std::string bad_r = goodYaml("R") + mat("R", 3, 3, "2, 0, 0, 0, 1, 0, 0, 0, 1");
  std::ofstream(dir / "r.yaml") << bad_r;
  ENDODEPTH_EXPECT_ERROR(loadStereoCalib(dir / "r.yaml"), "r.yaml", "rotation");
  std::string bad_m = goodYaml("M2") + mat("M2", 2, 2, "1, 0, 0, 1");
  std::ofstream(dir / "m.yaml") << bad_m;
  ENDODEPTH_EXPECT_ERROR(loadStereoCalib(dir / "m.yaml"), "m.yaml", "'M2'", "3x3");
  std::ofstream(dir / "junk.yaml") << "this: is: not: yaml: [";
  ENDODEPTH_EXPECT_ERROR(loadStereoCalib(dir / "junk.yaml"), "junk.yaml");
  ENDODEPTH_EXPECT_ERROR(loadStereoCalib(dir / "none.yaml"), "none.yaml", "not found");
}

TEST(DataCalib, CalibJsonRoundTripAndErrors) {
  ScratchDir dir;
  RectifiedCalib c;
  c.camera = Camera{.fx = 500,
                    .fy = 501,
                    .cx = 160,
                    .cy = 120,
                    .baseline_mm = 4.2,
                    .doffs = 1.5,
                    .width = 320,
                    .height = 240};
  c.P1 = cv::Mat::eye(3, 4, CV_64F);
  writeCalibJson(dir / "calib.json", c);
  const RectifiedCalib r = readCalibJson(dir / "calib.json");
  EXPECT_DOUBLE_EQ(r.camera.fy, 501);
  EXPECT_DOUBLE_EQ(r.camera.doffs, 1.5);
  EXPECT_EQ(r.camera.width, 320);
  EXPECT_EQ(r.P1.cols, 4);
  std::ofstream(dir / "nob.json") << R"({"fx": 1, "fy": 1, "cx": 0, "cy": 0})";
  ENDODEPTH_EXPECT_ERROR(readCalibJson(dir / "nob.json"), "nob.json", "baseline_mm");
  std::ofstream(dir / "nofx.json") << R"({"fy": 1, "cx": 0, "cy": 0, "baseline_mm": 2})";
  ENDODEPTH_EXPECT_ERROR(readCalibJson(dir / "nofx.json"), "nofx.json", "'fx'");
  std::ofstream(dir / "neg.json") << R"({"fx": 1, "fy": 1, "cx": 0, "cy": 0, "baseline_mm": -2})";
  ENDODEPTH_EXPECT_ERROR(readCalibJson(dir / "neg.json"), "neg.json", "baseline");
  std::ofstream(dir / "bad.json") << "{";
  ENDODEPTH_EXPECT_ERROR(readCalibJson(dir / "bad.json"), "bad.json", "invalid JSON");
  Camera bad = c.camera;
  bad.fx = std::numeric_limits<double>::quiet_NaN();
  ENDODEPTH_EXPECT_ERROR(bad.validate("cam"), "cam", "fx", "not finite");
}

TEST(DataCalib, MiddleburyAndHamlynText) {
  ScratchDir dir;
  std::ofstream(dir / "calib.txt") << "cam0=[999.421 0 294.182; 0 999.421 252.932; 0 0 1]\n"
                                      "cam1=[999.421 0 326.96; 0 999.421 252.932; 0 0 1]\n"
                                      "doffs=32.778\nbaseline=193.001\nwidth=741\nheight=497\nndisp=70\n";
  const Camera m = loadMiddleburyCalib(dir / "calib.txt");
  EXPECT_DOUBLE_EQ(m.fx, 999.421);
  EXPECT_DOUBLE_EQ(m.doffs, 32.778);
  EXPECT_DOUBLE_EQ(m.baseline_mm, 193.001);
  EXPECT_NEAR(m.depthFromDisparity(40.0), 193.001 * 999.421 / (40.0 + 32.778), 1e-9);
  std::ofstream(dir / "nodoffs.txt")
      << "cam0=[1 0 0; 0 1 0; 0 0 1]\ncam1=[1 0 0; 0 1 0; 0 0 1]\nbaseline=1\n";
  ENDODEPTH_EXPECT_ERROR(loadMiddleburyCalib(dir / "nodoffs.txt"), "nodoffs.txt", "'doffs'");

  std::ofstream(dir / "k33.txt") << "417.9 0 157.5\n0 417.9 132.1\n0 0 1\n";
  Camera h = loadHamlynIntrinsics(dir / "k33.txt");
  EXPECT_DOUBLE_EQ(h.fy, 417.9);
  EXPECT_DOUBLE_EQ(h.cy, 132.1);
  EXPECT_DOUBLE_EQ(h.baseline_mm, kHamlynDefaultBaselineMm);
  std::ofstream(dir / "k34.txt") << "[[383.1, 0, 155.9, 0], [0, 383.2, 124.3, 0], [0, 0, 1, 0]]";
  h = loadHamlynIntrinsics(dir / "k34.txt", 5.0);
  EXPECT_DOUBLE_EQ(h.fy, 383.2);
  EXPECT_DOUBLE_EQ(h.cy, 124.3);
  EXPECT_DOUBLE_EQ(h.baseline_mm, 5.0);
  std::ofstream(dir / "k5.txt") << "1 2 3 4 5";
  ENDODEPTH_EXPECT_ERROR(loadHamlynIntrinsics(dir / "k5.txt"), "k5.txt", "5 numbers");
  std::ofstream(dir / "knan.txt") << "nan 0 1\n0 1 1\n0 0 1";
  ENDODEPTH_EXPECT_ERROR(loadHamlynIntrinsics(dir / "knan.txt"), "knan.txt", "not finite");
}

TEST(DataCalibFixtures, ScaredYamlToolkitJsonAndJsonCalibs) {
  ENDODEPTH_REQUIRE_FIXTURE(d, "scared_ds1_kf1_raw_and_rectified");
  const StereoCalib y = loadStereoCalib(d / "endoscope_calibration.yaml");
  EXPECT_NEAR(y.M1.at<double>(0, 0), 1035.30811, 1e-3);
  EXPECT_NEAR(y.T.at<double>(0), -4.14339018, 1e-6);
  EXPECT_EQ(y.D1.total(), 5u);
  const StereoCalib j = loadStereoCalib(d / "toolkit_test_calib_ds1.json");  // K1/K2 naming, image_size
  EXPECT_LT(cv::norm(y.M1, j.M1, cv::NORM_INF), 1e-3);
  EXPECT_LT(cv::norm(y.R, j.R, cv::NORM_INF), 1e-6);
  EXPECT_EQ(j.image_size, cv::Size(1280, 1024));
  const RectifiedCalib r = readCalibJson(d / "rectified_calib.json");
  EXPECT_NEAR(r.camera.fx, 1035.033325, 1e-6);
  EXPECT_NEAR(r.camera.cx, 542.187461853, 1e-6);
  EXPECT_NEAR(r.camera.baseline_mm, 4.143459, 1e-9);
  EXPECT_EQ(r.camera.width, 1080);
  ENDODEPTH_REQUIRE_FIXTURE(sf, "sceneflow_flyingthings3d_sttr");
  const RectifiedCalib s = readCalibJson(sf / "calib.json");
  EXPECT_DOUBLE_EQ(s.camera.fx, 1050.0);
  EXPECT_DOUBLE_EQ(s.camera.baseline_mm, 1.0);
}

}  // namespace
}  // namespace endodepth::data
