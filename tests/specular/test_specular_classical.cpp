// Classical highlight detection + inpainting (specular/classical.h) on synthetic pairs rendered with and without the
// specular term (data/synth.h): detection IoU against the generator's highlight masks, and PSNR inside those masks
// of the restored image against the clean one, compared with the untouched input.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <opencv2/imgproc.hpp>

#include "data/synth.h"
#include "runtime/error.h"
#include "specular/classical.h"

namespace endodepth {
namespace {

using specular::HighlightParams;

struct Figures {
  double iou = 0, psnr_input = 0, psnr_restored = 0;
};

// Pools IoU (intersection and union summed) and PSNR (squared errors summed) over `count` left and right views.
Figures evaluate(int count, int w, int h, std::uint64_t seed, const HighlightParams& params = {}) {
  data::SynthParams sp;
  sp.kind = data::SynthKind::Endo;
  sp.width = w;
  sp.height = h;
  double inter = 0, uni = 0, sse_in = 0, sse_out = 0, n = 0;
  for (int i = 0; i < count; ++i) {
    const data::SynthPair pr = data::renderSynthPair(sp, seed, static_cast<std::size_t>(i));
    for (int v = 0; v < 2; ++v) {
      const cv::Mat& img = v == 0 ? pr.left : pr.right;
      const cv::Mat& clean = v == 0 ? pr.left_clean : pr.right_clean;
      const cv::Mat& gt = v == 0 ? pr.highlight_left : pr.highlight_right;
      cv::Mat mask;
      const cv::Mat out = specular::removeHighlightsClassical(img, params, &mask);
      inter += cv::countNonZero(mask & gt);
      uni += cv::countNonZero(mask | gt);
      double s = 0, c = 0;
      specular::squaredErrorInMask(img, clean, gt, s, c);
      sse_in += s;
      n += c;
      specular::squaredErrorInMask(out, clean, gt, s, c);
      sse_out += s;
    }
  }
  Figures f;
  f.iou = uni > 0 ? inter / uni : 1.0;
  f.psnr_input = 10 * std::log10(255.0 * 255.0 * n / sse_in);
  f.psnr_restored = 10 * std::log10(255.0 * 255.0 * n / sse_out);
  return f;
}

// Stated margins: the untouched input has IoU 0 (no detection); the detector must reach 0.30. Inpainting must
// raise the PSNR inside the true highlight masks by at least 2 dB over the input.
TEST(SpecularClassical, DetectsAndRestoresSyntheticHighlights) {
  const Figures f = evaluate(6, 160, 128, 11);
  std::printf("[classical] 12 views 160x128: IoU %.3f, PSNR in masks: input %.2f dB, restored %.2f dB\n",
              f.iou, f.psnr_input, f.psnr_restored);
  EXPECT_GE(f.iou, 0.30);
  EXPECT_GE(f.psnr_restored, f.psnr_input + 2.0);
}

TEST(SpecularClassical, CleanImageHasFewDetections) {
  data::SynthParams sp;
  sp.kind = data::SynthKind::Endo;
  sp.width = 160;
  sp.height = 128;
  const data::SynthPair pr = data::renderSynthPair(sp, 5, 0);
  const cv::Mat mask = specular::detectHighlights(pr.left_clean);
  EXPECT_LT(cv::countNonZero(mask), static_cast<int>(0.06 * static_cast<double>(mask.total())));
}

TEST(SpecularClassical, NoHighlightLeavesImageUntouched) {
  cv::Mat flat(40, 50, CV_8UC3, cv::Scalar(150, 70, 60));
  cv::Mat mask;
  const cv::Mat out = specular::removeHighlightsClassical(flat, {}, &mask);
  EXPECT_EQ(cv::countNonZero(mask), 0);
  EXPECT_EQ(cv::norm(out, flat, cv::NORM_INF), 0.0);
}

TEST(SpecularClassical, FindsAWhiteSpotOnRedTissue) {
  cv::Mat img(64, 64, CV_8UC3, cv::Scalar(170, 80, 70));
  cv::circle(img, {30, 20}, 4, cv::Scalar(255, 250, 245), cv::FILLED);
  const cv::Mat mask = specular::detectHighlights(img);
  cv::Mat truth(img.size(), CV_8UC1, cv::Scalar(0));
  cv::circle(truth, {30, 20}, 4, cv::Scalar(255), cv::FILLED);
  EXPECT_GT(specular::maskIoU(mask, truth), 0.8);
  const cv::Mat out = specular::inpaintHighlights(img, mask);
  const cv::Vec3b c = out.at<cv::Vec3b>(20, 30);
  EXPECT_NEAR(c[0], 170, 3);
  EXPECT_NEAR(c[1], 80, 3);
  EXPECT_NEAR(c[2], 70, 3);
}

TEST(SpecularClassical, RejectsBadInputAndParameters) {
  EXPECT_THROW(specular::detectHighlights(cv::Mat()), Error);
  EXPECT_THROW(specular::detectHighlights(cv::Mat(8, 8, CV_8UC1, cv::Scalar(0))), Error);
  HighlightParams p;
  p.rel_ratio = 0.5;
  EXPECT_THROW(specular::detectHighlights(cv::Mat(8, 8, CV_8UC3, cv::Scalar(0)), p), Error);
  EXPECT_THROW(specular::inpaintHighlights(cv::Mat(8, 8, CV_8UC3), cv::Mat(4, 4, CV_8UC1)), Error);
}

TEST(SpecularMetrics, IoUAndPsnr) {
  cv::Mat a(4, 4, CV_8UC1, cv::Scalar(0)), b(4, 4, CV_8UC1, cv::Scalar(0));
  EXPECT_EQ(specular::maskIoU(a, b), 1.0);
  a(cv::Rect(0, 0, 2, 2)) = 255;
  b(cv::Rect(1, 0, 2, 2)) = 255;
  EXPECT_NEAR(specular::maskIoU(a, b), 2.0 / 6.0, 1e-12);
  cv::Mat x(4, 4, CV_8UC3, cv::Scalar(10, 10, 10)), y(4, 4, CV_8UC3, cv::Scalar(20, 10, 10));
  // MSE inside the mask: 100 / 3 per value.
  EXPECT_NEAR(specular::psnrInMask(x, y, a), 10 * std::log10(255.0 * 255.0 / (100.0 / 3)), 1e-9);
  EXPECT_TRUE(std::isinf(specular::psnrInMask(x, x, a)));
  EXPECT_TRUE(std::isnan(specular::psnrInMask(x, y, cv::Mat(4, 4, CV_8UC1, cv::Scalar(0)))));
}

}  // namespace
}  // namespace endodepth
