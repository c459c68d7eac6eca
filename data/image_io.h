// 8-bit image I/O for stereo pairs and masks. Images in memory are RGB (not OpenCV's BGR), CV_8UC3; masks are
// CV_8UC1. Readers throw endodepth::Error naming the file and the problem; writers are atomic.
#pragma once

#include <opencv2/core.hpp>

#include "data/fs.h"

namespace endodepth::data {

// cv::imread with the problems named: an OpenCV exception (e.g. an image over OpenCV's pixel limit) becomes an
// Error naming the file, and what the codec libraries print on stderr while decoding ("libpng error: ...") goes
// into the error message instead of appearing on its own. Returns an empty Mat when the file cannot be decoded
// and the codec said nothing; `why` then holds the codec's words, if any.
cv::Mat decodeImage(const fs::path& path, int flags, std::string_view what, std::string* why = nullptr);
// The same for an image held in memory (cv::imdecode), e.g. a member of an archive; `name` is what the
// messages call it ("scene_points.tar.gz: scene_points000012.tiff").
cv::Mat decodeImageBytes(std::string_view bytes, int flags, std::string_view what, const std::string& name);

// Reads a colour image (PNG, JPG, TIFF, ...) as CV_8UC3 RGB. Accepts 3- and 4-channel files (alpha is
// dropped) and 16-bit colour (scaled to 8 bit). A greyscale file is an error unless `allow_gray` (then it is
// replicated to 3 channels). `what` names the role of the file in error messages ("left image").
cv::Mat readRgb8(const fs::path& path, std::string_view what = "image", bool allow_gray = false);

// Reads a single-channel 8-bit mask (any non-zero value is kept as is). Colour masks are an error.
cv::Mat readMask8(const fs::path& path, std::string_view what = "mask");

// Writes an 8-bit RGB (CV_8UC3) or single-channel (CV_8UC1) image atomically; the format follows the
// extension.
void writeImage8(const fs::path& path, const cv::Mat& img);

// Throws when the two images differ in size, naming both files (or roles).
void requireSameSize(const cv::Mat& a, const cv::Mat& b, std::string_view what_a, std::string_view what_b);

}  // namespace endodepth::data
