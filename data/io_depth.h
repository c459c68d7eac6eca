// Float depth and disparity map I/O.
//
// In memory a map is CV_32FC1 (or CV_32FC3 for point maps), rows top-down. File formats:
//  - PFM  ("Pf" 1 channel / "PF" 3 channels, float32, rows bottom-up, negative scale = little endian).
//  Infinite or
//         NaN values (Middlebury's "unknown") are read as they are; use validMask()/sanitizeInvalid().
//  - EXR  (OpenEXR scanline file; the reader takes channel Z, else Y, else R, else the only channel; the
//  writer
//         writes one float32 channel "Z" with ZIP compression).
//  - TIFF (32-bit float, 1 or 3 channels, read and written through OpenCV; 3-channel files keep the file's
//  channel
//         order, i.e. X,Y,Z for SCARED's left_depth_map.tiff).
//  - PNG  (16-bit unsigned, value = round(map * scale), 0 = invalid; SCARED toolkit depth uses scale 256,
//  Hamlyn
//         uses scale 1, i.e. millimetres).
// Every reader throws endodepth::Error naming the file and the problem; every writer is atomic.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <string_view>

#include "data/fs.h"

namespace endodepth::data {

cv::Mat readPfm(const fs::path& path);
void writePfm(const fs::path& path, const cv::Mat& map);  // CV_32FC1 or CV_32FC3

cv::Mat readExr(const fs::path& path);
void writeExr(const fs::path& path, const cv::Mat& map);  // CV_32FC1

cv::Mat readFloatTiff(const fs::path& path);  // CV_32FC1 or CV_32FC3
// The same for a TIFF held in memory (an archive member); `name` is what the messages call it.
cv::Mat decodeFloatTiff(std::string_view bytes, const std::string& name);
void writeFloatTiff(const fs::path& path, const cv::Mat& map);
// The TIFF file writeFloatTiff writes, as bytes (an archive member); `name` is what the messages call it.
std::string encodeFloatTiff(const cv::Mat& map, const std::string& name);

// 16-bit PNG with a scale: map = value / scale, value 0 -> 0 (invalid).
cv::Mat readPng16(const fs::path& path, double scale);
// Writes round(map * scale); invalid values (non-finite or <= 0) become 0; values above 65535 are an error.
void writePng16(const fs::path& path, const cv::Mat& map, double scale);

// Dispatch on the extension (.pfm, .exr, .tif/.tiff, .png with `png_scale`). Returns CV_32FC1; a 3-channel
// file is an error here (use readFloatTiff/readPfm for point maps).
cv::Mat readFloatMap(const fs::path& path, double png_scale = 1.0);
void writeFloatMap(const fs::path& path, const cv::Mat& map, double png_scale = 1.0);

// 255 where the value is finite and > 0, else 0 (CV_8UC1).
cv::Mat validMask(const cv::Mat& map);
// Sets every invalid value (non-finite or <= 0) to 0 in place and returns the number of valid pixels.
std::size_t sanitizeInvalid(cv::Mat& map);

}  // namespace endodepth::data
