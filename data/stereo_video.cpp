// Stereo video input and depth video output (data/stereo_video.h).
#include "data/stereo_video.h"

#include <fmt/format.h>

#include <cmath>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "data/image_io.h"
#include "runtime/error.h"

namespace endodepth::data {
namespace {

std::unique_ptr<cv::VideoCapture> openVideo(const fs::path& path, const char* flag) {
  requireFile(path, flag);
  auto cap = std::make_unique<cv::VideoCapture>();
  try {
    cap->open(path.string(), cv::CAP_FFMPEG);
  } catch (const cv::Exception& e) {
    throw Error(fmt::format("{} {}: cannot be opened as a video ({})", flag, path.string(), e.what()));
  }
  if (!cap->isOpened()) {
    throw Error(fmt::format("{} {}: cannot be opened as a video (not a video file, or truncated or corrupt)",
                            flag, path.string()));
  }
  return cap;
}

int frameCount(cv::VideoCapture& cap) {
  const double n = cap.get(cv::CAP_PROP_FRAME_COUNT);
  return std::isfinite(n) && n > 0 ? static_cast<int>(std::lround(n)) : -1;
}

}  // namespace

StereoLayout parseStereoLayout(const std::string& name) {
  if (name == "top-bottom") return StereoLayout::TopBottom;
  if (name == "side-by-side") return StereoLayout::SideBySide;
  if (name == "two-files") return StereoLayout::TwoFiles;
  if (name == "folders") return StereoLayout::Folders;
  throw Error(
      fmt::format("--layout {}: unknown layout (top-bottom, side-by-side, two-files, folders)", name));
}

const char* stereoLayoutName(StereoLayout layout) {
  switch (layout) {
    case StereoLayout::TopBottom:
      return "top-bottom";
    case StereoLayout::SideBySide:
      return "side-by-side";
    case StereoLayout::TwoFiles:
      return "two-files";
    case StereoLayout::Folders:
      return "folders";
  }
  return "?";
}

StereoFrameSource::StereoFrameSource(const StereoSourceOptions& options) : o_(options) {
  if (o_.start < 0) throw Error(fmt::format("--start {}: must be >= 0", o_.start));
  if (o_.frames < 0) throw Error(fmt::format("--frames {}: must be >= 0 (0 = to the end)", o_.frames));
  if (o_.stride < 1) throw Error(fmt::format("--stride {}: must be at least 1", o_.stride));
  const bool two = o_.layout == StereoLayout::TwoFiles || o_.layout == StereoLayout::Folders;
  if (two && o_.right.empty()) {
    throw Error(fmt::format("--layout {} needs --right (the right view's {})", stereoLayoutName(o_.layout),
                            o_.layout == StereoLayout::Folders ? "image folder" : "video"));
  }
  if (!two && !o_.right.empty()) {
    throw Error(fmt::format("--right {}: --layout {} takes both views from --left", o_.right.string(),
                            stereoLayoutName(o_.layout)));
  }
  if (o_.layout == StereoLayout::Folders) {
    requireDir(o_.left, "--left");
    requireDir(o_.right, "--right");
    const std::vector<std::string> exts{".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"};
    files_l_ = listFiles(o_.left, exts);
    files_r_ = listFiles(o_.right, exts);
    if (files_l_.empty()) throw Error(fmt::format("--left {}: no image files", o_.left.string()));
    if (files_l_.size() != files_r_.size()) {
      throw Error(fmt::format("--left {} holds {} images but --right {} holds {}: the folders must pair up",
                              o_.left.string(), files_l_.size(), o_.right.string(), files_r_.size()));
    }
    if (!(o_.folder_fps > 0) || !std::isfinite(o_.folder_fps))
      throw Error(fmt::format("--fps {}: must be > 0", o_.folder_fps));
    fps_ = o_.folder_fps;
    total_ = static_cast<int>(files_l_.size());
    const cv::Mat first = readRgb8(files_l_[0], "left image", true);
    view_ = first.size();
  } else {
    cap_l_ = openVideo(o_.left, "--left");
    fps_ = cap_l_->get(cv::CAP_PROP_FPS);
    if (!(fps_ > 0) || !std::isfinite(fps_)) fps_ = 25.0;
    total_ = frameCount(*cap_l_);
    const cv::Size full(static_cast<int>(cap_l_->get(cv::CAP_PROP_FRAME_WIDTH)),
                        static_cast<int>(cap_l_->get(cv::CAP_PROP_FRAME_HEIGHT)));
    if (o_.layout == StereoLayout::TopBottom) {
      if (full.height % 2 != 0)
        throw Error(
            fmt::format("--left {}: {}x{} frames cannot hold two views stacked top-bottom (odd height)",
                        o_.left.string(), full.width, full.height));
      view_ = {full.width, full.height / 2};
    } else if (o_.layout == StereoLayout::SideBySide) {
      if (full.width % 2 != 0)
        throw Error(fmt::format("--left {}: {}x{} frames cannot hold two views side by side (odd width)",
                                o_.left.string(), full.width, full.height));
      view_ = {full.width / 2, full.height};
    } else {
      view_ = full;
      cap_r_ = openVideo(o_.right, "--right");
      const cv::Size r(static_cast<int>(cap_r_->get(cv::CAP_PROP_FRAME_WIDTH)),
                       static_cast<int>(cap_r_->get(cv::CAP_PROP_FRAME_HEIGHT)));
      if (r != full)
        throw Error(fmt::format("--left {} is {}x{} but --right {} is {}x{}: the views must have one size",
                                o_.left.string(), full.width, full.height, o_.right.string(), r.width,
                                r.height));
      const int nr = frameCount(*cap_r_);
      if (total_ > 0 && nr > 0) total_ = std::min(total_, nr);
    }
  }
  if (total_ > 0 && o_.start >= total_) {
    throw Error(fmt::format("--start {}: {} holds only {} frames", o_.start, o_.left.string(), total_));
  }
}

StereoFrameSource::~StereoFrameSource() = default;

int StereoFrameSource::selectedFrames() const {
  if (total_ < 0) return o_.frames > 0 ? o_.frames : -1;
  const int n = (total_ - o_.start + o_.stride - 1) / o_.stride;
  return o_.frames > 0 ? std::min(n, o_.frames) : n;
}

std::string StereoFrameSource::describe() const {
  if (o_.right.empty()) return fmt::format("{} ({})", o_.left.string(), stereoLayoutName(o_.layout));
  return fmt::format("{} + {} ({})", o_.left.string(), o_.right.string(), stereoLayoutName(o_.layout));
}

bool StereoFrameSource::readRaw(int index, cv::Mat& left, cv::Mat& right) {
  if (o_.layout == StereoLayout::Folders) {
    if (index >= total_) return false;
    left = readRgb8(files_l_[index], "left image", true);
    right = readRgb8(files_r_[index], "right image", true);
    requireSameSize(left, right, files_l_[index].string(), files_r_[index].string());
    if (left.size() != view_) {
      throw Error(fmt::format("{}: {}x{}, but the first image of --left is {}x{}", files_l_[index].string(),
                              left.cols, left.rows, view_.width, view_.height));
    }
    return true;
  }
  const auto broken = [&](const fs::path& file) {
    return Error(
        fmt::format("{}: frame {} cannot be decoded (the video is truncated or corrupt; it announces {} "
                    "frames)",
                    file.string(), index, total_));
  };
  cv::Mat bgr;
  if (!cap_l_->read(bgr) || bgr.empty()) {
    if (total_ < 0 || index >= total_) return false;
    throw broken(o_.left);
  }
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  switch (o_.layout) {
    case StereoLayout::TopBottom:
      left = rgb.rowRange(0, view_.height).clone();
      right = rgb.rowRange(view_.height, 2 * view_.height).clone();
      break;
    case StereoLayout::SideBySide:
      left = rgb.colRange(0, view_.width).clone();
      right = rgb.colRange(view_.width, 2 * view_.width).clone();
      break;
    default: {
      left = rgb;
      cv::Mat bgr_r;
      if (!cap_r_->read(bgr_r) || bgr_r.empty()) {
        if (total_ < 0 || index >= total_) return false;
        throw broken(o_.right);
      }
      cv::cvtColor(bgr_r, right, cv::COLOR_BGR2RGB);
    }
  }
  return true;
}

bool StereoFrameSource::next(StereoFrame& frame) {
  if (o_.frames > 0 && given_ >= o_.frames) return false;
  const int want = o_.start + given_ * o_.stride;
  if (total_ >= 0 && want >= total_) return false;
  cv::Mat l, r;
  if (o_.layout == StereoLayout::Folders) {
    position_ = want;
  } else {
    // Decode and drop the frames before `want` (grab() is exact where seeking is not for every codec).
    for (; position_ < want; ++position_) {
      if (!cap_l_->grab() || (cap_r_ && !cap_r_->grab())) {
        if (total_ < 0) return false;
        throw Error(
            fmt::format("{}: frame {} cannot be decoded (the video is truncated or corrupt; it announces "
                        "{} frames)",
                        o_.left.string(), position_, total_));
      }
    }
  }
  if (!readRaw(want, l, r)) return false;
  ++position_;
  ++given_;
  frame.index = want;
  frame.left = std::move(l);
  frame.right = std::move(r);
  frame.name =
      o_.layout == StereoLayout::Folders ? files_l_[want].filename().string() : fmt::format("frame {}", want);
  return true;
}

VideoFileWriter::VideoFileWriter(fs::path path, double fps, cv::Size frame_size)
    : path_(std::move(path)), tmp_(tempSibling(path_)), size_(frame_size) {
  writer_ = std::make_unique<cv::VideoWriter>();
  // H.264 where FFmpeg has an encoder for it (Debian's links libx264; browsers play it), else MPEG-4 part 2.
  bool ok = false;
  for (const int fourcc :
       {cv::VideoWriter::fourcc('a', 'v', 'c', '1'), cv::VideoWriter::fourcc('m', 'p', '4', 'v')}) {
    if ((ok = writer_->open(tmp_.string(), cv::CAP_FFMPEG, fourcc, fps, size_, true))) break;
  }
  if (!ok) {
    std::error_code ec;
    fs::remove(tmp_, ec);
    throw Error(
        fmt::format("{}: cannot write an H.264 or MPEG-4 video of {}x{} at {} fps (OpenCV's FFmpeg backend)",
                    path_.string(), size_.width, size_.height, fps));
  }
}

VideoFileWriter::~VideoFileWriter() {
  if (writer_) {
    writer_->release();
    std::error_code ec;
    fs::remove(tmp_, ec);
  }
}

void VideoFileWriter::write(const cv::Mat& rgb) {
  if (!writer_) throw Error(fmt::format("{}: written after close()", path_.string()));
  if (rgb.size() != size_ || rgb.type() != CV_8UC3) {
    throw Error(fmt::format("{}: frame {} is {}x{} (type {}), the video is {}x{} CV_8UC3", path_.string(),
                            frames_, rgb.cols, rgb.rows, rgb.type(), size_.width, size_.height));
  }
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  writer_->write(bgr);
  ++frames_;
}

void VideoFileWriter::close() {
  if (!writer_) return;
  writer_->release();
  writer_.reset();
  std::error_code ec;
  fs::rename(tmp_, path_, ec);
  if (ec) {
    fs::remove(tmp_, ec);
    throw Error(fmt::format("{}: cannot move the finished video into place", path_.string()));
  }
}

int countVideoFrames(const fs::path& path, cv::Mat* first) {
  cv::VideoCapture cap(path.string(), cv::CAP_FFMPEG);
  if (!cap.isOpened()) throw Error(fmt::format("{}: cannot be opened as a video", path.string()));
  int n = 0;
  cv::Mat bgr;
  while (cap.read(bgr)) {
    if (n == 0 && first != nullptr) cv::cvtColor(bgr, *first, cv::COLOR_BGR2RGB);
    ++n;
  }
  return n;
}

}  // namespace endodepth::data
