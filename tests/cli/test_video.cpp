// `endodepth video` (cli/cmd_video.cpp) and the stereo video input (data/stereo_video.h), on fixtures made
// here from the synthetic generator: a top-bottom MPEG-4 video, two image folders with a calib.json. Checks
// the number of frames written, the stated colour scale against the per-frame depth, the summary, a broken
// frame (the frames before it kept, exit status 1), a truncated video and bad flags. Uses the shipped
// weights.
#include <fmt/format.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <utility>
#include <vector>

#include "data/calib.h"
#include "data/image_io.h"
#include "data/io_depth.h"
#include "data/stereo_video.h"
#include "data/synth.h"
#include "data/visualize.h"
#include "runtime/error.h"
#include "tests/support/cli_run.h"
#include "tests/support/fixtures.h"

#ifndef ENDODEPTH_BINARY
#define ENDODEPTH_BINARY "endodepth"
#endif

namespace endodepth {
namespace {

namespace fs = std::filesystem;
constexpr int kH = 128, kW = 160, kFrames = 4;

testing::CliResult run(const std::string& args) {
  return testing::runCli(ENDODEPTH_BINARY, args, "", true);
}

// Four consecutive synthetic pairs, written as a top-bottom video and as two image folders with a calib.json.
class VideoFixture : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = fs::temp_directory_path() / ("endodepth_video_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_ / "left");
    fs::create_directories(dir_ / "right");
    data::SynthParams p;
    p.width = kW;
    p.height = kH;
    p.rig = "fixed";
    p.validate();
    data::VideoFileWriter tb(dir_ / "tb.mp4", 10.0, cv::Size(kW, 2 * kH));
    for (int i = 0; i < kFrames; ++i) {
      const data::SynthPair s = data::renderSynthPair(p, 77, static_cast<std::size_t>(i));
      cv::Mat stacked;
      cv::vconcat(s.left, s.right, stacked);
      tb.write(stacked);
      data::writeImage8(dir_ / "left" / fmt::format("{:06d}.png", i), s.left);
      data::writeImage8(dir_ / "right" / fmt::format("{:06d}.png", i), s.right);
    }
    tb.close();
    data::RectifiedCalib c;
    c.camera = p.camera();
    data::writeCalibJson(dir_ / "calib.json", c);
  }
  static void TearDownTestSuite() { fs::remove_all(dir_); }
  static std::string at(const std::string& name) { return (dir_ / name).string(); }
  static nlohmann::json summary(const std::string& out) {
    return nlohmann::json::parse(testing::readFileBytes(dir_ / out / "summary.json"));
  }
  static fs::path dir_;
};
fs::path VideoFixture::dir_;

TEST_F(VideoFixture, TopBottomVideoWithoutCalibrationShowsDisparity) {
  EXPECT_EQ(data::countVideoFrames(dir_ / "tb.mp4"), kFrames);
  const auto r = run("video --left " + at("tb.mp4") + " --layout top-bottom --frames 3 --out " + at("o_tb"));
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_NE(r.err.find("frame 3/3"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("ETA"), std::string::npos) << r.err;
  const nlohmann::json j = summary("o_tb");
  EXPECT_EQ(j["frames"], 3);
  EXPECT_DOUBLE_EQ(j["fps"].get<double>(), 10.0);
  EXPECT_EQ(j["width"], kW);
  EXPECT_EQ(j["height"], kH);
  EXPECT_EQ(j["input_frames"], kFrames);
  EXPECT_EQ(j["shows"], "disparity");
  EXPECT_EQ(j["calibration"], "none");
  EXPECT_TRUE(j.contains("scale_min_px") && j.contains("disparity_max_px")) << j.dump();
  EXPECT_FALSE(j.contains("depth_min_mm"));
  EXPECT_EQ(data::countVideoFrames(dir_ / "o_tb" / "depth.mp4"), 3);
}

TEST_F(VideoFixture, FoldersWithCalibrationWriteDepthAtTheStatedScale) {
  const auto r =
      run("video --left " + at("left") + " --right " + at("right") + " --layout folders --calib " +
          at("calib.json") +
          " --start 1 --stride 2 --fps 5 --exr --ply --fill-occluded --cloud-video --out " + at("o_f"));
  ASSERT_EQ(r.status, 0) << r.err;
  const nlohmann::json j = summary("o_f");
  EXPECT_EQ(j["frames"], 2) << "frames 1 and 3";
  EXPECT_DOUBLE_EQ(j["fps"].get<double>(), 2.5);
  EXPECT_EQ(j["shows"], "depth");
  EXPECT_EQ(j["calibration"], "rectified");
  for (const char* f : {"000001_depth.exr", "000003_depth.exr", "000001.ply", "000003.ply"})
    EXPECT_TRUE(fs::exists(dir_ / "o_f" / "frames" / f)) << f;
  EXPECT_FALSE(fs::exists(dir_ / "o_f" / "frames" / "000002_depth.exr"));
  const double lo = j["scale_min_mm"], hi = j["scale_max_mm"];
  EXPECT_GT(hi, lo);
  EXPECT_GE(j["depth_min_mm"].get<double>(), 1.0);
  EXPECT_GT(j["depth_max_mm"].get<double>(), j["depth_min_mm"].get<double>());
  // preview.png is the first depth map coloured at the stated scale with its colour bar, exactly (with
  // --fill-occluded every pixel is shown); the video's first frame is that picture through lossy MPEG-4.
  const cv::Mat depth = data::readExr(dir_ / "o_f" / "frames" / "000001_depth.exr");
  const cv::Mat want =
      data::colourDepthWithScale(depth, {static_cast<float>(lo), static_cast<float>(hi)}, "depth mm");
  const cv::Mat preview = data::readRgb8(dir_ / "o_f" / "preview.png");
  ASSERT_EQ(preview.size(), want.size());
  EXPECT_EQ(cv::norm(preview, want, cv::NORM_INF), 0.0);
  cv::Mat first;
  ASSERT_EQ(data::countVideoFrames(dir_ / "o_f" / "depth.mp4", &first), 2);
  ASSERT_EQ(first.size(), want.size());
  cv::Mat diff;
  cv::absdiff(first, want, diff);
  const cv::Scalar mean = cv::mean(diff);
  std::printf("depth.mp4 frame 0 vs preview.png: mean |difference| %.2f %.2f %.2f grey levels\n", mean[0],
              mean[1], mean[2]);
  const double err = (mean[0] + mean[1] + mean[2]) / 3.0;
  EXPECT_LT(err, 10.0) << mean;
  // The same frame against the map at another scale differs far more: the check tells scales apart.
  cv::absdiff(
      first,
      data::colourDepthWithScale(depth, {static_cast<float>(lo), static_cast<float>(1.5 * hi)}, "depth mm"),
      diff);
  const cv::Scalar other = cv::mean(diff);
  std::printf("against a 1.5x wider scale: %.2f %.2f %.2f\n", other[0], other[1], other[2]);
  EXPECT_GT((other[0] + other[1] + other[2]) / 3.0, 2.0 * err) << other;
  // cloud.mp4: one picture per frame; its first (cloud_preview.png, lossless) is the device rendering of the
  // first frame's cloud, which the host reference (data::renderPointCloud, double precision; the orbit's yaw
  // is 0 at the first frame, the pitch -20 degrees) draws the same on nearly every pixel.
  EXPECT_EQ(data::countVideoFrames(dir_ / "o_f" / "cloud.mp4"), 2);
  const nlohmann::json orbit = j.at("orbit");
  EXPECT_EQ(orbit["pitch_deg"], -20.0);
  const cv::Mat cloud = data::readRgb8(dir_ / "o_f" / "cloud_preview.png");
  const cv::Mat host = data::renderPointCloud(depth, cv::Mat(), data::readRgb8(dir_ / "left" / "000001.png"),
                                              data::readCalibJson(dir_ / "calib.json").camera, 0.0, -20.0);
  ASSERT_EQ(cloud.size(), host.size());
  cv::Mat same;
  cv::compare(cloud.reshape(1), host.reshape(1), same, cv::CMP_EQ);
  EXPECT_GE(cv::countNonZero(same) / static_cast<double>(same.total()), 0.99);
  EXPECT_GT(cv::countNonZero(cloud.reshape(1) != 40), static_cast<int>(cloud.total()))
      << "the cloud covers much of the picture";
}

TEST_F(VideoFixture, ABrokenFrameStopsTheRunAndKeepsTheFramesBeforeIt) {
  fs::create_directories(dir_ / "bl");
  fs::create_directories(dir_ / "br");
  for (int i = 0; i < kFrames; ++i) {
    const std::string n = fmt::format("{:06d}.png", i);
    fs::copy_file(dir_ / "left" / n, dir_ / "bl" / n, fs::copy_options::overwrite_existing);
    fs::copy_file(dir_ / "right" / n, dir_ / "br" / n, fs::copy_options::overwrite_existing);
  }
  std::ofstream(dir_ / "bl" / "000002.png", std::ios::binary | std::ios::trunc) << "not a png";
  const auto r =
      run("video --left " + at("bl") + " --right " + at("br") + " --layout folders --out " + at("o_b"));
  EXPECT_EQ(r.status, 1) << r.err;
  EXPECT_NE(r.err.find("000002.png"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("the 2 frames before it are in"), std::string::npos) << r.err;
  const nlohmann::json j = summary("o_b");
  EXPECT_EQ(j["frames"], 2);
  EXPECT_EQ(j["stopped"]["after_frames"], 2);
  EXPECT_EQ(data::countVideoFrames(dir_ / "o_b" / "depth.mp4"), 2);
}

TEST_F(VideoFixture, ATruncatedVideoIsAClearError) {
  const std::string bytes = testing::readFileBytes(dir_ / "tb.mp4");
  std::ofstream(dir_ / "cut.mp4", std::ios::binary) << bytes.substr(0, bytes.size() / 2);
  const auto r = run("video --left " + at("cut.mp4") + " --out " + at("o_cut"));
  EXPECT_EQ(r.status, 1) << r.err;
  EXPECT_NE(r.err.find("cut.mp4"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir_ / "o_cut" / "summary.json"));
}

// `render` draws a PLY the way infer draws points_view.png (the device splats against the host picture), and
// refuses files that are not endodepth's PLYs.
TEST_F(VideoFixture, RenderDrawsAPlyAsInfersPointsView) {
  auto r = run("infer --left " + at("left/000002.png") + " --right " + at("right/000002.png") + " --calib " +
               at("calib.json") + " --out " + at("o_inf"));
  ASSERT_EQ(r.status, 0) << r.err;
  r = run("render --ply " + at("o_inf/points.ply") + " --calib " + at("calib.json") + " --out " +
          at("r.png"));
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_GT(nlohmann::json::parse(r.out)["points"].get<int>(), kW * kH / 2) << r.out;
  const cv::Mat dev = data::readRgb8(dir_ / "r.png"),
                host = data::readRgb8(dir_ / "o_inf" / "points_view.png");
  ASSERT_EQ(dev.size(), host.size());
  cv::Mat same;
  cv::compare(dev.reshape(1), host.reshape(1), same, cv::CMP_EQ);
  EXPECT_GE(cv::countNonZero(same) / static_cast<double>(same.total()), 0.99);
  // Other angles, sizes and colours change the picture.
  r = run("render --ply " + at("o_inf/points.ply") + " --calib " + at("calib.json") + " --out " +
          at("r2.png") + " --yaw -30 --size 100x120 --point-size 3 --background 0,0,255");
  ASSERT_EQ(r.status, 0) << r.err;
  const cv::Mat r2 = data::readRgb8(dir_ / "r2.png");
  EXPECT_EQ(r2.size(), cv::Size(120, 100));
  EXPECT_EQ(r2.at<cv::Vec3b>(0, 0), cv::Vec3b(0, 0, 255)) << "a corner shows the background";
  // Not a PLY, a truncated one, the output over the input.
  const std::string ply = testing::readFileBytes(dir_ / "o_inf" / "points.ply");
  std::ofstream(dir_ / "cut.ply", std::ios::binary) << ply.substr(0, ply.size() - 7);
  for (const auto& [args, want] : std::vector<std::pair<std::string, std::string>>{
           {"--ply " + at("calib.json"), "not a PLY file"},
           {"--ply " + at("cut.ply"), "vertices need"},
           {"--ply " + at("o_inf/points.ply") + " --background red", "--background 'red'"}}) {
    r = run("render " + args + " --calib " + at("calib.json") + " --out " + at("r3.png"));
    EXPECT_EQ(r.status, 1) << args << "\n" << r.err;
    EXPECT_NE(r.err.find(want), std::string::npos) << args << "\n" << r.err;
  }
  r = run("render --ply " + at("o_inf/points.ply") + " --calib " + at("calib.json") + " --out " +
          at("o_inf/points.ply"));
  EXPECT_EQ(r.status, 1);
  EXPECT_EQ(testing::readFileBytes(dir_ / "o_inf" / "points.ply"), ply) << "the input is untouched";
}

TEST_F(VideoFixture, BadFlagsNameTheFlag) {
  struct Case {
    std::string args, want;
  };
  const std::string tb = " --left " + at("tb.mp4") + " --out " + at("o_bad");
  for (const Case& c :
       {Case{"video --layout diagonal" + tb, "--layout diagonal"},
        Case{"video --layout two-files" + tb, "needs --right"},
        Case{"video --right " + at("tb.mp4") + tb, "takes both views from --left"},
        Case{"video --stride 0" + tb, "--stride 0"},
        Case{"video --depth-range 5:1" + tb, "--depth-range '5:1'"},
        Case{"video --start 99" + tb, "--start 99"}, Case{"video --ply" + tb, "--ply needs --calib"},
        Case{"video --cloud-video" + tb, "--cloud-video needs --calib"},
        Case{"video --background 1,2 --calib " + at("calib.json") + tb, "--background '1,2'"},
        Case{"video --calib " + at("tb.mp4") + tb, "neither a raw stereo calibration"},
        Case{"video --left " + at("nope.mp4") + " --out " + at("o_bad"), "nope.mp4"}}) {
    const auto r = run(c.args);
    EXPECT_EQ(r.status, 1) << c.args << "\n" << r.err;
    EXPECT_NE(r.err.find(c.want), std::string::npos) << c.args << "\n" << r.err;
  }
  EXPECT_FALSE(fs::exists(dir_ / "o_bad"));
}

}  // namespace
}  // namespace endodepth
