// Dataset readers. Every reader yields the same Sample: a rectified pair, GT depth and disparity with
// validity, and the rectified camera. Formats and folder layouts are documented in docs/data.md.
//
//   scared      a keyframe folder (Left_Image.png, Right_Image.png, endoscope_calibration.yaml,
//               [left_depth_map.tiff]) or a folder of them; XYZ tiff -> rectified depth + disparity
//   hamlyn      rectifiedNN/ (image01/ image02/ depth01/ intrinsics.txt; also rectifiedNN/rectifiedNN/);
//               uint16 mm depth -> disparity
//   sceneflow   RGB_cleanpass|RGB_finalpass/{left,right}, disparity/left (PFM), [occlusion/left],
//               [calib.json]
//   middlebury  one scene (im0.png, im1.png, disp0GT.pfm, calib.txt, [mask0nocc.png]) or a folder of
//               scenes
//   folder      left/ right/ depth/ or disparity/ calib.json [occlusion/ left_clean/ right_clean/
//               highlight_left/ highlight_right/] (what `endodepth synth` writes)
#pragma once

#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "data/calib.h"
#include "data/fs.h"
#include "data/rectify.h"

namespace endodepth::data {

struct Sample {
  std::string name;      // "<dataset>/<frame>" style identifier
  cv::Mat left, right;   // CV_8UC3 RGB, rectified, same size
  cv::Mat depth_mm;      // CV_32FC1, 0 where invalid (empty when the dataset has no GT)
  cv::Mat disparity_px;  // CV_32FC1, 0 where invalid (same validity as depth)
  cv::Mat valid;         // CV_8UC1, 255 where GT exists
  cv::Mat occlusion;     // CV_8UC1, 255 = left pixel occluded in the right view (empty if unknown)
  // Synthetic data only (empty otherwise): clean images and highlight masks.
  cv::Mat left_clean, right_clean, highlight_left, highlight_right;
  Camera camera;  // rectified rig at the image size
  // Non-empty: the frame is to be left out of evaluation, and why (DatasetOptions::min_gt_fraction).
  std::string skip;

