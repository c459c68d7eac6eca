// SCARED keyframe sequences (data/scared_sequence.h) and their archives (data/archive.h), on sequences made
// here from synthetic pairs: the reader must give the GT it was written from, frame by frame, in and out of
// order, and name the file on every kind of damage. Also the bilateral GT filter and the minimum GT coverage
// (data/datasets.h), and `evaluate` over the sequences (per keyframe sequence and ALL, frames left out).
#include <fmt/format.h>
#include <gtest/gtest.h>

#include <fstream>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "data/archive.h"
#include "data/datasets.h"
#include "data/image_io.h"
#include "data/io_depth.h"
#include "data/scared_sequence.h"
#include "data/synth.h"
#include "eval/evaluation.h"
#include "runtime/error.h"
#include "tests/data/data_test_util.h"
#include "tests/data/scared_fixture.h"

namespace endodepth::data {
namespace {

using test::identityCalib;
using test::pointsOf;
using test::ScratchDir;

constexpr int kW = 160, kH = 128;

SynthParams params() {
  SynthParams p;
  p.width = kW;
  p.height = kH;
  p.rig = "fixed";
  p.ideal = true;
  return p;
}

struct Fixture {
  std::vector<SynthPair> pairs;
  StereoCalib calib;
};

// `frames` synthetic pairs (seed 900 + first) written as the keyframe sequence `dir`.
Fixture writeSequence(const fs::path& dir, int frames, std::uint64_t first = 0) {
  Fixture f;
  std::vector<ScaredSequenceFrame> out;
  for (int i = 0; i < frames; ++i) {
    f.pairs.push_back(renderSynthPair(params(), 900 + first, static_cast<std::size_t>(i)));
    const SynthPair& p = f.pairs.back();
    out.push_back({p.left, p.right, pointsOf(p), cv::Matx44d::eye()});
  }
  f.calib = identityCalib(f.pairs[0].camera);
  writeScaredSequence(dir, f.calib, out);
  return f;
}

double psnr(const cv::Mat& a, const cv::Mat& b) {
  return cv::PSNR(a, b);
}

void expectSameMaps(const Sample& a, const Sample& b) {
  ASSERT_EQ(a.depth_mm.size(), b.depth_mm.size());
  EXPECT_EQ(cv::norm(a.depth_mm, b.depth_mm, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(a.disparity_px, b.disparity_px, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(a.valid, b.valid, cv::NORM_INF), 0.0);
}

void truncateFile(const fs::path& p, double keep) {
  std::string bytes = readFile(p, "test");
  bytes.resize(static_cast<std::size_t>(static_cast<double>(bytes.size()) * keep));
  std::ofstream(p, std::ios::binary | std::ios::trunc) << bytes;
}

// ---------------------------------------------------------------------------------------------- archives
TEST(DataArchive, WritesAndReadsMembersInOrder) {
  ScratchDir d;
  {
    ArchiveWriter w(d / "a.tar.gz");
    w.add("x/first.json", "{\"a\": 1}");
    w.add("x/empty.bin", "");
    w.add("x/big.bin", std::string(300000, 'z'));
    w.close();
    EXPECT_EQ(w.members(), 3);
  }
  ArchiveReader r(d / "a.tar.gz", "test archive");
  ASSERT_TRUE(r.next());
  EXPECT_EQ(r.memberName(), "x/first.json");
  EXPECT_EQ(r.read(), "{\"a\": 1}");
  ASSERT_TRUE(r.next());  // a member that is not read is skipped
  EXPECT_EQ(r.memberName(), "x/empty.bin");
  ASSERT_TRUE(r.next());
  EXPECT_EQ(r.memberSize(), 300000);
  EXPECT_EQ(r.read(), std::string(300000, 'z'));
  EXPECT_FALSE(r.next());
}

TEST(DataArchive, AnUnclosedWriterLeavesNothing) {
  ScratchDir d;
  {
    ArchiveWriter w(d / "a.tar.gz");
    w.add("m", "data");
  }
  EXPECT_TRUE(fs::is_empty(d.path()));
}

TEST(DataArchive, DamageIsAnErrorNamingTheFile) {
  ScratchDir d;
  ENDODEPTH_EXPECT_ERROR(ArchiveReader(d / "missing.tar.gz", "SCARED point maps"), "SCARED point maps",
                         "missing.tar.gz");
  std::ofstream(d / "text.tar.gz") << "this is not an archive\n";
  ENDODEPTH_EXPECT_ERROR(([&] {
                           ArchiveReader r(d / "text.tar.gz", "SCARED point maps");
                           while (r.next()) {
                           }
                         }()),
                         "text.tar.gz");
  {
    ArchiveWriter w(d / "cut.tar.gz");
    cv::Mat noise(256, 256, CV_8UC3);
    cv::randu(noise, 0, 255);
    w.add("noise.bin", std::string(reinterpret_cast<const char*>(noise.data), noise.total() * 3));
    w.close();
  }
  truncateFile(d / "cut.tar.gz", 0.5);
  ENDODEPTH_EXPECT_ERROR(([&] {
                           ArchiveReader r(d / "cut.tar.gz", "SCARED point maps");
                           while (r.next()) r.read();
                         }()),
                         "cut.tar.gz", "truncated");
}

// ------------------------------------------------------------------------------------------------ reader
TEST(DataScaredSequence, GivesTheGtItWasWrittenFromFrameByFrame) {
  ScratchDir d;
  const fs::path kf = d / "dataset_1" / "keyframe_1";
  const Fixture f = writeSequence(kf, 3);
  const auto ds = openAnyDataset(d.path(), "scared-sequence");
  ASSERT_EQ(ds->size(), 3U);
  EXPECT_EQ(ds->kind(), "scared-sequence");
  EXPECT_TRUE(ds->streaming());
  EXPECT_EQ(ds->name(2), "dataset_1/keyframe_1/000002");
  for (std::size_t i = 0; i < 3; ++i) {
    const Sample s = ds->load(i);
    const SynthPair& p = f.pairs[i];
    EXPECT_EQ(s.name, ds->name(i));
    EXPECT_TRUE(s.skip.empty());
    // The same GT as the keyframe reader gives for the same point map and calibration, bit for bit.
    const fs::path one = d / fmt::format("single_{}", i);
    fs::create_directories(one);
    writeImage8(one / "Left_Image.png", p.left);
    writeImage8(one / "Right_Image.png", p.right);
    writeFloatTiff(one / "left_depth_map.tiff", pointsOf(p));
    writeStereoCalib(one / "endoscope_calibration.yaml", f.calib);
    const Sample k = loadScaredKeyframe({one / "Left_Image.png", one / "Right_Image.png",
                                         one / "endoscope_calibration.yaml", one / "left_depth_map.tiff"});
    expectSameMaps(s, k);
    EXPECT_DOUBLE_EQ(s.camera.fx, k.camera.fx);
    // An undistorted, unrotated rig rectifies to itself: the GT is the synthetic depth where both have one.
    cv::Mat both;
    cv::bitwise_and(s.valid, p.valid, both);
    EXPECT_GT(cv::countNonZero(both), 0.9 * cv::countNonZero(p.valid));
    cv::Mat diff;
    cv::absdiff(s.depth_mm, p.depth_mm, diff);
    double worst = 0;
    cv::minMaxLoc(diff, nullptr, &worst, nullptr, nullptr, both);
    EXPECT_LT(worst, 1e-3 * 200) << "frame " << i;
    // The views went through a lossy video and a rectification that is the identity up to resampling.
    EXPECT_GT(psnr(s.left, p.left), 28.0) << "frame " << i;
    EXPECT_GT(psnr(s.right, p.right), 28.0) << "frame " << i;
  }
}

TEST(DataScaredSequence, OutOfOrderLoadsGiveTheSameSamples) {
  ScratchDir d;
  writeSequence(d / "keyframe_1", 3);
  const auto ds = openAnyDataset(d / "keyframe_1", "scared-sequence");
  EXPECT_EQ(ds->name(0), "keyframe_1/000000");
  std::vector<Sample> in_order;
  for (std::size_t i = 0; i < 3; ++i) in_order.push_back(ds->load(i));
  for (std::size_t i : {2U, 0U, 1U, 1U}) {
    const Sample s = ds->load(i);
    expectSameMaps(s, in_order[i]);
    EXPECT_EQ(cv::norm(s.left, in_order[i].left, cv::NORM_INF), 0.0);
  }
}

TEST(DataScaredSequence, FindsPointMapsWhenTheArchiveIsNotInFrameOrder) {
  ScratchDir d;
  const fs::path kf = d / "keyframe_1";
  writeSequence(kf, 3);
  const auto before = openAnyDataset(kf, "scared-sequence");
  std::vector<Sample> want;
  for (std::size_t i = 0; i < 3; ++i) want.push_back(before->load(i));
  // Rewrite scene_points.tar.gz with its members in reverse order.
  std::vector<std::pair<std::string, std::string>> members;
  {
    ArchiveReader r(kf / "data" / "scene_points.tar.gz", "test");
    while (r.next()) members.emplace_back(r.memberName(), r.read());
  }
  ASSERT_EQ(members.size(), 3U);
  {
    ArchiveWriter w(kf / "data" / "scene_points.tar.gz");
    for (auto it = members.rbegin(); it != members.rend(); ++it) w.add(it->first, it->second);
    w.close();
  }
  const auto ds = openAnyDataset(kf, "scared-sequence");
  for (std::size_t i = 0; i < 3; ++i) expectSameMaps(ds->load(i), want[i]);
}

TEST(DataScaredSequence, CalibrationFromFrameDataWhenTheKeyframeHasNone) {
  ScratchDir d;
  const fs::path kf = d / "keyframe_1";
  writeSequence(kf, 2);
  const Sample with_yaml = openAnyDataset(kf, "scared-sequence")->load(1);
  fs::remove(kf / "endoscope_calibration.yaml");
  const Sample from_json = openAnyDataset(kf, "scared-sequence")->load(1);
  expectSameMaps(with_yaml, from_json);
  const ScaredFrameData fd = readScaredFrameData(kf / "data" / "frame_data.tar.gz");
  EXPECT_EQ(fd.frames, (std::vector<int>{0, 1}));
  ASSERT_FALSE(fd.calib.M1.empty());
  EXPECT_DOUBLE_EQ(fd.calib.T.at<double>(0), with_yaml.camera.baseline_mm * -1.0);
}

TEST(DataScaredSequence, StrideAutoDetectionAndTwoKeyframes) {
  ScratchDir d;
  writeSequence(d / "dataset_1" / "keyframe_1", 3);
  writeSequence(d / "dataset_1" / "keyframe_2", 2, 1);
  DatasetOptions o;
  o.frame_stride = 2;
  const auto ds = openAnyDataset(d.path(), "auto", o);  // no other layout here: the sequences
  EXPECT_EQ(ds->kind(), "scared-sequence");
  ASSERT_EQ(ds->size(), 3U);
  EXPECT_EQ(ds->name(0), "dataset_1/keyframe_1/000000");
  EXPECT_EQ(ds->name(1), "dataset_1/keyframe_1/000002");
  EXPECT_EQ(ds->name(2), "dataset_1/keyframe_2/000000");
  EXPECT_EQ(eval::sequenceOf(ds->kind(), ds->name(1), "x"), "dataset_1/keyframe_1");
}

TEST(DataScaredSequence, FramesWithTooLittleOrNoGtAreMarkedNotFailed) {
  ScratchDir d;
  const fs::path kf = d / "keyframe_1";
  std::vector<ScaredSequenceFrame> frames;
  const SynthPair p = renderSynthPair(params(), 905, 0);
  cv::Mat xyz = pointsOf(p);
  frames.push_back({p.left, p.right, xyz, cv::Matx44d::eye()});
  cv::Mat sparse = xyz.clone();  // GT on 2 % of the rows
  for (int y = 0; y < sparse.rows; ++y) {
    if (y % 50 != 0) sparse.row(y).setTo(cv::Scalar(0, 0, 0));
  }
  frames.push_back({p.left, p.right, sparse, cv::Matx44d::eye()});
  frames.push_back({p.left, p.right, cv::Mat::zeros(xyz.size(), CV_32FC3), cv::Matx44d::eye()});  // Z = 0
  writeScaredSequence(kf, identityCalib(p.camera), frames);
  DatasetOptions o;
  o.require_gt = true;
  o.min_gt_fraction = 0.05;
  const auto ds = openAnyDataset(kf, "scared-sequence", o);
  EXPECT_TRUE(ds->load(0).skip.empty());
  const Sample few = ds->load(1);
  EXPECT_NE(few.skip.find("GT covers"), std::string::npos) << few.skip;
  EXPECT_NE(few.skip.find("5.00 %"), std::string::npos) << few.skip;
  EXPECT_EQ(ds->load(2).skip, "no GT pixel in the frame");
}

TEST(DataScaredSequence, DamagedInputIsAnErrorNamingTheFile) {
  ScratchDir d;
  const fs::path kf = d / "keyframe_1";
  writeSequence(kf, 3);
  const fs::path points = kf / "data" / "scene_points.tar.gz";
  const fs::path frame_data = kf / "data" / "frame_data.tar.gz";
  {
    ScratchDir none;
    ENDODEPTH_EXPECT_ERROR(openAnyDataset(none.path(), "scared-sequence"), "no SCARED keyframe sequence");
  }
  // A truncated point archive: the frames before the cut load, the first one after it names the archive.
  const std::string whole = readFile(points, "test");
  truncateFile(points, 0.6);
  {
    const auto ds = openAnyDataset(kf, "scared-sequence");
    EXPECT_NO_THROW(ds->load(0));
    ENDODEPTH_EXPECT_ERROR(ds->load(2), "scene_points.tar.gz");
  }
  std::ofstream(points, std::ios::binary | std::ios::trunc) << whole;
  // A point map for a frame that is missing.
  {
    std::vector<std::pair<std::string, std::string>> members;
    ArchiveReader r(points, "test");
    while (r.next()) members.emplace_back(r.memberName(), r.read());
    ArchiveWriter w(points);
    w.add(members[0].first, members[0].second);
    w.close();
    const auto ds = openAnyDataset(kf, "scared-sequence");
    ENDODEPTH_EXPECT_ERROR(ds->load(1), "scene_points.tar.gz", "no point map for frame 1");
  }
  std::ofstream(points, std::ios::binary | std::ios::trunc) << whole;
  // frame_data lists a frame the video does not have.
  const std::string fd_whole = readFile(frame_data, "test");
  {
    ArchiveWriter w(frame_data);
    ArchiveReader r(frame_data, "test");
    while (r.next()) w.add(r.memberName(), r.read());
    w.add("frame_data/frame_data000007.json", "{\"camera-pose\": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}");
    w.close();
    ENDODEPTH_EXPECT_ERROR(openAnyDataset(kf, "scared-sequence"), "rgb.mp4", "frame 7");
  }
  // A member that is not JSON.
  {
    ArchiveWriter w(frame_data);
    w.add("frame_data/frame_data000000.json", "{not json");
    w.close();
    ENDODEPTH_EXPECT_ERROR(openAnyDataset(kf, "scared-sequence"), "frame_data.tar.gz",
                           "frame_data000000.json", "not valid JSON");
  }
  std::ofstream(frame_data, std::ios::binary | std::ios::trunc) << fd_whole;
  fs::remove(frame_data);
  ENDODEPTH_EXPECT_ERROR(openAnyDataset(kf, "scared-sequence"), "frame_data.tar.gz");
  // A truncated video: the frames it lacks are an error naming it.
  std::ofstream(frame_data, std::ios::binary | std::ios::trunc) << fd_whole;
  truncateFile(kf / "data" / "rgb.mp4", 0.4);
  ENDODEPTH_EXPECT_ERROR(([&] {
                           const auto ds = openAnyDataset(kf, "scared-sequence");
                           for (std::size_t i = 0; i < ds->size(); ++i) ds->load(i);
                         }()),
                         "rgb.mp4");
}

// ---------------------------------------------------------------------------------------------- GT filter
TEST(DataGtFilter, BilateralRemovesSpikesAndIsolatedPixelsAndKeepsEdges) {
  Sample s;
  const int w = 60, h = 40;
  s.left = cv::Mat::zeros(h, w, CV_8UC3);
  s.camera = Camera{500, 500, 30, 20, 5, 0, w, h};
  s.depth_mm = cv::Mat(h, w, CV_32F);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      // A tilted plane (0.3 mm per px) with a 25 mm step at x = 30: a sharp depth edge.
      s.depth_mm.at<float>(y, x) = static_cast<float>(60.0 + 0.3 * x + 0.1 * y + (x >= 30 ? 25.0 : 0.0));
    }
  }
  s.depth_mm.at<float>(10, 10) += 15.0f;  // spikes
  s.depth_mm.at<float>(25, 45) -= 6.0f;
  s.depth_mm(cv::Rect(50, 2, 9, 9)).setTo(0.0f);  // a hole with one isolated pixel in it
  s.depth_mm.at<float>(6, 54) = 90.0f;
  finishGt(s, "test", true);
  const cv::Mat before = s.depth_mm.clone();
  const std::size_t removed = filterGtBilateral(s, BilateralGtFilter{});
  EXPECT_EQ(removed, 3U);
  for (auto [y, x] : {std::pair{10, 10}, std::pair{25, 45}, std::pair{6, 54}}) {
    EXPECT_EQ(s.valid.at<std::uint8_t>(y, x), 0) << y << "," << x;
    EXPECT_EQ(s.depth_mm.at<float>(y, x), 0.0f);
    EXPECT_EQ(s.disparity_px.at<float>(y, x), 0.0f);
  }
  // Every other pixel, those along the step included, keeps its own value.
  cv::Mat kept = s.valid != 0;
  EXPECT_EQ(cv::norm(before, s.depth_mm, cv::NORM_INF, kept), 0.0);
  EXPECT_EQ(s.valid.at<std::uint8_t>(20, 29), 255);
  EXPECT_EQ(s.valid.at<std::uint8_t>(20, 30), 255);
  // Bad parameters name their flag.
  BilateralGtFilter bad;
  bad.sigma_depth = 0;
  ENDODEPTH_EXPECT_ERROR(filterGtBilateral(s, bad), "--gt-bf-sigma-depth");
  ENDODEPTH_EXPECT_ERROR(parseGtFilter("median"), "--gt-filter median");
}

// ------------------------------------------------------------------------------------------- evaluation
TEST(DataScaredSequence, EvaluatePerKeyframeSequenceAndAll) {
  ScratchDir d;
  writeSequence(d / "dataset_1" / "keyframe_1", 2);
  writeSequence(d / "dataset_1" / "keyframe_2", 2, 1);
  // keyframe_3: its second frame has no GT and is left out.
  {
    const SynthPair p = renderSynthPair(params(), 903, 0);
    writeScaredSequence(d / "dataset_1" / "keyframe_3", identityCalib(p.camera),
                        {{p.left, p.right, pointsOf(p), cv::Matx44d::eye()},
                         {p.left, p.right, cv::Mat::zeros(kH, kW, CV_32FC3), cv::Matx44d::eye()}});
  }
  DatasetOptions o;
  o.require_gt = true;
  o.min_gt_fraction = 0.05;
  const auto ds = openAnyDataset(d.path(), "scared-sequence", o);
  ASSERT_EQ(ds->size(), 6U);
  eval::SgbmPredictor sgbm;
  eval::EvalOptions eo;
  eo.max_depth = eval::defaultMaxDepth(ds->kind());
  eo.progress = false;
  const eval::EvalResult r = eval::evaluate(*ds, sgbm, eo);
  EXPECT_EQ(eo.max_depth, 150.0f);
  ASSERT_EQ(r.sequences.size(), 3U);
  EXPECT_EQ(r.sequences[0].name, "dataset_1/keyframe_1");
  EXPECT_EQ(r.sequences[2].name, "dataset_1/keyframe_3");
  EXPECT_EQ(r.sequences[0].frames, 2);
  EXPECT_EQ(r.sequences[2].frames, 1);
  EXPECT_EQ(r.frames.size(), 5U);
  ASSERT_EQ(r.skipped.size(), 1U);
  EXPECT_EQ(r.skipped[0].name, "dataset_1/keyframe_3/000001");
  EXPECT_EQ(r.skipped[0].index, 5U);
  // ALL is the pixel-weighted merge of the sequences.
  std::int64_t count = 0;
  double abs_sum = 0;
  for (const auto& q : r.sequences) {
    count += q.depth.count;
    abs_sum += q.depth.mae() * static_cast<double>(q.depth.count);
  }
  EXPECT_EQ(r.all.depth.count, count);
  EXPECT_NEAR(r.all.depth.mae(), abs_sum / static_cast<double>(count), 1e-9 * r.all.depth.mae());
  const std::string table = eval::formatTable(r);
  EXPECT_NE(table.find("KF1"), std::string::npos) << table;
  EXPECT_NE(table.find("KF3"), std::string::npos) << table;
}

}  // namespace
}  // namespace endodepth::data
