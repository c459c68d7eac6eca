// Stereo video input and depth video output (OpenCV videoio, FFmpeg backend), for `endodepth video`.
//
//   StereoFrameSource src({StereoLayout::TopBottom, "rgb.mp4", "", 0, 0, 1});  // SCARED: left above right
//   StereoFrame f;
//   while (src.next(f)) { ... f.left, f.right (CV_8UC3 RGB) ... }
//
// Layouts: one video with the views stacked top (left) over bottom (right), as SCARED's keyframe rgb.mp4; one
// video with the views side by side (left half = left view); two videos; two image folders (Hamlyn's image01/
// and image02/, files paired in sorted name order). Frames are decoded one at a time: a sequence never sits
// in memory whole. Selection: from frame `start` (0-based, in the input's own numbering), every `stride`-th,
// at most `frames` (0 = to the end).
#pragma once

#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "data/fs.h"

namespace cv {
class VideoCapture;
class VideoWriter;
}  // namespace cv

namespace endodepth::data {

enum class StereoLayout { TopBottom, SideBySide, TwoFiles, Folders };
// "top-bottom", "side-by-side", "two-files", "folders"; throws naming --layout.
StereoLayout parseStereoLayout(const std::string& name);
const char* stereoLayoutName(StereoLayout layout);

struct StereoSourceOptions {
  StereoLayout layout = StereoLayout::TopBottom;
  fs::path left;   // the video (top-bottom, side-by-side), the left video or the left image folder
  fs::path right;  // two-files / folders: the right video or folder; must be empty otherwise
  int start = 0, frames = 0, stride = 1;
  double folder_fps = 25.0;  // folders: the frame rate to state (images carry none)
};

struct StereoFrame {
  int index = -1;       // frame number in the input (0-based)
  cv::Mat left, right;  // CV_8UC3 RGB, the same size
  std::string name;     // "frame 12" or the left image's file name
};

class StereoFrameSource {
 public:
  // Opens the input and checks it: files and folders exist, the views have one size (a stacked video's height
  // or width is even), the selection is valid. Throws naming the flag or file.
  explicit StereoFrameSource(const StereoSourceOptions& options);
  ~StereoFrameSource();
  StereoFrameSource(const StereoFrameSource&) = delete;
  StereoFrameSource& operator=(const StereoFrameSource&) = delete;

  // The next selected frame; false after the last. Throws naming the file and the frame when a frame that the
  // input announces cannot be decoded (a truncated or corrupt video, an unreadable image).
  bool next(StereoFrame& frame);

  double fps() const { return fps_; }
  cv::Size viewSize() const { return view_; }
  int inputFrames() const { return total_; }  // frames in the input (-1: the container does not say)
  int selectedFrames() const;                 // frames next() gives when nothing is broken (-1: unknown)
  std::string describe() const;               // "rgb.mp4 (top-bottom)"

 private:
  bool readRaw(int index, cv::Mat& left, cv::Mat& right);  // decodes input frame `index` (the next one)
  StereoSourceOptions o_;
  std::unique_ptr<cv::VideoCapture> cap_l_, cap_r_;
  std::vector<fs::path> files_l_, files_r_;
  double fps_ = 0;
  cv::Size view_;
  int total_ = -1, position_ = 0, given_ = 0;
};

// depth.mp4: one colour picture per frame, written through OpenCV's FFmpeg backend (H.264 `avc1` where FFmpeg
// has an encoder, else MPEG-4 part 2 `mp4v`; both lossy, 4:2:0 chroma) to a temporary sibling and renamed on
// close(), so that the file is whole or absent.
class VideoFileWriter {
 public:
  VideoFileWriter(fs::path path, double fps, cv::Size frame_size);
  ~VideoFileWriter();  // without close(): the temporary is removed
  VideoFileWriter(const VideoFileWriter&) = delete;
  VideoFileWriter& operator=(const VideoFileWriter&) = delete;
  void write(const cv::Mat& rgb);  // CV_8UC3 RGB of the frame size
  void close();                    // finishes the file and renames it into place
  int frames() const { return frames_; }

 private:
  fs::path path_, tmp_;
  cv::Size size_;
  std::unique_ptr<cv::VideoWriter> writer_;
  int frames_ = 0;
};

// Frames of a video file (for tests and checks): counts them by decoding, returns the first when `first` is
// given.
int countVideoFrames(const fs::path& path, cv::Mat* first = nullptr);

}  // namespace endodepth::data