  bool hasGt() const { return !valid.empty(); }
};

// The bilateral filter that removes noisy GT pixels (`--gt-filter bilateral`; docs/data.md, "GT filter").
// For every valid GT pixel p, the leave-one-out bilateral estimate over the valid pixels q != p of its
// (2 radius + 1)^2 window is
//   z~(p) = sum_q w(p, q) z(q) / sum_q w(p, q),  w = exp(-|p - q|^2 / (2 sigma_space^2)) *
//                                                   exp(-(z(q) - z(p))^2 / (2 sigma_depth^2)).
// p is removed (made invalid) when |z(p) - z~(p)| > max_diff_mm, or when sum_q w(p, q) < min_weight (no
// neighbour on its own surface: an isolated pixel). Kept pixels keep their own value: the filter removes,
// it does not smooth.
struct BilateralGtFilter {
  int radius = 4;            // px: a 9x9 window
  double sigma_space = 3.0;  // px
  double sigma_depth = 2.0;  // mm
  double max_diff_mm = 2.0;  // mm
  double min_weight = 0.5;   // sum of the neighbours' weights (a full 9x9 window on a plane: ~26)
  void validate() const;     // throws naming the --gt-bf-* flag that is out of range
};
enum class GtFilter { None, Bilateral };
GtFilter parseGtFilter(const std::string& name);  // "none" | "bilateral"; throws naming --gt-filter

struct DatasetOptions {
  RectifyOptions rectify;                                // SCARED only
  double hamlyn_baseline_mm = kHamlynDefaultBaselineMm;  // Hamlyn only
  double hamlyn_depth_scale = 1.0;                       // Hamlyn uint16 depth: value / scale = mm
  // Hamlyn: a split file as the public monodepth-style loaders write them, one frame per line,
  // "<sequence folder> <frame index> [l|r]" (e.g. "rectified08 1749 l"; the folder may also be "rectified08/
  // rectified08" or end in "/image01"), relative to the dataset root, which then holds the rectifiedNN/ folders.
  // The frame is <sequence>/image01/<index as 10 digits>.<ext>; a frame named for both sides counts once. Empty:
  // the root is one sequence and every frame of it is a sample.
  fs::path hamlyn_split;
  double png_depth_scale = 1.0;  // folder: 16-bit PNG depth/disparity scale
  bool require_gt = false;       // throw when a sample has no valid GT pixel
  // Any kind with depth GT: the GT filter, applied to every sample's depth before the checks below.
  GtFilter gt_filter = GtFilter::None;
  BilateralGtFilter bilateral;
  // Any kind: a sample whose valid GT covers less than this share of its pixels (after the filter) is marked
  // Sample::skip, with its coverage (0 = keep every sample). STTR's authors left SCARED frames under 5 % out.
  double min_gt_fraction = 0.0;
  std::size_t frame_stride = 1;  // scared-sequence: frames 0, stride, 2 * stride, ... of each sequence
};

class Dataset {
 public:
  virtual ~Dataset() = default;
  virtual std::string kind() const = 0;
  virtual std::size_t size() const = 0;
  virtual std::string name(std::size_t i) const = 0;
  // Loads sample i; throws endodepth::Error naming the file on bad input.
  virtual Sample load(std::size_t i) const = 0;
  // True when samples are decoded from a stream (a video, an archive): loading them in increasing order is
  // cheap, loading one twice or going back costs a re-read, so callers should make one pass.
  virtual bool streaming() const { return false; }
};

// Opens a dataset. `kind` is one of "scared", "hamlyn", "sceneflow", "middlebury", "folder" or "auto" (detect
// from the files present). Throws when the folder matches no layout or holds no sample. The SCARED keyframe
// sequences (kind "scared-sequence", rgb.mp4 and archives) are read by data/scared_sequence.h, which decodes
// video; openAnyDataset there takes every kind.
std::unique_ptr<Dataset> openDataset(const fs::path& root, const std::string& kind = "auto",
                                     const DatasetOptions& options = {});
std::vector<std::string> datasetKinds();

// --- building blocks (also used by the CLI and the tests)
// ------------------------------------------------------

// One raw SCARED keyframe: rectifies the pair, and, when given, moves GT into the rectified frame. GT is
// either a point map (`xyz_tiff`, SCARED left_depth_map.tiff, X,Y,Z mm in the raw left camera frame, NaN/0
// unknown) or a raw left depth map (`depth_png` uint16 with `depth_png_scale`, e.g. the SCARED toolkit's
// depth maps, scale 256).
struct ScaredFiles {
  fs::path left, right, calib;
  fs::path xyz_tiff;   // optional
  fs::path depth_png;  // optional
  double depth_png_scale = 256.0;
};
Sample loadScaredKeyframe(const ScaredFiles& files, const RectifyOptions& rectify = {},
                          bool require_gt = false);

// One raw SCARED frame as every SCARED reader gives it: the views rectified with `rect`, and the points `xyz` (raw
// left camera frame, X,Y,Z mm, 0 or NaN unknown; may be empty) moved into the rectified left frame as GT depth and
// disparity (finishGt, naming `what`). With `skip_without_gt`, a frame none of whose points lands in the rectified
// view comes back with zero GT and Sample::skip set instead of an error.
Sample rectifiedScaredSample(const Rectifier& rect, const cv::Mat& left, const cv::Mat& right,
                             const cv::Mat& xyz, const std::string& name, std::string_view what,
                             bool require_gt, bool skip_without_gt = false);

// The GT filter of DatasetOptions on one sample (depth, disparity and validity updated together); returns the
// pixels it removed. A sample without depth GT is left as it is.
std::size_t filterGtBilateral(Sample& s, const BilateralGtFilter& f);
// Wraps `ds` so that every loaded sample gets DatasetOptions' GT filter and min_gt_fraction (returns `ds`
// itself when neither is set). openDataset and openAnyDataset apply it.
std::unique_ptr<Dataset> withGtOptions(std::unique_ptr<Dataset> ds, const DatasetOptions& o);

// Fills disparity from depth (or depth from disparity) and the validity mask; sets invalid values to 0.
// Throws naming `what` when the maps differ in size from the images or (with `require_gt`) no pixel is valid.
void finishGt(Sample& s, std::string_view what, bool require_gt);

}  // namespace endodepth::data
