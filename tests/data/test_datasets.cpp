// Dataset readers: the real Middlebury / SceneFlow / SCARED fixtures, generated Hamlyn and folder layouts,
// auto detection, and bad input (missing files, size mismatch, wrong channel count, all-invalid GT).
#include <gtest/gtest.h>

#include <fstream>
#include <opencv2/imgcodecs.hpp>

#include "data/datasets.h"
#include "data/image_io.h"
#include "data/io_depth.h"
#include "runtime/error.h"
#include "tests/data/data_test_util.h"

namespace endodepth::data {
namespace {

using test::ScratchDir;

cv::Mat noiseImage(int w, int h, int seed) {
  cv::Mat m(h, w, CV_8UC3);
  cv::RNG rng(static_cast<std::uint64_t>(seed));
  rng.fill(m, cv::RNG::UNIFORM, 0, 256);
  return m;
}

// A two-frame Hamlyn-style sequence: rectified07/{image01,image02,depth01}/000000000N.png, intrinsics.txt.
fs::path makeHamlyn(const ScratchDir& dir) {
  const fs::path seq = dir / "rectified07";
  for (const char* d : {"image01", "image02", "depth01"}) fs::create_directories(seq / d);
  std::ofstream(seq / "intrinsics.txt") << "383.19 0 155.9 0\n0 383.19 124.3 0\n0 0 1 0\n";
  for (int i = 0; i < 2; ++i) {
    const std::string stem = "000000000" + std::to_string(i);
    writeImage8(seq / "image01" / (stem + ".jpg"), noiseImage(64, 48, i));
    writeImage8(seq / "image02" / (stem + ".jpg"), noiseImage(64, 48, 10 + i));
    cv::Mat depth(48, 64, CV_32F, cv::Scalar(50.0f + i));
    depth(cv::Rect(0, 0, 8, 8)).setTo(0);
    writePng16(seq / "depth01" / (stem + ".png"), depth, 1.0);
  }
  return seq;
}

TEST(DataDatasets, HamlynLayout) {
  ScratchDir dir;
  const fs::path seq = makeHamlyn(dir);
  const auto ds = openDataset(seq);
  EXPECT_EQ(ds->kind(), "hamlyn");
  ASSERT_EQ(ds->size(), 2u);
  const Sample s = ds->load(1);
  EXPECT_EQ(s.name, "rectified07/0000000001");
  EXPECT_EQ(s.left.size(), cv::Size(64, 48));
  EXPECT_DOUBLE_EQ(s.camera.fx, 383.19);
  EXPECT_DOUBLE_EQ(s.camera.baseline_mm, kHamlynDefaultBaselineMm);
  EXPECT_EQ(s.valid.at<std::uint8_t>(0, 0), 0);
  EXPECT_EQ(s.valid.at<std::uint8_t>(20, 20), 255);
  EXPECT_FLOAT_EQ(s.depth_mm.at<float>(20, 20), 51.0f);
  EXPECT_NEAR(s.disparity_px.at<float>(20, 20), 383.19 * kHamlynDefaultBaselineMm / 51.0, 1e-3);
  // Nested rectifiedNN/rectifiedNN layout and an explicit baseline.
  fs::create_directories(dir / "outer");
  fs::rename(seq, dir / "outer" / "rectified07");
  fs::rename(dir / "outer", dir / "rectified07");
  DatasetOptions o;
  o.hamlyn_baseline_mm = 5.0;
  const auto nested = openDataset(dir / "rectified07", "hamlyn", o);
  EXPECT_DOUBLE_EQ(nested->load(0).camera.baseline_mm, 5.0);
}

// A split file over two sequences (one nested rectifiedNN/rectifiedNN, one flat): only the frames it names, in its
// order, a frame named for both sides once, each with its own sequence's intrinsics; bad lines name file and line.
TEST(DataDatasets, HamlynSplitFile) {
  ScratchDir dir;
  const fs::path root = dir / "hamlyn";
  fs::create_directories(root / "rectified07");
  fs::rename(makeHamlyn(dir), root / "rectified07" / "rectified07");  // nested
  ScratchDir other;
  fs::rename(makeHamlyn(other), root / "rectified09");  // flat
  std::ofstream(root / "rectified09" / "intrinsics.txt") << "400 0 31.5\n0 400 23.5\n0 0 1\n";
  const fs::path split = dir / "test_files.txt";
  std::ofstream(split)
      << "rectified09 1 l\nrectified09 1 r\n\n# comment\nrectified07/rectified07/image01 0 l\n"
         "rectified07 1\n";
  DatasetOptions o;
  o.hamlyn_split = split;
  const auto ds = openDataset(root, "auto", o);
  EXPECT_EQ(ds->kind(), "hamlyn");
  ASSERT_EQ(ds->size(), 3u);
  EXPECT_EQ(ds->name(0), "rectified09/0000000001");
  EXPECT_EQ(ds->name(1), "rectified07/0000000000");
  EXPECT_EQ(ds->name(2), "rectified07/0000000001");
  const Sample s0 = ds->load(0), s1 = ds->load(1);
  EXPECT_DOUBLE_EQ(s0.camera.fx, 400.0);
  EXPECT_DOUBLE_EQ(s1.camera.fx, 383.19);
  EXPECT_FLOAT_EQ(s0.depth_mm.at<float>(20, 20), 51.0f);
  EXPECT_FLOAT_EQ(s1.depth_mm.at<float>(20, 20), 50.0f);
  const auto fails = [&](const std::string& text, const std::string& want) {
    std::ofstream(split, std::ios::trunc) << text;
    ENDODEPTH_EXPECT_ERROR(openDataset(root, "hamlyn", o), "test_files.txt:", want);
  };
  fails("rectified09\n", "no frame index");
  fails("rectified09 x l\n", "frame index 'x'");
  fails("rectified09 1 left\n", "side 'left'");
  fails("rectified09 1 l extra\n", "unexpected 'extra'");
  fails("rectified09 1\nrectified11 3 l\n", "test_files.txt:2");
  fails("rectified09 7 l\n", "0000000007");
  std::ofstream(split, std::ios::trunc) << "# nothing\n";
  ENDODEPTH_EXPECT_ERROR(openDataset(root, "hamlyn", o), "test_files.txt", "names no frame");
  ENDODEPTH_EXPECT_ERROR(openDataset(root, "folder", o), "--split", "for --dataset hamlyn");
}

TEST(DataDatasets, FolderLayoutAndBadInput) {
  ScratchDir dir;
  const fs::path root = dir / "set";
  for (const char* d : {"left", "right", "depth"}) fs::create_directories(root / d);
  RectifiedCalib c;
  c.camera =
      Camera{.fx = 100, .fy = 100, .cx = 31.5, .cy = 23.5, .baseline_mm = 4, .width = 64, .height = 48};
  writeCalibJson(root / "calib.json", c);
  writeImage8(root / "left" / "a.png", noiseImage(64, 48, 1));
  writeImage8(root / "right" / "a.png", noiseImage(64, 48, 2));
  writeExr(root / "depth" / "a.exr", cv::Mat(48, 64, CV_32F, cv::Scalar(40.0f)));
  auto ds = openDataset(root);
  EXPECT_EQ(ds->kind(), "folder");
  Sample s = ds->load(0);
  EXPECT_FLOAT_EQ(s.disparity_px.at<float>(5, 5), 10.0f);  // 100 * 4 / 40

  // All-invalid GT.
  writeExr(root / "depth" / "a.exr", cv::Mat(48, 64, CV_32F, cv::Scalar(0.0f)));
  ENDODEPTH_EXPECT_ERROR(ds->load(0), "a.exr", "no valid pixel");
  cv::Mat nan_depth(48, 64, CV_32F, cv::Scalar(std::numeric_limits<float>::quiet_NaN()));
  writeExr(root / "depth" / "a.exr", nan_depth);
  ENDODEPTH_EXPECT_ERROR(ds->load(0), "a.exr", "no valid pixel");
  // GT of the wrong size.
  writeExr(root / "depth" / "a.exr", cv::Mat(40, 64, CV_32F, cv::Scalar(40.0f)));
  ENDODEPTH_EXPECT_ERROR(ds->load(0), "size mismatch", "a.exr");
  fs::remove(root / "depth" / "a.exr");
  // Size mismatch between the views.
  writeImage8(root / "right" / "a.png", noiseImage(60, 48, 2));
  ENDODEPTH_EXPECT_ERROR(ds->load(0), "size mismatch", "left image", "right image", "60x48");
  // Wrong channel count.
  writeImage8(root / "right" / "a.png", cv::Mat(48, 64, CV_8UC1, cv::Scalar(3)));
  ENDODEPTH_EXPECT_ERROR(ds->load(0), "right image", "1 channel");
  // Missing right view.
  fs::remove(root / "right" / "a.png");
  ENDODEPTH_EXPECT_ERROR(ds->load(0), "no right image", "a.png");
  // No GT is fine unless it is required.
  writeImage8(root / "right" / "a.png", noiseImage(64, 48, 2));
  EXPECT_FALSE(ds->load(0).hasGt());
  DatasetOptions req;
  req.require_gt = true;
  ENDODEPTH_EXPECT_ERROR(openDataset(root, "folder", req)->load(0), "no ground truth");
  // Missing calibration and unknown layouts.
  fs::remove(root / "calib.json");
  ENDODEPTH_EXPECT_ERROR(openDataset(root, "folder"), "calib.json", "not found");
  ENDODEPTH_EXPECT_ERROR(openDataset(dir / "nowhere"), "nowhere");
  fs::create_directories(dir / "empty");
  ENDODEPTH_EXPECT_ERROR(openDataset(dir / "empty"), "not a known dataset layout");
  ENDODEPTH_EXPECT_ERROR(openDataset(root, "kitti"), "unknown dataset kind 'kitti'");
}

TEST(DataDatasetsFixtures, Middlebury) {
  ENDODEPTH_REQUIRE_FIXTURE(d, "middlebury2014_motorcycle_Q_sttr");
  const auto ds = openDataset(d);
  EXPECT_EQ(ds->kind(), "middlebury");
  const Sample s = ds->load(0);
  EXPECT_EQ(s.left.size(), cv::Size(741, 497));
  EXPECT_DOUBLE_EQ(s.camera.doffs, 32.778);
  const double frac = static_cast<double>(cv::countNonZero(s.valid)) / s.valid.total();
  EXPECT_NEAR(frac, 0.979, 0.002);
  // README: Z_mm = 193.001 * 999.421 / (d + 32.778), at every valid pixel.
  int checked = 0;
  for (int y = 0; y < s.valid.rows; y += 7) {
    for (int x = 0; x < s.valid.cols; x += 7) {
      if (!s.valid.at<std::uint8_t>(y, x)) continue;
      const double dd = s.disparity_px.at<float>(y, x);
      ASSERT_NEAR(s.depth_mm.at<float>(y, x), 193.001 * 999.421 / (dd + 32.778), 1e-2);
      ++checked;
    }
  }
  EXPECT_GT(checked, 5000);
  EXPECT_GT(cv::countNonZero(s.occlusion), 0);
}

TEST(DataDatasetsFixtures, SceneFlow) {
  ENDODEPTH_REQUIRE_FIXTURE(d, "sceneflow_flyingthings3d_sttr");
  const auto ds = openDataset(d);
  EXPECT_EQ(ds->kind(), "sceneflow");
  ASSERT_EQ(ds->size(), 1u);
  const Sample s = ds->load(0);
  EXPECT_EQ(s.name, "A-0032-0006");
  EXPECT_EQ(s.left.size(), cv::Size(960, 540));
  EXPECT_EQ(cv::countNonZero(s.valid), static_cast<int>(s.valid.total()));  // dense, positive disparity
  double mn, mx;
  cv::minMaxLoc(s.disparity_px, &mn, &mx);
  EXPECT_NEAR(mn, 1.2, 0.05);
  EXPECT_NEAR(mx, 130.4, 0.05);
  // Depth in scene units: 1050 * 1.0 / d.
  EXPECT_NEAR(s.depth_mm.at<float>(100, 100), 1050.0 / s.disparity_px.at<float>(100, 100), 1e-3);
  ASSERT_FALSE(s.occlusion.empty());
  EXPECT_GT(cv::countNonZero(s.occlusion), 0);
  EXPECT_LT(cv::countNonZero(s.occlusion), static_cast<int>(s.occlusion.total() / 4));
}

TEST(DataDatasetsFixtures, ScaredKeyframeFolder) {
  ENDODEPTH_REQUIRE_FIXTURE(d, "scared_ds1_kf1_raw_and_rectified");
  // The standard SCARED keyframe layout, assembled from links to the fixture (no GT in this fixture).
  ScratchDir dir;
  const fs::path kf = dir / "dataset_1" / "keyframe_1";
  fs::create_directories(kf);
  fs::create_symlink(d / "raw" / "Left_Image.png", kf / "Left_Image.png");
  fs::create_symlink(d / "raw" / "Right_Image.png", kf / "Right_Image.png");
  fs::create_symlink(d / "endoscope_calibration.yaml", kf / "endoscope_calibration.yaml");
  DatasetOptions o;
  o.rectify.crop_x0 = 100;
  o.rectify.crop_x1 = 1180;
  const auto ds = openDataset(dir.path(), "auto", o);
  EXPECT_EQ(ds->kind(), "scared");
  ASSERT_EQ(ds->size(), 1u);
  EXPECT_EQ(ds->name(0), "dataset_1/keyframe_1");
  const Sample s = ds->load(0);
  EXPECT_EQ(s.left.size(), cv::Size(1080, 1024));
  EXPECT_FALSE(s.hasGt());
  EXPECT_NEAR(s.camera.fx * s.camera.baseline_mm, 4288.618, 1e-2);  // rectified_calib.json
  // A corrupt calibration names the file.
  fs::remove(kf / "endoscope_calibration.yaml");
  std::ofstream(kf / "endoscope_calibration.yaml") << "%YAML:1.0\n---\nM1: 3\n";
  ENDODEPTH_EXPECT_ERROR(ds->load(0), "endoscope_calibration.yaml");
}

}  // namespace
}  // namespace endodepth::data
