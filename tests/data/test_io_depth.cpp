// Depth/disparity and image I/O: round trips of every format, the real PFM fixtures, and bad input.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <opencv2/imgcodecs.hpp>

#include "data/image_io.h"
#include "data/io_depth.h"
#include "runtime/error.h"
#include "tests/data/data_test_util.h"

namespace endodepth::data {
namespace {

using test::ScratchDir;

cv::Mat rampMap(int w, int h, int ch) {
  cv::Mat m(h, w, CV_MAKETYPE(CV_32F, ch));
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      for (int c = 0; c < ch; ++c) m.ptr<float>(y)[x * ch + c] = 10.5f + x * 0.25f + y * 3.0f + c * 100.0f;
    }
  }
  return m;
}

double maxAbsDiff(const cv::Mat& a, const cv::Mat& b) {
  return cv::norm(a, b, cv::NORM_INF);
}

TEST(DataIo, PfmRoundTripOneAndThreeChannels) {
  ScratchDir dir;
  for (int ch : {1, 3}) {
    const cv::Mat m = rampMap(37, 23, ch);
    const auto p = dir / ("m" + std::to_string(ch) + ".pfm");
    writePfm(p, m);
    const cv::Mat r = readPfm(p);
    ASSERT_EQ(r.type(), m.type());
    EXPECT_EQ(maxAbsDiff(m, r), 0.0);
  }
  // Row order: PFM stores bottom-up, the first row in memory is the top row.
  const cv::Mat r = readPfm(dir / "m1.pfm");
  EXPECT_FLOAT_EQ(r.at<float>(0, 0), 10.5f);
}

TEST(DataIo, PfmBigEndianAndInfinity) {
  ScratchDir dir;
  // A 2x1 big-endian file with an infinite value.
  std::string bytes = "Pf\n2 1\n1.0\n";
  const float vals[2] = {1.5f, std::numeric_limits<float>::infinity()};
  for (float v : vals) {
    std::uint32_t u;
    std::memcpy(&u, &v, 4);
    u = __builtin_bswap32(u);
    bytes.append(reinterpret_cast<const char*>(&u), 4);
  }
  std::ofstream(dir / "be.pfm", std::ios::binary) << bytes;
  const cv::Mat r = readPfm(dir / "be.pfm");
  EXPECT_FLOAT_EQ(r.at<float>(0, 0), 1.5f);
  EXPECT_TRUE(std::isinf(r.at<float>(0, 1)));
  cv::Mat s = r.clone();
  EXPECT_EQ(sanitizeInvalid(s), 1u);
  EXPECT_EQ(s.at<float>(0, 1), 0.0f);
}

TEST(DataIo, PfmBadInput) {
  ScratchDir dir;
  ENDODEPTH_EXPECT_ERROR(readPfm(dir / "missing.pfm"), "missing.pfm", "not found");
  std::ofstream(dir / "bad.pfm", std::ios::binary) << "P6\n2 2\n255\n";
  ENDODEPTH_EXPECT_ERROR(readPfm(dir / "bad.pfm"), "bad.pfm", "not a PFM");
  std::ofstream(dir / "short.pfm", std::ios::binary) << "Pf\n4 4\n-1\nabcd";
  ENDODEPTH_EXPECT_ERROR(readPfm(dir / "short.pfm"), "short.pfm", "truncated");
}

TEST(DataIo, ExrRoundTrip) {
  ScratchDir dir;
  const cv::Mat m = rampMap(41, 17, 1);
  writeExr(dir / "d.exr", m);
  EXPECT_EQ(maxAbsDiff(m, readExr(dir / "d.exr")), 0.0);
  EXPECT_EQ(maxAbsDiff(m, readFloatMap(dir / "d.exr")), 0.0);
  ENDODEPTH_EXPECT_ERROR(writeExr(dir / "x.exr", rampMap(4, 4, 3)), "x.exr", "CV_32FC1");
  std::ofstream(dir / "junk.exr") << "not an exr";
  ENDODEPTH_EXPECT_ERROR(readExr(dir / "junk.exr"), "junk.exr");
}

TEST(DataIo, FloatTiffRoundTripIsLosslessAndKeepsChannelOrder) {
  ScratchDir dir;
  for (int ch : {1, 3}) {
    const cv::Mat m = rampMap(19, 11, ch);
    const auto p = dir / ("t" + std::to_string(ch) + ".tiff");
    writeFloatTiff(p, m);
    const cv::Mat r = readFloatTiff(p);
    ASSERT_EQ(r.type(), m.type());
    EXPECT_EQ(maxAbsDiff(m, r), 0.0) << ch << " channel(s)";
  }
  // Channel 0 (X) is the smallest in rampMap, so a BGR swap would show.
  const cv::Mat r = readFloatTiff(dir / "t3.tiff");
  EXPECT_FLOAT_EQ(r.at<cv::Vec3f>(0, 0)[0], 10.5f);
  EXPECT_FLOAT_EQ(r.at<cv::Vec3f>(0, 0)[2], 210.5f);
  ENDODEPTH_EXPECT_ERROR(readFloatMap(dir / "t3.tiff"), "t3.tiff", "single-channel");
}

