// The synthetic generator: exact GT (warping the right image by the GT disparity reproduces the left image
// away from occlusions and highlights), determinism, clean/highlight pairs and masks, sparse GT, and the
// written dataset read back through the folder reader.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "data/datasets.h"
#include "data/synth.h"
#include "runtime/error.h"
#include "tests/data/data_test_util.h"

namespace endodepth::data {
namespace {

using test::ScratchDir;

SynthParams smallParams() {
  SynthParams p;
  p.width = 160;
  p.height = 128;
  p.noise_sigma = 0;
  return p;
}

struct WarpStats {
  double mean = 0, p99 = 0;          // all compared pixels, right view sampled bilinearly
  double mean_int = 0, p99_int = 0;  // pixels whose correspondence is within 0.1 px of a pixel centre
  std::size_t n = 0;
};

void summarise(std::vector<double>& e, double& mean, double& p99) {
  if (e.empty()) return;
  mean = 0;
  for (double v : e) mean += v;
  mean /= e.size();
  const auto k = static_cast<std::ptrdiff_t>(0.99 * (e.size() - 1));
  std::nth_element(e.begin(), e.begin() + k, e.end());
  p99 = e[static_cast<std::size_t>(k)];
}

// Compares left(x, y) with right(x - d(x, y) - offset, y) over non-occluded pixels with valid GT (and, when
// asked, away from highlights in either view). Strongly slanted surfaces (|dd/dx| > 0.3) are skipped: they
// are compressed in one view, where resampling a box-filtered image is not exact whatever the geometry.
WarpStats warpError(const SynthPair& p, const cv::Mat& left, const cv::Mat& right, bool exclude_highlights,
                    double offset = 0) {
  const cv::Mat k5 = cv::getStructuringElement(cv::MORPH_RECT, cv::Size(5, 5));
  cv::Mat bad = p.occlusion.clone(), hl_right;
  if (exclude_highlights) bad |= p.highlight_left;
  cv::dilate(bad, bad, k5);
  cv::dilate(p.highlight_right, hl_right, k5);
  std::vector<double> all, near_int;
  for (int y = 2; y < left.rows - 2; ++y) {
    const float* d = p.disparity_px.ptr<float>(y);
    for (int x = 2; x < left.cols - 2; ++x) {
      if (bad.at<std::uint8_t>(y, x) || !p.valid.at<std::uint8_t>(y, x)) continue;
      if (std::abs(d[x + 1] - d[x - 1]) > 0.6f) continue;
      const double xr = x - d[x] - offset;
      if (xr < 1 || xr > left.cols - 2) continue;
      const int x0 = static_cast<int>(std::floor(xr));
      const double t = xr - x0;
      if (exclude_highlights && (hl_right.at<std::uint8_t>(y, x0) || hl_right.at<std::uint8_t>(y, x0 + 1)))
        continue;
      const cv::Vec3b a = left.at<cv::Vec3b>(y, x), r0 = right.at<cv::Vec3b>(y, x0),
                      r1 = right.at<cv::Vec3b>(y, x0 + 1);
      for (int c = 0; c < 3; ++c) {
        const double e = std::abs((1 - t) * r0[c] + t * r1[c] - a[c]);
        all.push_back(e);
        if (t < 0.1 || t > 0.9) near_int.push_back(e);
      }
    }
  }
  WarpStats s;
  s.n = all.size() / 3;
  summarise(all, s.mean, s.p99);
  summarise(near_int, s.mean_int, s.p99_int);
  return s;
}

// Default size and rendering (320x256, 2x2 supersampling), no sensor noise. Measured: mean error ~0.4 grey
// levels where the correspondence falls on a pixel centre, ~0.9 with bilinear resampling (texture finer than
// a pixel); a GT off by one pixel gives ~5.
TEST(DataSynth, GroundTruthWarpsRightOntoLeft) {
  SynthParams params;
  params.noise_sigma = 0;
  for (std::size_t i = 0; i < 3; ++i) {
    const SynthPair p = renderSynthPair(params, 11, i);
    const WarpStats clean = warpError(p, p.left_clean, p.right_clean, false);
    const WarpStats spec = warpError(p, p.left, p.right, true);
    const WarpStats shifted = warpError(p, p.left_clean, p.right_clean, false, 1.0);
    SCOPED_TRACE(::testing::Message() << "pair " << i << " (" << p.scene << "): clean mean " << clean.mean
                                      << " p99 " << clean.p99 << ", on pixel centres mean " << clean.mean_int
                                      << " p99 " << clean.p99_int << "; shifted 1 px mean " << shifted.mean);
    EXPECT_GT(clean.n, 0.6 * params.width * params.height);
    EXPECT_LT(clean.mean_int, 0.8);
    EXPECT_LE(clean.p99_int, 5.0);
    EXPECT_LT(clean.mean, 1.5);
    EXPECT_LE(clean.p99, 10.0);
    EXPECT_LT(spec.mean_int, 0.8);
    EXPECT_LE(spec.p99_int, 5.0);
    EXPECT_GT(shifted.mean, 3.0 * clean.mean_int);  // the comparison is sensitive to a 1 px GT error
  }
}

TEST(DataSynth, GtIsConsistentWithTheCamera) {
  const SynthParams params = smallParams();
  const SynthPair p = renderSynthPair(params, 3, 0);
  const Camera c = params.camera();
  EXPECT_NEAR(c.fx, 1035.033325 * 160 / 1280, 1e-9);
  double mn, mx;
  cv::minMaxLoc(p.depth_mm, &mn, &mx);
  EXPECT_GT(mn, params.depth_min_mm);
  EXPECT_LT(mx, params.depth_max_mm);
  for (int y = 0; y < p.depth_mm.rows; y += 9) {
    for (int x = 0; x < p.depth_mm.cols; x += 9) {
      ASSERT_NEAR(p.disparity_px.at<float>(y, x) * p.depth_mm.at<float>(y, x), c.fx * c.baseline_mm, 1e-3);
    }
  }
  // The left border strip whose correspondences fall outside the right image is marked occluded.
  EXPECT_EQ(p.occlusion.at<std::uint8_t>(64, 0), 255);
}

TEST(DataSynth, DeterministicPerSeedAndIndex) {
  const SynthParams params = smallParams();
  SynthParams noisy = params;
  noisy.noise_sigma = 2;
  const SynthPair a = renderSynthPair(noisy, 5, 2), b = renderSynthPair(noisy, 5, 2);
  EXPECT_EQ(cv::norm(a.left, b.left, cv::NORM_INF), 0);
  EXPECT_EQ(cv::norm(a.right, b.right, cv::NORM_INF), 0);
  EXPECT_EQ(cv::norm(a.depth_mm, b.depth_mm, cv::NORM_INF), 0);
  const SynthPair c = renderSynthPair(noisy, 6, 2), d = renderSynthPair(noisy, 5, 3);
  EXPECT_GT(cv::norm(a.depth_mm, c.depth_mm, cv::NORM_INF), 1.0);
  EXPECT_GT(cv::norm(a.depth_mm, d.depth_mm, cv::NORM_INF), 1.0);
}

TEST(DataSynth, CleanAndHighlightImagesDifferOnlyByTheSpecularTerm) {
  const SynthParams params = smallParams();
  int with_highlights = 0;
  for (std::size_t i = 0; i < 4; ++i) {
    const SynthPair p = renderSynthPair(params, 1, i);
    cv::Mat diff;
    cv::absdiff(p.left, p.left_clean, diff);
    cv::Mat diff1;
    cv::cvtColor(diff, diff1, cv::COLOR_RGB2GRAY);
    // Outside the mask the specular term adds little; inside it adds at least the threshold (noise-free).
    cv::Mat outside = diff1.clone();
    outside.setTo(0, p.highlight_left);
    double mx;
    cv::minMaxLoc(outside, nullptr, &mx);
    EXPECT_LE(mx, params.highlight_threshold + 1);
    // Specular adds light, never removes it.
    cv::Mat less;
    cv::compare(p.left, p.left_clean, less, cv::CMP_LT);
    EXPECT_EQ(cv::countNonZero(less.reshape(1)), 0);
    with_highlights += cv::countNonZero(p.highlight_left) > 0;
  }
  EXPECT_GE(with_highlights, 3);
}

TEST(DataSynth, SparseGtDensity) {
  SynthParams params = smallParams();
  params.gt_density = 0.4;
  const SynthPair p = renderSynthPair(params, 2, 0);
  const double frac = static_cast<double>(cv::countNonZero(p.valid)) / p.valid.total();
  EXPECT_NEAR(frac, 0.4, 0.02);
  cv::Mat zero = p.depth_mm == 0;
  EXPECT_EQ(cv::countNonZero(zero & p.valid), 0);
  EXPECT_EQ(cv::countNonZero(zero), static_cast<int>(p.valid.total()) - cv::countNonZero(p.valid));
}

TEST(DataSynth, ParameterValidation) {
  SynthParams p;
  p.width = 8;
  ENDODEPTH_EXPECT_ERROR(p.validate(), "synth", "size");
  p = {};
  p.depth_max_mm = p.depth_min_mm;
  ENDODEPTH_EXPECT_ERROR(p.validate(), "depth range");
  p = {};
  p.gt_density = 0;
  ENDODEPTH_EXPECT_ERROR(p.validate(), "GT density");
  ScratchDir dir;
  ENDODEPTH_EXPECT_ERROR(writeSynthDataset(dir.path(), SynthParams{}, 0, 1), "count");
}

TEST(DataSynth, WritesADatasetTheFolderReaderLoads) {
  ScratchDir dir;
  SynthParams params = smallParams();
  params.noise_sigma = 2;
  std::size_t last = 0;
  writeSynthDataset(dir / "syn", params, 5, 9, 2, [&](std::size_t done, std::size_t) { last = done; });
  EXPECT_EQ(last, 5u);
  for (const char* f :
       {"calib.json", "synth.json", "left/000004.png", "right/000004.png", "left_clean/000004.png",
        "right_clean/000004.png", "highlight_left/000004.png", "highlight_right/000004.png",
        "occlusion/000004.png", "depth/000004.exr", "disparity/000004.pfm"}) {
    EXPECT_TRUE(fs::is_regular_file(dir / "syn" / f)) << f;
  }
  const auto ds = openDataset(dir / "syn");
  EXPECT_EQ(ds->kind(), "folder");
  ASSERT_EQ(ds->size(), 5u);
  const Sample s = ds->load(3);
  const SynthPair p = renderSynthPair(params, 9, 3);  // same pair, rendered again: identical
  EXPECT_EQ(cv::norm(s.left, p.left, cv::NORM_INF), 0);
  EXPECT_EQ(cv::norm(s.right_clean, p.right_clean, cv::NORM_INF), 0);
  EXPECT_EQ(cv::norm(s.highlight_left, p.highlight_left, cv::NORM_INF), 0);
  EXPECT_EQ(cv::norm(s.occlusion, p.occlusion, cv::NORM_INF), 0);
  EXPECT_EQ(cv::norm(s.depth_mm, p.depth_mm, cv::NORM_INF), 0);
  EXPECT_LT(cv::norm(s.disparity_px, p.disparity_px, cv::NORM_INF), 1e-3);
  EXPECT_NEAR(s.camera.fx, params.camera().fx, 1e-9);
  EXPECT_NEAR(s.camera.baseline_mm, params.baseline_mm, 1e-12);
}

}  // namespace
}  // namespace endodepth::data
