// Camera models and calibration files.
//
//  - StereoCalib: a raw (unrectified) stereo calibration, SCARED style: M1, D1, M2, D2 (intrinsics and
//  distortion of
//    the left and right camera), R, T (pose of the right camera in the left camera frame, T in mm: a point P
//    in the left frame is R*P + T in the right frame). Read from OpenCV FileStorage files (YAML, XML or
//    JSON), so SCARED's endoscope_calibration.yaml and the SCARED toolkit's JSON (K1/K2 instead of M1/M2)
//    both load.
//  - Camera: a rectified pinhole rig: fx, fy, cx, cy of the left view, baseline in mm and Middlebury's doffs
//    (cx_right - cx_left), so that depth_mm = fx * baseline_mm / (disparity_px + doffs).
//  - RectifiedCalib: Camera plus the rectification matrices, stored as calib.json.
// Every loader checks presence, shape and finiteness of each key and names the file and the key in its
// errors.
#pragma once

#include <opencv2/core.hpp>
#include <string>

#include "data/fs.h"

namespace endodepth::data {

struct StereoCalib {
  cv::Mat M1, D1, M2, D2;  // CV_64F 3x3 and 1xN (N = 4, 5, 8, 12 or 14)
  cv::Mat R;               // CV_64F 3x3 (a 3x1 / 1x3 Rodrigues vector in the file is converted)
  cv::Mat T;               // CV_64F 3x1, mm
  cv::Size image_size;     // from the file when present (image_size / width+height), else 0x0
  std::string source;      // the file it came from
};

// Loads a raw stereo calibration; keys M1|K1, D1, M2|K2, D2, R, T. Throws naming the file and the key.
StereoCalib loadStereoCalib(const fs::path& path);
// Checks shapes and finiteness (used by the loader; exposed for calibrations built in code).
void validateStereoCalib(const StereoCalib& c);
// Writes a raw stereo calibration as OpenCV FileStorage (YAML for .yaml/.yml, else by the extension): keys M1,
// D1, M2, D2, R (3x3), T (3x1) and, when set, image_size [height, width]; atomic.
void writeStereoCalib(const fs::path& path, const StereoCalib& c);

struct Camera {
  double fx = 0, fy = 0, cx = 0, cy = 0;  // left (reference) view, pixels
  double baseline_mm = 0;                 // > 0
  double doffs = 0;           // cx_right - cx_left (Middlebury); 0 for zero-disparity rectification
  int width = 0, height = 0;  // image size the intrinsics refer to (0 = unknown)

  double depthFromDisparity(double d) const { return fx * baseline_mm / (d + doffs); }
  double disparityFromDepth(double z) const { return fx * baseline_mm / z - doffs; }
  // Throws naming `what` when a value is non-finite or out of range.
  void validate(std::string_view what) const;
};

// calib.json for a rectified rig (written by `endodepth rectify` and `endodepth synth`).
struct RectifiedCalib {
  Camera camera;
  cv::Mat R1, R2, P1, P2, Q;  // CV_64F; empty when unknown (synthetic rigs have R = I, P from K)
  std::string note;
};

// Writes {"fx","fy","cx","cy","baseline_mm","doffs","width","height","R1","R2","P1","P2","Q","note"}
// atomically.
void writeCalibJson(const fs::path& path, const RectifiedCalib& calib);
// Reads calib.json. Also accepts {"K": 3x3, "baseline" or "baseline_mm"} (e.g. the SceneFlow fixture) and
// {"K_rectified_cropped", "baseline_mm", "image_size_wh"}.
RectifiedCalib readCalibJson(const fs::path& path);

// Middlebury 2014 calib.txt: cam0, cam1, doffs, baseline (mm), width, height.
Camera loadMiddleburyCalib(const fs::path& path);

// Hamlyn rectified intrinsics.txt: a 3x3 or 3x4 matrix (or "fx fy cx cy"); whitespace/commas/brackets
// ignored. The Hamlyn rectified sequences do not ship a baseline; the default is 5.2864 mm.
inline constexpr double kHamlynDefaultBaselineMm = 5.2864;
Camera loadHamlynIntrinsics(const fs::path& path, double baseline_mm = kHamlynDefaultBaselineMm);

}  // namespace endodepth::data
