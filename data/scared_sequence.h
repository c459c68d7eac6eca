// SCARED keyframe sequences as the challenge distributes them (docs/data.md, "SCARED sequences"):
//
//   keyframe_N/endoscope_calibration.yaml      the raw stereo calibration (optional: else frame_data's)
//   keyframe_N/data/rgb.mp4                    the raw left view stacked above the right, one frame per pose
//   keyframe_N/data/frame_data.tar.gz          frame_dataNNNNNN.json: "camera-calibration" {KL, DL, KR, DR,
//                                              R, T} and "camera-pose" (4x4) per frame
//   keyframe_N/data/scene_points.tar.gz        scene_pointsNNNNNN.tiff: 3-channel float X, Y, Z (mm) in the
//                                              frame's raw left camera, the left view's rows above the
//                                              right's; Z = 0 or NaN = unknown
//
// Every frame is rectified and its left points are moved into the rectified left frame as GT depth and
// disparity, exactly as the keyframe reader does for left_depth_map.tiff (loadScaredKeyframe). The frames
// are the frame_data members, in frame-number order; sample names are "<keyframe folder>/<frame, 6 digits>"
// and the sequence is the keyframe folder. A frame without any GT pixel is marked Sample::skip, not an error
// (SCARED has such frames). Frames stream: the video is decoded forwards and the point
// archive is read member by member, so a 2,000-frame sequence never sits in memory whole and loading the
// frames in order decodes each video frame and point map once (going back re-opens the streams).
//
// The reader lives in endodepth_video (it decodes video through FFmpeg); openAnyDataset takes every kind.
#pragma once

#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "data/calib.h"
#include "data/datasets.h"
#include "data/fs.h"

namespace endodepth::data {

// The keyframe folders under `root` (root itself, or any folder below it) that hold data/rgb.mp4, sorted.
std::vector<fs::path> findScaredSequences(const fs::path& root);

// frame_data.tar.gz: the frame numbers (sorted) and the first frame's calibration ("camera-calibration";
// empty M1 when no member has one). Throws naming the archive and the member on bad JSON.
struct ScaredFrameData {
  std::vector<int> frames;
  std::vector<cv::Matx44d> poses;  // "camera-pose" per frame (identity when absent)
  StereoCalib calib;
};
ScaredFrameData readScaredFrameData(const fs::path& archive);

// The frame number in a member name: the digits of its file name ("scene_points/scene_points000012.tiff"
// -> 12); -1 when it has none.
int scaredFrameNumber(const std::string& member);

// Opens the sequences under `root` ("scared-sequence"): options.rectify, frame_stride, require_gt, the GT
// filter and min_gt_fraction apply. Throws naming the folder or file when one is missing or malformed.
std::unique_ptr<Dataset> openScaredSequences(const fs::path& root, const DatasetOptions& options = {});

// openDataset for every kind, "scared-sequence" included; "auto" picks scared-sequence when the folder holds
// no layout openDataset knows but has keyframe folders with data/rgb.mp4.
std::unique_ptr<Dataset> openAnyDataset(const fs::path& root, const std::string& kind = "auto",
                                        const DatasetOptions& options = {});
std::vector<std::string> anyDatasetKinds();  // datasetKinds() and "scared-sequence"

// Writes one keyframe sequence in the layout above (tests, demonstrations): rgb.mp4 (OpenCV VideoWriter,
// H.264 or MPEG-4), frame_data.tar.gz, scene_points.tar.gz (Deflate TIFFs, the left points above a
// right-view block of zeros) and endoscope_calibration.yaml. Frames hold raw RGB views of one size and the
// raw-left-frame point maps (CV_32FC3, NaN or Z = 0 unknown).
struct ScaredSequenceFrame {
  cv::Mat left, right, xyz;
  cv::Matx44d pose = cv::Matx44d::eye();
};
void writeScaredSequence(const fs::path& keyframe_dir, const StereoCalib& calib,
                         const std::vector<ScaredSequenceFrame>& frames, double fps = 25.0);

}  // namespace endodepth::data
