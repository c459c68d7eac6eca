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
  p.kind = SynthKind::Endo;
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
  params.kind = SynthKind::Endo;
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

void expectCleanAndHighlightPairs(const SynthParams& params) {
  SCOPED_TRACE(synthKindName(params.kind));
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

SynthParams raycastParams(SynthKind kind, int w = 160, int h = 128);

TEST(DataSynth, CleanAndHighlightImagesDifferOnlyByTheSpecularTerm) {
  expectCleanAndHighlightPairs(smallParams());
  expectCleanAndHighlightPairs(raycastParams(SynthKind::Laparoscopy));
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
  p.kind = SynthKind::Endo;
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

// ------------------------------------------------------------------------------------------------ ray-cast kinds

SynthParams raycastParams(SynthKind kind, int w, int h) {
  SynthParams p;
  p.kind = kind;
  p.width = w;
  p.height = h;
  p.ideal = true;  // no noise, no per-view photometric differences, no blur, haze, vignetting, compression
  return p;
}

// Pixels whose 3x3 neighbourhood lies on one surface patch (disparity within 0.3 px of the centre's): away from
// depth edges, where an edge pixel mixes two surfaces in different proportions in the two views.
cv::Mat interior(const SynthPair& p) {
  cv::Mat in(p.valid.size(), CV_8U, cv::Scalar(0));
  for (int y = 1; y < in.rows - 1; ++y) {
    for (int x = 1; x < in.cols - 1; ++x) {
      const float d = p.disparity_px.at<float>(y, x);
      bool ok = d > 0;
      for (int j = -1; j <= 1 && ok; ++j) {
        for (int i = -1; i <= 1 && ok; ++i) ok = std::abs(p.disparity_px.at<float>(y + j, x + i) - d) < 0.3f;
      }
      in.at<std::uint8_t>(y, x) = ok ? 255 : 0;
    }
  }
  return in;
}

struct Warp {
  double median = 0, mean = 0;
  std::size_t n = 0;
};

// |left(x, y) - right(x - d(x, y) - offset, y)| (bilinear, per channel) on non-occluded interior pixels.
Warp warpClean(const SynthPair& p, double offset = 0) {
  const cv::Mat in = interior(p);
  std::vector<double> e;
  for (int y = 0; y < p.left_clean.rows; ++y) {
    for (int x = 0; x < p.left_clean.cols; ++x) {
      if (!in.at<std::uint8_t>(y, x) || p.occlusion.at<std::uint8_t>(y, x)) continue;
      const double xr = x - p.disparity_px.at<float>(y, x) - offset;
      if (xr < 0 || xr > p.left_clean.cols - 2) continue;
      const int x0 = static_cast<int>(std::floor(xr));
      const double t = xr - x0;
      const cv::Vec3b a = p.left_clean.at<cv::Vec3b>(y, x), r0 = p.right_clean.at<cv::Vec3b>(y, x0),
                      r1 = p.right_clean.at<cv::Vec3b>(y, x0 + 1);
      for (int c = 0; c < 3; ++c) e.push_back(std::abs((1 - t) * r0[c] + t * r1[c] - a[c]));
    }
  }
  Warp w;
  w.n = e.size() / 3;
  if (e.empty()) return w;
  for (double v : e) w.mean += v;
  w.mean /= e.size();
  std::nth_element(e.begin(), e.begin() + static_cast<std::ptrdiff_t>(e.size() / 2), e.end());
  w.median = e[e.size() / 2];
  return w;
}

// Both views are ray cast against the same analytic scene and textures are functions of the 3-D point, so the
// right clean image warped by the GT disparity reproduces the left clean image (bilinear resampling of
// sub-pixel texture is the only difference); a 1 px GT error is clearly visible.
void expectExactGt(SynthKind kind, std::uint64_t seed) {
  const SynthParams params = raycastParams(kind);
  for (std::size_t i = 0; i < 3; ++i) {
    const SynthPair p = renderSynthPair(params, seed, i);
    const Warp w = warpClean(p), shifted = warpClean(p, 1.0);
    SCOPED_TRACE(::testing::Message()
                 << p.scene << " pair " << i << ": median " << w.median << " mean " << w.mean << " on " << w.n
                 << " px; shifted 1 px: median " << shifted.median << " mean " << shifted.mean);
    EXPECT_GT(w.n, 0.3 * params.width * params.height);
    EXPECT_LE(w.median, 1.0);
    EXPECT_LT(w.mean,
              kind == SynthKind::Things ? 4.0 : 2.0);  // things: hard-edged textures (checkers, cells)
    EXPECT_GT(shifted.mean, 2.0 * w.mean);
  }
}

TEST(DataSynth, ThingsGroundTruthWarpsRightOntoLeft) {
  expectExactGt(SynthKind::Things, 11);
}

TEST(DataSynth, LaparoscopyGroundTruthWarpsRightOntoLeft) {
  expectExactGt(SynthKind::Laparoscopy, 11);
}

// Occlusion from the z-buffer agrees with the right view's own GT: a visible left pixel lands on the same
// surface point in the right view (the right disparity there equals its own); a hidden one lands on something
// nearer (larger right disparity).
void expectConsistentOcclusion(SynthKind kind) {
  const SynthParams params = raycastParams(kind);
  for (std::size_t i = 0; i < 3; ++i) {
    const SynthPair p = renderSynthPair(params, 4, i);
    ASSERT_FALSE(p.disparity_right_px.empty());
    const cv::Mat in = interior(p);
    std::size_t vis = 0, vis_ok = 0, hid = 0, hid_ok = 0;
    for (int y = 0; y < p.valid.rows; ++y) {
      for (int x = 0; x < p.valid.cols; ++x) {
        if (!in.at<std::uint8_t>(y, x)) continue;
        const float d = p.disparity_px.at<float>(y, x);
        const double xr = x - d;
        if (xr < 1 || xr > p.valid.cols - 2) continue;
        const int x0 = static_cast<int>(std::floor(xr));
        const float r0 = p.disparity_right_px.at<float>(y, x0),
                    r1 = p.disparity_right_px.at<float>(y, x0 + 1);
        if (std::abs(r0 - r1) > 0.3f) continue;  // at a depth edge of the right view
        const double dr = r0 + (xr - x0) * (r1 - r0);
        if (p.occlusion.at<std::uint8_t>(y, x)) {
          ++hid;
          hid_ok += dr > d + 1e-3;  // something nearer
        } else {
          ++vis;
          vis_ok += std::abs(dr - d) < 0.05;
        }
      }
    }
    SCOPED_TRACE(::testing::Message() << p.scene << " pair " << i << ": visible " << vis_ok << "/" << vis
                                      << ", hidden " << hid_ok << "/" << hid);
    EXPECT_GE(vis_ok, 0.995 * vis);
    EXPECT_GE(hid_ok, 0.99 * hid);
    // The left border strip whose correspondences fall outside the right image is occluded.
    EXPECT_EQ(p.occlusion.at<std::uint8_t>(p.valid.rows / 2, 0), 255);
  }
}

TEST(DataSynth, ThingsOcclusionIsTheRightViewsZBuffer) {
  expectConsistentOcclusion(SynthKind::Things);
}

TEST(DataSynth, LaparoscopyOcclusionIsTheRightViewsZBuffer) {
  expectConsistentOcclusion(SynthKind::Laparoscopy);
}

// Disparities reach about a third of the width and never exceed it; every pixel has GT (the backdrop).
TEST(DataSynth, ThingsDisparityRangeReachesAThirdOfTheWidth) {
  const SynthParams params = raycastParams(SynthKind::Things);
  const double cap = params.things_disparity_max * params.width;
  double top = 0;
  for (std::size_t i = 0; i < 8; ++i) {
    const SynthPair p = renderSynthPair(params, 7, i);
    double mn, mx;
    cv::minMaxLoc(p.disparity_px, &mn, &mx);
    EXPECT_GT(mn, 0.0);
    EXPECT_LE(mx, cap + 1e-3);
    EXPECT_EQ(cv::countNonZero(p.valid), static_cast<int>(p.valid.total()));
    top = std::max(top, mx);
    const Camera& c = p.camera;
    EXPECT_NEAR(p.disparity_px.at<float>(5, 7) * p.depth_mm.at<float>(5, 7), c.fx * c.baseline_mm, 1e-2);
  }
  EXPECT_GE(top, 0.85 * cap);
}

// Tissue lies in [depth_min, depth_max]; instruments come as near as 0.6 depth_min. The rig is drawn around
// SCARED's (f = 1035 px at 1280 px wide, B 4.2-5.5 mm) or Hamlyn's (f = 0.89 width, B 5.29 mm).
TEST(DataSynth, LaparoscopyDepthRangeAndRig) {
  SynthParams params = raycastParams(SynthKind::Laparoscopy);
  for (int instruments : {0, 2}) {
    params.instruments_max = instruments;
    for (std::size_t i = 0; i < 4; ++i) {
      const SynthPair p = renderSynthPair(params, 3, i);
      EXPECT_EQ(cv::countNonZero(p.valid), static_cast<int>(p.valid.total()));
      double mn, mx;
      cv::minMaxLoc(p.depth_mm, &mn, &mx);
      EXPECT_GE(mn, (instruments ? 0.6 : 1.0) * params.depth_min_mm - 1e-3);
      EXPECT_LE(mx, params.depth_max_mm + 1e-3);
      const double f = p.camera.fx * 1280.0 / params.width, B = p.camera.baseline_mm;
      const bool scared = f > 0.95 * 1035.03 - 1e-6 && f < 1.05 * 1035.03 + 1e-6 && B >= 4.2 && B <= 5.5;
      const double fh = p.camera.fx / params.width;
      const bool hamlyn = fh >= 0.89 * 0.92 - 1e-9 && fh <= 0.89 * 1.08 + 1e-9 && std::abs(B - 5.2864) < 0.27;
      EXPECT_TRUE(scared || hamlyn) << "f " << p.camera.fx << " B " << B;
      EXPECT_NEAR(p.disparity_px.at<float>(9, 9) * p.depth_mm.at<float>(9, 9), p.camera.fx * B, 1e-2);
    }
  }
}

// An instrument's silhouette is a one-pixel depth step: across its border the tissue behind is farther.
TEST(DataSynth, LaparoscopyInstrumentsHaveSharpDepthEdges) {
  const SynthParams params = raycastParams(SynthKind::Laparoscopy);
  int with = 0;
  std::vector<double> steps;  // relative depth step (tissue / instrument - 1) across each border pixel pair
  for (std::size_t i = 0; i < 8; ++i) {
    const SynthPair p = renderSynthPair(params, 5, i);
    if (cv::countNonZero(p.instrument) == 0) continue;
    ++with;
    for (int y = 0; y < p.valid.rows; ++y) {
      for (int x = 0; x + 1 < p.valid.cols; ++x) {
        const bool a = p.instrument.at<std::uint8_t>(y, x), b = p.instrument.at<std::uint8_t>(y, x + 1);
        if (a == b) continue;
        const float zi = p.depth_mm.at<float>(y, a ? x : x + 1), zt = p.depth_mm.at<float>(y, a ? x + 1 : x);
        steps.push_back(zt / zi - 1.0);
      }
    }
  }
  ASSERT_FALSE(steps.empty());
  std::sort(steps.begin(), steps.end());
  const double q25 = steps[steps.size() / 4], median = steps[steps.size() / 2];
  SCOPED_TRACE(::testing::Message() << with << " pairs with instruments; " << steps.size()
                                    << " border pixel pairs, relative depth step: 25 % quantile " << q25
                                    << ", median " << median);
  EXPECT_GE(with, 3);
  EXPECT_GT(q25, 0.03);  // three quarters of the border steps by more than 3 % of the depth within one pixel
  EXPECT_GT(median, 0.2);  // half of them by more than 20 %
}

// Same (seed, index) -> the same bytes; another index -> another scene; the written dataset does not depend on
// the thread count (full camera effects, noise and compression included) and loads with the per-pair rig.
TEST(DataSynth, RaycastKindsAreDeterministicAndThreadIndependent) {
  for (SynthKind kind : {SynthKind::Things, SynthKind::Laparoscopy}) {
    SynthParams params = raycastParams(kind, 96, 64);
    params.ideal = false;
    const SynthPair a = renderSynthPair(params, 5, 2), b = renderSynthPair(params, 5, 2),
                    c = renderSynthPair(params, 5, 3);
    for (const auto& [x, y] : {std::pair{&a.left, &b.left},
                               {&a.right, &b.right},
                               {&a.left_clean, &b.left_clean},
                               {&a.highlight_right, &b.highlight_right},
                               {&a.occlusion, &b.occlusion}}) {
      EXPECT_EQ(cv::norm(*x, *y, cv::NORM_INF), 0);
    }
    EXPECT_EQ(cv::norm(a.depth_mm, b.depth_mm, cv::NORM_INF), 0);
    EXPECT_GT(cv::norm(a.depth_mm, c.depth_mm, cv::NORM_INF), 1.0);
    ScratchDir dir;
    writeSynthDataset(dir / "t1", params, 4, 8, 1);
    writeSynthDataset(dir / "t2", params, 4, 8, 2);
    const auto d1 = openDataset(dir / "t1"), d2 = openDataset(dir / "t2");
    ASSERT_EQ(d2->size(), 4u);
    for (std::size_t i = 0; i < 4; ++i) {
      const Sample s1 = d1->load(i), s2 = d2->load(i);
      EXPECT_EQ(cv::norm(s1.left, s2.left, cv::NORM_INF), 0);
      EXPECT_EQ(cv::norm(s1.right_clean, s2.right_clean, cv::NORM_INF), 0);
      EXPECT_EQ(cv::norm(s1.depth_mm, s2.depth_mm, cv::NORM_INF), 0);
      const SynthPair p = renderSynthPair(params, 8, i);
      EXPECT_EQ(cv::norm(s2.right, p.right, cv::NORM_INF), 0);
      EXPECT_NEAR(s2.camera.fx, p.camera.fx, 1e-9);
      EXPECT_NEAR(s2.camera.baseline_mm, p.camera.baseline_mm, 1e-9);
    }
    EXPECT_EQ(fs::is_regular_file(dir / "t1" / "calib" / "000003.json"), kind == SynthKind::Laparoscopy);
    EXPECT_TRUE(fs::is_regular_file(dir / "t1" / "disparity_right" / "000003.pfm"));
  }
}

TEST(DataSynth, KindNames) {
  for (SynthKind k :
       {SynthKind::Endo, SynthKind::Wall, SynthKind::Tube, SynthKind::Things, SynthKind::Laparoscopy})
    EXPECT_EQ(parseSynthKind(synthKindName(k)), k);
  ENDODEPTH_EXPECT_ERROR(parseSynthKind("forest"), "unknown kind");
  SynthParams p;
  EXPECT_EQ(p.kind, SynthKind::Laparoscopy);
  p.kind = SynthKind::Wall;
  EXPECT_EQ(renderSynthPair(p, 1, 0).scene, "wall");
  p.kind = SynthKind::Tube;
  EXPECT_EQ(renderSynthPair(p, 1, 0).scene, "tube");
  p.rig = "zoom";
  ENDODEPTH_EXPECT_ERROR(p.validate(), "rig");
  p = {};
  p.things_disparity_max = 0.8;
  ENDODEPTH_EXPECT_ERROR(p.validate(), "things disparity");
  p = {};
  p.instruments_max = 9;
  ENDODEPTH_EXPECT_ERROR(p.validate(), "instruments");
}

}  // namespace
}  // namespace endodepth::data
