// Classical highlight detection (Arnold et al. 2010 style) and inpainting; see specular/classical.h.
#include "specular/classical.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/imgproc.hpp>
#include <opencv2/photo.hpp>
#include <vector>

#include "runtime/error.h"

namespace endodepth::specular {
namespace {

void requireRgb(const cv::Mat& rgb, const char* op) {
  if (rgb.empty()) throw Error(fmt::format("{}: the image is empty", op));
  if (rgb.type() != CV_8UC3) {
    throw Error(fmt::format("{}: expected an 8-bit RGB image (CV_8UC3), got {} channel(s) of depth {}", op,
                            rgb.channels(), rgb.depth()));
  }
}

void requireMask(const cv::Mat& mask, const cv::Mat& rgb, const char* op) {
  if (mask.type() != CV_8UC1) throw Error(fmt::format("{}: the mask must be CV_8UC1", op));
  if (mask.size() != rgb.size()) {
    throw Error(fmt::format("{}: mask {}x{} and image {}x{} differ in size", op, mask.cols, mask.rows,
                            rgb.cols, rgb.rows));
  }
}

// Grey value E = 0.2989 R + 0.5870 G + 0.1140 B as CV_32F.
cv::Mat grey(const cv::Mat& rgb32) {
  cv::Mat e;
  cv::transform(rgb32, e, cv::Matx13f(0.2989f, 0.5870f, 0.1140f));
  return e;
}

// The q-th percentile (0..100) of a single-channel CV_32F image.
float percentile(const cv::Mat& m, double q) {
  std::vector<float> v;
  v.reserve(m.total());
  for (int y = 0; y < m.rows; ++y) {
    const float* p = m.ptr<float>(y);
    v.insert(v.end(), p, p + m.cols);
  }
  const auto k =
      static_cast<std::size_t>(std::clamp(q / 100.0, 0.0, 1.0) * static_cast<double>(v.size() - 1));
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(k), v.end());
  return v[k];
}

}  // namespace

void HighlightParams::validate() const {
  auto bad = [](const std::string& what) { throw Error("highlight parameters: " + what); };
  if (!(abs_threshold > 0 && abs_threshold <= 255)) bad("abs_threshold must be in (0, 255]");
  if (!(percentile > 0 && percentile <= 100)) bad("percentile must be in (0, 100]");
  if (!(median_fraction > 0 && median_fraction < 1)) bad("median_fraction must be in (0, 1)");
  if (!(rel_min_excess >= 0)) bad("rel_min_excess must be >= 0");
  if (!(rel_ratio >= 1)) bad("rel_ratio must be >= 1");
  if (!(rel_whiteness >= 0 && rel_whiteness <= 1)) bad("rel_whiteness must be in [0, 1]");
  if (!(fill_threshold > 0 && fill_threshold <= 255)) bad("fill_threshold must be in (0, 255]");
  if (min_area < 1) bad("min_area must be >= 1");
  if (!(max_area_fraction > 0 && max_area_fraction <= 1)) bad("max_area_fraction must be in (0, 1]");
  if (!(min_contour_gradient >= 0)) bad("min_contour_gradient must be >= 0");
  if (dilation < 0) bad("dilation must be >= 0");
  if (!(inpaint_radius > 0)) bad("inpaint_radius must be positive");
}