TEST(DataIo, Png16WithScale) {
  ScratchDir dir;
  cv::Mat m = rampMap(13, 7, 1);
  m.at<float>(0, 0) = std::numeric_limits<float>::quiet_NaN();
  m.at<float>(1, 1) = -3.0f;
  writePng16(dir / "d.png", m, 256.0);
  const cv::Mat r = readPng16(dir / "d.png", 256.0);
  EXPECT_EQ(r.at<float>(0, 0), 0.0f);
  EXPECT_EQ(r.at<float>(1, 1), 0.0f);
  EXPECT_NEAR(r.at<float>(3, 5), m.at<float>(3, 5), 0.5 / 256.0);
  ENDODEPTH_EXPECT_ERROR(writePng16(dir / "big.png", cv::Mat(2, 2, CV_32F, cv::Scalar(1000.0f)), 256.0),
                         "big.png", "16 bits");
  writeImage8(dir / "rgb.png", cv::Mat(4, 4, CV_8UC3, cv::Scalar(1, 2, 3)));
  ENDODEPTH_EXPECT_ERROR(readPng16(dir / "rgb.png", 1.0), "rgb.png", "channels");
  writeImage8(dir / "g8.png", cv::Mat(4, 4, CV_8UC1, cv::Scalar(7)));
  ENDODEPTH_EXPECT_ERROR(readPng16(dir / "g8.png", 1.0), "g8.png", "16-bit");
}

TEST(DataIo, AtomicWriteLeavesNoTemporaryFiles) {
  ScratchDir dir;
  writeImage8(dir / "a.png", cv::Mat(8, 8, CV_8UC3, cv::Scalar(10, 20, 30)));
  writePfm(dir / "a.pfm", rampMap(8, 8, 1));
  writeExr(dir / "a.exr", rampMap(8, 8, 1));
  int n = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir.path())) {
    EXPECT_NE(e.path().filename().string()[0], '.') << "left-over temporary " << e.path();
    ++n;
  }
  EXPECT_EQ(n, 3);
  // A failing write (unknown extension for the encoder) leaves nothing behind either.
  EXPECT_THROW(writeImage8(dir / "a.unknownext", cv::Mat(8, 8, CV_8UC1, cv::Scalar(1))), Error);
  n = 0;
  for ([[maybe_unused]] const auto& e : std::filesystem::directory_iterator(dir.path())) ++n;
  EXPECT_EQ(n, 3);
}

TEST(DataIo, RgbReaderConvertsAndRejects) {
  ScratchDir dir;
  // OpenCV writes BGR; (B=1, G=2, R=3) in the file must read as RGB (3, 2, 1).
  cv::imwrite((dir / "bgr.png").string(), cv::Mat(4, 4, CV_8UC3, cv::Scalar(1, 2, 3)));
  const cv::Mat rgb = readRgb8(dir / "bgr.png");
  EXPECT_EQ(rgb.at<cv::Vec3b>(0, 0), cv::Vec3b(3, 2, 1));
  cv::imwrite((dir / "rgba.png").string(), cv::Mat(4, 4, CV_8UC4, cv::Scalar(1, 2, 3, 255)));
  EXPECT_EQ(readRgb8(dir / "rgba.png").channels(), 3);
  cv::imwrite((dir / "gray.png").string(), cv::Mat(4, 4, CV_8UC1, cv::Scalar(9)));
  ENDODEPTH_EXPECT_ERROR(readRgb8(dir / "gray.png", "left image"), "left image", "gray.png", "1 channel");
  EXPECT_EQ(readRgb8(dir / "gray.png", "x", true).channels(), 3);
  ENDODEPTH_EXPECT_ERROR(readRgb8(dir / "none.png", "right image"), "right image", "none.png", "not found");
  std::ofstream(dir / "junk.png") << "junk";
  ENDODEPTH_EXPECT_ERROR(readRgb8(dir / "junk.png"), "junk.png", "cannot decode");
}

TEST(DataIoFixtures, MiddleburyAndSceneFlowPfm) {
  ENDODEPTH_REQUIRE_FIXTURE(mb, "middlebury2014_motorcycle_Q_sttr");
  cv::Mat d = readPfm(mb / "disp0GT.pfm");
  ASSERT_EQ(d.size(), cv::Size(741, 497));
  cv::Mat s = d.clone();
  const double frac = static_cast<double>(sanitizeInvalid(s)) / s.total();
  EXPECT_NEAR(frac, 0.979, 0.002);  // README: 97.9 % finite
  double mn, mx;
  cv::minMaxLoc(s, &mn, &mx);
  EXPECT_NEAR(mx, 62.9, 0.05);  // README: max 62.9 px
  ENDODEPTH_REQUIRE_FIXTURE(sf, "sceneflow_flyingthings3d_sttr");
  cv::Mat f = readPfm(sf / "disparity" / "left" / "A-0032-0006.pfm");
  ASSERT_EQ(f.size(), cv::Size(960, 540));
  if (f.channels() == 3) cv::extractChannel(f, f, 0);
  cv::minMaxLoc(f, &mn, &mx);
  EXPECT_NEAR(mn, 1.2, 0.05);  // README: 1.2 .. 130.4 px
  EXPECT_NEAR(mx, 130.4, 0.05);
}

}  // namespace
}  // namespace endodepth::data
