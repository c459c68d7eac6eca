// Classical specular highlight detection and removal for endoscopic images (host image processing, OpenCV), in
// the spirit of Arnold et al. 2010, "Automatic segmentation and inpainting of specular highlights for
// endoscopic imaging" (EURASIP J. Image and Video Processing):
//
//   1. absolute test: a pixel is a highlight candidate when its grey value E = 0.2989 R + 0.5870 G + 0.1140 B
//      exceeds T_abs, or its green or blue value exceeds T_abs scaled by the image's colour-balance ratio
//      (95th percentile of G resp. B over the 95th percentile of E), so reddish tissue with a white highlight
//      is caught in the weak channels;
//   2. relative test: the strong candidates are filled with the mean colour of their surroundings and the
//      image is median-filtered (a diffuse estimate M); a pixel is a highlight when every channel exceeds M by
//      at least `rel_min_excess` grey levels (a specular term adds the same white to all channels, whereas
//      tissue brightness varies multiplicatively, mostly in red), the smallest channel excess is at least
//      `rel_whiteness` times the largest, and E / E_M >= `rel_ratio`;
//   3. region filtering: connected regions smaller than `min_area` pixels or larger than `max_area_fraction`
//      of the image are dropped, and so are regions whose contour has a mean grey-gradient magnitude below
//      `min_contour_gradient` (a highlight stands out from its surroundings);
//   4. for removal the mask is dilated by `dilation` pixels and inpainted (cv::inpaint, Telea or
//      Navier-Stokes).
//
// The defaults were chosen on `endodepth synth` images (docs/specular.md gives the figures). Images are RGB
// CV_8UC3 (data/image_io.h); masks CV_8UC1 with 255 = highlight.
#pragma once

#include <opencv2/core.hpp>
#include <string>

namespace endodepth::specular {

struct HighlightParams {
  // 1. absolute test
  double abs_threshold = 235;  // T_abs, grey levels
  double percentile = 95;      // for the colour-balance ratios
  // 2. relative test
  double median_fraction = 0.10;  // median window = this fraction of min(H, W), odd, at least 5 pixels
  double rel_min_excess = 8;      // every channel above the diffuse estimate by this many grey levels
  double rel_ratio = 1.04;        // and grey value / diffuse grey value at least this
  double rel_whiteness = 0.65;    // and smallest channel excess >= this x the largest (white specular term)
  double fill_threshold = 200;    // grey value above which pixels are filled before the median filter
  // 3. region filtering
  int min_area = 3;                   // pixels
  double max_area_fraction = 0.05;    // of the image
  double min_contour_gradient = 3.0;  // mean |Sobel(E)| / 8 on the 1-pixel ring around a region
  // 4. removal
  int dilation = 2;  // pixels (elliptical structuring element) before inpainting
  enum class Inpaint { Telea, NavierStokes } inpaint = Inpaint::Telea;
  double inpaint_radius = 5;  // pixels

  void validate() const;  // throws endodepth::Error naming the bad parameter
};

// The highlight mask (CV_8UC1, 255 = highlight; not dilated). Throws for an image that is not CV_8UC3.
cv::Mat detectHighlights(const cv::Mat& rgb, const HighlightParams& params = {});

// Inpaints the pixels of `mask` (dilated by params.dilation first) in `rgb`; returns the restored RGB image.
cv::Mat inpaintHighlights(const cv::Mat& rgb, const cv::Mat& mask, const HighlightParams& params = {});

// Detection + inpainting. When `mask_out` is given it receives the detected (undilated) mask.
cv::Mat removeHighlightsClassical(const cv::Mat& rgb, const HighlightParams& params = {},
                                  cv::Mat* mask_out = nullptr);

// --- metrics (tests, training reports, docs) -------------------------------------------------------------------
// Intersection over union of two masks (non-zero = set); 1 when both are empty.
double maskIoU(const cv::Mat& predicted, const cv::Mat& truth);
// PSNR (dB, peak 255) between two CV_8UC3 images over the pixels of `mask` (all channels); +inf when they agree
// exactly there, NaN when the mask is empty.
double psnrInMask(const cv::Mat& a, const cv::Mat& b, const cv::Mat& mask);
// Sum of squared differences and number of values over the mask (for pooling PSNR over a set of images).
void squaredErrorInMask(const cv::Mat& a, const cv::Mat& b, const cv::Mat& mask, double& sse, double& count);

}  // namespace endodepth::specular
