#include "train/augment.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <opencv2/imgproc.hpp>

namespace endodepth::train {

namespace {

std::uint8_t clip8(double v) {
  // albumentations clips to [0, 255] and casts to uint8 (truncation)
  return static_cast<std::uint8_t>(std::clamp(v, 0.0, 255.0));
}

void shiftRgb(cv::Mat& img, const double shift[3]) {
  std::uint8_t lut[3][256];
  for (int c = 0; c < 3; ++c)
    for (int v = 0; v < 256; ++v) lut[c][v] = clip8(v + shift[c]);
  for (int y = 0; y < img.rows; ++y) {
    auto* p = img.ptr<std::uint8_t>(y);
    for (int x = 0; x < img.cols; ++x)
      for (int c = 0; c < 3; ++c) p[3 * x + c] = lut[c][p[3 * x + c]];
  }
}

void brightnessContrast(cv::Mat& img, double alpha, double beta) {
  std::uint8_t lut[256];
  for (int v = 0; v < 256; ++v) lut[v] = clip8(v * alpha + beta * 255.0);  // brightness_by_max
  for (int y = 0; y < img.rows; ++y) {
    auto* p = img.ptr<std::uint8_t>(y);
    for (int x = 0; x < img.cols * 3; ++x) p[x] = lut[p[x]];
  }
}

void gaussNoise(cv::Mat& img, double sigma, TrainRng& rng) {
  // Box-Muller, both values used, in a fixed order
  for (int y = 0; y < img.rows; ++y) {
    auto* p = img.ptr<std::uint8_t>(y);
    for (int x = 0; x < img.cols * 3; x += 2) {
      const double u1 = 1.0 - rng.uniform(), u2 = rng.uniform();
      const double r = std::sqrt(-2.0 * std::log(u1)) * sigma;
      p[x] = clip8(p[x] + r * std::cos(2 * std::numbers::pi * u2));
      if (x + 1 < img.cols * 3) p[x + 1] = clip8(p[x + 1] + r * std::sin(2 * std::numbers::pi * u2));
    }
  }
}

}  // namespace

bool augmentTrainSample(const data::Sample& in, int crop_h, int crop_w, bool augment, TrainRng& rng,
                        data::Sample& out) {
  const int H = in.left.rows, W = in.left.cols;
  const int ch = crop_h > 0 ? std::min(crop_h, H) : H;
  const int cw = crop_w > 0 ? std::min(crop_w, W) : W;
  // dataset/stereo_albumentation.py get_random_crop_coords: y first, then x
  const int y1 = static_cast<int>(rng.uniformInt(0, H - ch));
  const int x1 = static_cast<int>(rng.uniformInt(0, W - cw));
  const cv::Rect roi(x1, y1, cw, ch);
  out = data::Sample{};
  out.name = in.name;
  out.left = in.left(roi).clone();
  out.right = in.right(roi).clone();
  out.camera = in.camera;
  out.camera.cx -= x1;
  out.camera.cy -= y1;
  out.camera.width = cw;
  out.camera.height = ch;
  if (!in.hasGt()) return false;
  cv::Mat disp = in.disparity_px(roi).clone(), depth = in.depth_mm(roi).clone();
  cv::Mat occ = in.occlusion.empty() ? cv::Mat(ch, cw, CV_8UC1, cv::Scalar(0)) : in.occlusion(roi).clone();

  if (augment) {
    // RandomShiftRotate (right view only): vertical shift U(-1.5, 1.5) px and rotation U(-0.2, 0.2) degrees
    // about the origin; the official call passes INTER_CUBIC in the `dst` slot, so it interpolates linearly.
    const double shift = rng.uniform(-1.5, 1.5);
    const double rot = rng.uniform(-0.2, 0.2) * std::numbers::pi / 180.0;
    const cv::Matx23d m(std::cos(rot), -std::sin(rot), 0.0, std::sin(rot), std::cos(rot), shift);
    cv::Mat warped;
    cv::warpAffine(out.right, warped, m, out.right.size(), cv::INTER_LINEAR, cv::BORDER_REPLICATE);
    out.right = warped;
    // RGBShiftStereo: per-channel shift U(-20, 20), drawn again for the right view with probability 0.3
    double sl[3], sr[3];
    for (double& s : sl) s = rng.uniform(-20, 20);
    if (rng.uniform() < 0.3) {
      for (double& s : sr) s = rng.uniform(-20, 20);
    } else {
      std::copy(sl, sl + 3, sr);
    }
    shiftRgb(out.left, sl);
    shiftRgb(out.right, sr);
    // OneOf(GaussNoiseStereo (variance U(10, 50), right always independent), RandomBrightnessContrastStereo
    // (alpha 1 + U(-0.1, 0.1), beta U(-0.1, 0.1) x 255, drawn again for the right view with probability 0.5))
    if (rng.uniform() < 0.5) {
      const double sigma_l = std::sqrt(rng.uniform(10, 50));
      gaussNoise(out.left, sigma_l, rng);
      const double sigma_r = std::sqrt(rng.uniform(10, 50));
      gaussNoise(out.right, sigma_r, rng);
    } else {
      const double al = 1 + rng.uniform(-0.1, 0.1), bl = rng.uniform(-0.1, 0.1);
      double ar = al, br = bl;
      if (rng.uniform() < 0.5) {
        ar = 1 + rng.uniform(-0.1, 0.1);
        br = rng.uniform(-0.1, 0.1);
      }
      brightnessContrast(out.left, al, bl);
      brightnessContrast(out.right, ar, br);
    }
  }

  // dataset/preprocess.py augment(): disparities outside [0, w] are dropped, left pixels whose match falls left
  // of the image (x - d < 0) are occluded, occluded pixels carry no disparity. Depth keeps the same validity.
  out.valid = cv::Mat(ch, cw, CV_8UC1, cv::Scalar(0));
  int n_valid = 0;
  for (int y = 0; y < ch; ++y) {
    float* d = disp.ptr<float>(y);
    float* z = depth.ptr<float>(y);
    auto* o = occ.ptr<std::uint8_t>(y);
    auto* v = out.valid.ptr<std::uint8_t>(y);
    for (int x = 0; x < cw; ++x) {
      if (!(d[x] <= static_cast<float>(cw)) || d[x] < 0) d[x] = 0;
      if (static_cast<float>(x) - d[x] < 0) o[x] = 255;
      if (o[x] != 0 || d[x] <= 0 || !(z[x] > 0)) {
        d[x] = 0;
        z[x] = 0;
      } else {
        v[x] = 255;
        ++n_valid;
      }
    }
  }
  out.disparity_px = disp;
  out.depth_mm = depth;
  out.occlusion = occ;
  return n_valid > 0;
}

}  // namespace endodepth::train