cv::Mat detectHighlights(const cv::Mat& rgb, const HighlightParams& p) {
  requireRgb(rgb, "detectHighlights");
  p.validate();
  cv::Mat f;
  rgb.convertTo(f, CV_32FC3);
  const cv::Mat e = grey(f);
  std::vector<cv::Mat> ch;
  cv::split(f, ch);

  // 1. Absolute test with colour-balance ratios.
  const float pe = std::max(percentile(e, p.percentile), 1.0f);
  const float r_ge = percentile(ch[1], p.percentile) / pe, r_be = percentile(ch[2], p.percentile) / pe;
  const auto t = static_cast<float>(p.abs_threshold);
  cv::Mat strong = (e > t) | (ch[1] > r_ge * t) | (ch[2] > r_be * t);

  // 2. Relative test against a median-filtered image in which bright candidates are filled with the mean
  // colour of their surroundings (so large highlights do not leak into the diffuse estimate).
  cv::Mat fill = strong | (e > p.fill_threshold);
  cv::dilate(fill, fill, cv::getStructuringElement(cv::MORPH_ELLIPSE, {5, 5}));
  cv::Mat keep;
  cv::bitwise_not(fill, keep);
  cv::Mat keepf;
  keep.convertTo(keepf, CV_32F, 1.0 / 255);
  const int win =
      std::max(5, static_cast<int>(std::lround(p.median_fraction * std::min(rgb.rows, rgb.cols))));
  cv::Mat num, den;
  cv::Mat k3;
  cv::merge(std::vector<cv::Mat>{keepf, keepf, keepf}, k3);
  const cv::Mat fk = f.mul(k3);
  cv::boxFilter(fk, num, CV_32F, {win, win}, {-1, -1}, false, cv::BORDER_REFLECT);
  cv::boxFilter(keepf, den, CV_32F, {win, win}, {-1, -1}, false, cv::BORDER_REFLECT);
  cv::Mat filled = f.clone();
  for (int y = 0; y < f.rows; ++y) {
    auto* o = filled.ptr<cv::Vec3f>(y);
    const auto* n = num.ptr<cv::Vec3f>(y);
    const float* d = den.ptr<float>(y);
    const auto* k = keep.ptr<std::uint8_t>(y);
    for (int x = 0; x < f.cols; ++x) {
      if (k[x] == 0 && d[x] > 0.5f) o[x] = n[x] / d[x];
    }
  }
  cv::Mat filled8, median8;
  filled.convertTo(filled8, CV_8UC3);
  cv::medianBlur(filled8, median8, std::min(win | 1, 255));  // 8-bit input: any odd window
  cv::Mat m;
  median8.convertTo(m, CV_32FC3);
  const cv::Mat em = grey(m);
  std::vector<cv::Mat> mc;
  cv::split(m, mc);
  const auto ex = static_cast<float>(p.rel_min_excess);
  cv::Mat ratio;
  cv::divide(e, cv::max(em, 1.0f), ratio);
  cv::Mat rel = ratio >= p.rel_ratio;
  // Whiteness: the smallest channel excess over the largest (1 for a white specular term on any tissue, about
  // min_c M_c / max_c M_c for a brighter patch of the same tissue).
  const cv::Mat d0 = ch[0] - mc[0], d1 = ch[1] - mc[1], d2 = ch[2] - mc[2];
  cv::Mat ex_min, ex_max;
  cv::min(d0, d1, ex_min);
  cv::min(ex_min, d2, ex_min);
  cv::max(d0, d1, ex_max);
  cv::max(ex_max, d2, ex_max);
  rel &= ex_min >= ex;
  rel &= ex_min >= static_cast<float>(p.rel_whiteness) * ex_max;
  cv::Mat mask = strong | rel;

  // 3. Region filtering: area and contour contrast.
  cv::Mat labels, stats, centroids;
  const int n = cv::connectedComponentsWithStats(mask, labels, stats, centroids, 8, CV_32S);
  cv::Mat gx, gy, gmag;
  cv::Sobel(e, gx, CV_32F, 1, 0, 3);
  cv::Sobel(e, gy, CV_32F, 0, 1, 3);
  cv::magnitude(gx, gy, gmag);
  gmag /= 8.0f;
  // Ring: pixels in the 3x3 dilation of the mask but not in it, labelled by an adjacent region.
  std::vector<double> ring_sum(static_cast<std::size_t>(n), 0.0), ring_cnt(static_cast<std::size_t>(n), 0.0);
  for (int y = 0; y < mask.rows; ++y) {
    const auto* mk = mask.ptr<std::uint8_t>(y);
    for (int x = 0; x < mask.cols; ++x) {
      if (mk[x] != 0) continue;
      int lab = 0;
      for (int dy = -1; dy <= 1 && lab == 0; ++dy) {
        const int yy = y + dy;
        if (yy < 0 || yy >= mask.rows) continue;
        for (int dx = -1; dx <= 1; ++dx) {
          const int xx = x + dx;
          if (xx < 0 || xx >= mask.cols) continue;
          const int l = labels.at<int>(yy, xx);
          if (l > 0) {
            lab = l;
            break;
          }
        }
      }
      if (lab > 0) {
        ring_sum[static_cast<std::size_t>(lab)] += gmag.at<float>(y, x);
        ring_cnt[static_cast<std::size_t>(lab)] += 1;
      }
    }
  }
  const double max_area = p.max_area_fraction * static_cast<double>(mask.total());
  std::vector<std::uint8_t> keep_label(static_cast<std::size_t>(n), 0);
  for (int l = 1; l < n; ++l) {
    const int area = stats.at<int>(l, cv::CC_STAT_AREA);
    const auto li = static_cast<std::size_t>(l);
    const double grad = ring_cnt[li] > 0 ? ring_sum[li] / ring_cnt[li] : 0.0;
    keep_label[li] = area >= p.min_area && area <= max_area && grad >= p.min_contour_gradient ? 255 : 0;
  }
  cv::Mat out(mask.size(), CV_8UC1);
  for (int y = 0; y < mask.rows; ++y) {
    const int* lb = labels.ptr<int>(y);
    auto* o = out.ptr<std::uint8_t>(y);
    for (int x = 0; x < mask.cols; ++x) o[x] = keep_label[static_cast<std::size_t>(lb[x])];
  }
  return out;
}

