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

  bool hasGt() const { return !valid.empty(); }
};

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
};

class Dataset {
 public:
  virtual ~Dataset() = default;
  virtual std::string kind() const = 0;
  virtual std::size_t size() const = 0;
  virtual std::string name(std::size_t i) const = 0;
  // Loads sample i; throws endodepth::Error naming the file on bad input.
  virtual Sample load(std::size_t i) const = 0;
};

// Opens a dataset. `kind` is one of "scared", "hamlyn", "sceneflow", "middlebury", "folder" or "auto" (detect
// from the files present). Throws when the folder matches no layout or holds no sample.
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

// Fills disparity from depth (or depth from disparity) and the validity mask; sets invalid values to 0.
// Throws naming `what` when the maps differ in size from the images or (with `require_gt`) no pixel is valid.
void finishGt(Sample& s, std::string_view what, bool require_gt);

}  // namespace endodepth::data