cv::Mat inpaintHighlights(const cv::Mat& rgb, const cv::Mat& mask, const HighlightParams& p) {
  requireRgb(rgb, "inpaintHighlights");
  requireMask(mask, rgb, "inpaintHighlights");
  p.validate();
  cv::Mat m = mask != 0;
  if (p.dilation > 0) {
    const int k = 2 * p.dilation + 1;
    cv::dilate(m, m, cv::getStructuringElement(cv::MORPH_ELLIPSE, {k, k}));
  }
  if (cv::countNonZero(m) == 0) return rgb.clone();
  cv::Mat out;
  cv::inpaint(rgb, m, out, p.inpaint_radius,
              p.inpaint == HighlightParams::Inpaint::Telea ? cv::INPAINT_TELEA : cv::INPAINT_NS);
  return out;
}

cv::Mat removeHighlightsClassical(const cv::Mat& rgb, const HighlightParams& params, cv::Mat* mask_out) {
  cv::Mat mask = detectHighlights(rgb, params);
  cv::Mat out = inpaintHighlights(rgb, mask, params);
  if (mask_out != nullptr) *mask_out = mask;
  return out;
}

double maskIoU(const cv::Mat& predicted, const cv::Mat& truth) {
  if (predicted.size() != truth.size()) throw Error("maskIoU: the masks differ in size");
  const cv::Mat a = predicted != 0, b = truth != 0;
  const int inter = cv::countNonZero(a & b), uni = cv::countNonZero(a | b);
  return uni == 0 ? 1.0 : static_cast<double>(inter) / uni;
}

void squaredErrorInMask(const cv::Mat& a, const cv::Mat& b, const cv::Mat& mask, double& sse, double& count) {
  requireRgb(a, "psnrInMask");
  requireRgb(b, "psnrInMask");
  requireMask(mask, a, "psnrInMask");
  if (a.size() != b.size()) throw Error("psnrInMask: the images differ in size");
  sse = 0;
  count = 0;
  for (int y = 0; y < a.rows; ++y) {
    const auto* pa = a.ptr<cv::Vec3b>(y);
    const auto* pb = b.ptr<cv::Vec3b>(y);
    const auto* pm = mask.ptr<std::uint8_t>(y);
    for (int x = 0; x < a.cols; ++x) {
      if (pm[x] == 0) continue;
      for (int c = 0; c < 3; ++c) {
        const double d = static_cast<double>(pa[x][c]) - pb[x][c];
        sse += d * d;
      }
      count += 3;
    }
  }
}

double psnrInMask(const cv::Mat& a, const cv::Mat& b, const cv::Mat& mask) {
  double sse = 0, count = 0;
  squaredErrorInMask(a, b, mask, sse, count);
  if (count == 0) return std::numeric_limits<double>::quiet_NaN();
  if (sse == 0) return std::numeric_limits<double>::infinity();
  return 10.0 * std::log10(255.0 * 255.0 / (sse / count));
}

}  // namespace endodepth::specular
