#include "data/io_depth.h"

#include <ImfChannelList.h>
#include <ImfFrameBuffer.h>
#include <ImfHeader.h>
#include <ImfInputFile.h>
#include <ImfOutputFile.h>
#include <fmt/format.h>

#include <bit>
#include <cmath>
#include <cstring>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "data/image_io.h"
#include "runtime/error.h"

namespace endodepth::data {

namespace {

[[noreturn]] void fail(const fs::path& path, const std::string& msg) {
  throw Error(fmt::format("{}: {}", path.string(), msg));
}

void requireFloatMap(const fs::path& path, const cv::Mat& map, bool allow3) {
  if (map.empty()) fail(path, "cannot write an empty map");
  if (map.depth() != CV_32F || !(map.channels() == 1 || (allow3 && map.channels() == 3))) {
    fail(path, allow3 ? "expected a CV_32FC1 or CV_32FC3 map" : "expected a CV_32FC1 map");
  }
}

}  // namespace

// ---------------------------------------------------------------------------------------------------- PFM
cv::Mat readPfm(const fs::path& path) {
  const std::string bytes = readFile(path, "PFM");
  std::size_t pos = 0;
  auto token = [&]() {
    while (pos < bytes.size() && std::isspace(static_cast<unsigned char>(bytes[pos]))) ++pos;
    const std::size_t start = pos;
    while (pos < bytes.size() && !std::isspace(static_cast<unsigned char>(bytes[pos]))) ++pos;
    return bytes.substr(start, pos - start);
  };
  const std::string magic = token();
  int channels = 0;
  if (magic == "Pf") {
    channels = 1;
  } else if (magic == "PF") {
    channels = 3;
  } else {
    fail(path, fmt::format("not a PFM file (header '{}', expected 'Pf' or 'PF')", magic.substr(0, 8)));
  }
  int w = 0, h = 0;
  double scale = 0;
  try {
    w = std::stoi(token());
    h = std::stoi(token());
    scale = std::stod(token());
  } catch (const std::exception&) {
    fail(path, "malformed PFM header (width, height, scale)");
  }
  if (w <= 0 || h <= 0 || w > 1 << 16 || h > 1 << 16) fail(path, fmt::format("invalid PFM size {}x{}", w, h));
  if (scale == 0 || !std::isfinite(scale)) fail(path, "invalid PFM scale (must be non-zero)");
  ++pos;  // exactly one whitespace character after the scale
  const std::size_t need = static_cast<std::size_t>(w) * h * channels * sizeof(float);
  if (bytes.size() < pos + need) {
    fail(path, fmt::format("truncated PFM: {} data bytes, expected {} for {}x{}x{}", bytes.size() - pos, need,
                           w, h, channels));
  }
  const bool little = scale < 0;
  const bool swap = little != (std::endian::native == std::endian::little);
  cv::Mat out(h, w, CV_MAKETYPE(CV_32F, channels));
  const std::size_t row_bytes = static_cast<std::size_t>(w) * channels * sizeof(float);
  for (int r = 0; r < h; ++r) {
    // PFM rows run bottom-up.
    std::memcpy(out.ptr(h - 1 - r), bytes.data() + pos + r * row_bytes, row_bytes);
    if (swap) {
      auto* p = reinterpret_cast<std::uint32_t*>(out.ptr(h - 1 - r));
      for (int i = 0; i < w * channels; ++i) p[i] = __builtin_bswap32(p[i]);
    }
  }
  return out;
}

void writePfm(const fs::path& path, const cv::Mat& map) {
  requireFloatMap(path, map, true);
  std::string bytes = fmt::format("{}\n{} {}\n-1\n", map.channels() == 1 ? "Pf" : "PF", map.cols, map.rows);
  const std::size_t row_bytes = static_cast<std::size_t>(map.cols) * map.channels() * sizeof(float);
  const std::size_t header = bytes.size();
  bytes.resize(header + row_bytes * map.rows);
  static_assert(std::endian::native == std::endian::little, "PFM writer assumes a little-endian host");
  for (int r = 0; r < map.rows; ++r) {
    std::memcpy(bytes.data() + header + r * row_bytes, map.ptr(map.rows - 1 - r), row_bytes);
  }
  writeFileAtomic(path, bytes);
}

// ---------------------------------------------------------------------------------------------------- EXR
cv::Mat readExr(const fs::path& path) {
  requireFile(path, "EXR");
  try {
    Imf::InputFile file(path.string().c_str());
    const Imath::Box2i dw = file.header().dataWindow();
    const std::int64_t w64 = std::int64_t{dw.max.x} - dw.min.x + 1,
                       h64 = std::int64_t{dw.max.y} - dw.min.y + 1;
    if (w64 <= 0 || h64 <= 0 || w64 > 65536 || h64 > 65536 || w64 * h64 > (std::int64_t{1} << 28)) {
      fail(path,
           fmt::format("EXR data window of {}x{} pixels is empty or implausibly large (corrupt header?)", w64,
                       h64));
    }
    const int w = static_cast<int>(w64), h = static_cast<int>(h64);
    const Imf::ChannelList& channels = file.header().channels();
    std::string name;
    for (const char* c : {"Z", "Y", "R"}) {
      if (channels.findChannel(c)) {
        name = c;
        break;
      }
    }
    if (name.empty()) {
      int n = 0;
      for (auto it = channels.begin(); it != channels.end(); ++it, ++n) name = it.name();
      if (n != 1) fail(path, fmt::format("EXR has {} channels and none named Z, Y or R", n));
    }
    cv::Mat out(h, w, CV_32F);
    Imf::FrameBuffer fb;
    char* base =
        reinterpret_cast<char*>(out.ptr<float>()) -
        (static_cast<std::ptrdiff_t>(dw.min.x) + static_cast<std::ptrdiff_t>(dw.min.y) * w) * sizeof(float);
    fb.insert(name.c_str(), Imf::Slice(Imf::FLOAT, base, sizeof(float), sizeof(float) * w));
    file.setFrameBuffer(fb);
    file.readPixels(dw.min.y, dw.max.y);
    return out;
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    fail(path, fmt::format("cannot read EXR: {}", e.what()));
  }
}

void writeExr(const fs::path& path, const cv::Mat& map) {
  requireFloatMap(path, map, false);
  const cv::Mat m = map.isContinuous() ? map : map.clone();
  writeAtomic(path, [&](const fs::path& tmp) {
    try {
      Imf::Header header(m.cols, m.rows);
      header.compression() = Imf::ZIP_COMPRESSION;
      header.channels().insert("Z", Imf::Channel(Imf::FLOAT));
      Imf::OutputFile file(tmp.string().c_str(), header);
      Imf::FrameBuffer fb;
      fb.insert("Z", Imf::Slice(Imf::FLOAT, const_cast<char*>(reinterpret_cast<const char*>(m.ptr<float>())),
                                sizeof(float), sizeof(float) * m.cols));
      file.setFrameBuffer(fb);
      file.writePixels(m.rows);
    } catch (const Error&) {
      throw;
    } catch (const std::exception& e) {
      throw Error(fmt::format("OpenEXR: {}", e.what()));
    }
  });
}

// ---------------------------------------------------------------------------------------------------- TIFF
namespace {
// Checks a decoded float TIFF and puts its channels in the file's order.
cv::Mat finishFloatTiff(cv::Mat m, const fs::path& what) {
  if (m.empty()) fail(what, "cannot decode TIFF");
  if (m.depth() != CV_32F) {
    fail(what, fmt::format("expected a 32-bit float TIFF, got OpenCV depth code {} with {} channels",
                           m.depth(), m.channels()));
  }
  if (m.channels() != 1 && m.channels() != 3) {
    fail(what, fmt::format("expected 1 or 3 channels, got {}", m.channels()));
  }
  // OpenCV hands 3-channel TIFFs over in BGR order; restore the file's order (X, Y, Z for SCARED point maps).
  if (m.channels() == 3) cv::cvtColor(m, m, cv::COLOR_BGR2RGB);
  return m;
}
}  // namespace

cv::Mat readFloatTiff(const fs::path& path) {
  return finishFloatTiff(decodeImage(path, cv::IMREAD_UNCHANGED, "TIFF"), path);
}

cv::Mat decodeFloatTiff(std::string_view bytes, const std::string& name) {
  return finishFloatTiff(decodeImageBytes(bytes, cv::IMREAD_UNCHANGED, "TIFF", name), name);
}

std::string encodeFloatTiff(const cv::Mat& map, const std::string& name) {
  requireFloatMap(name, map, true);
  // OpenCV writes 3-channel data as BGR (swap so the file holds our channel order) and would pick the lossy
  // SGILOG codec for CV_32FC3; ask for lossless Deflate (32946) instead.
  cv::Mat out;  // a new buffer, never a header of `map`
  if (map.channels() == 3) {
    cv::cvtColor(map, out, cv::COLOR_RGB2BGR);
  } else {
    out = map;
  }
  std::vector<uchar> bytes;
  if (!cv::imencode(".tiff", out, bytes, {cv::IMWRITE_TIFF_COMPRESSION, 32946}))
    throw Error(fmt::format("cannot write {}: the TIFF encoder failed", name));
  return {bytes.begin(), bytes.end()};
}

void writeFloatTiff(const fs::path& path, const cv::Mat& map) {
  writeFileAtomic(path, encodeFloatTiff(map, path.string()));
}

// ---------------------------------------------------------------------------------------------------- PNG 16
cv::Mat readPng16(const fs::path& path, double scale) {
  requireFile(path, "16-bit PNG");
  if (!(scale > 0) || !std::isfinite(scale)) fail(path, "PNG depth scale must be a positive number");
  cv::Mat m = decodeImage(path, cv::IMREAD_UNCHANGED, "16-bit PNG");
  if (m.empty()) fail(path, "cannot decode PNG");
  if (m.channels() != 1)
    fail(path, fmt::format("expected a single-channel 16-bit PNG, got {} channels", m.channels()));
  if (m.depth() != CV_16U) fail(path, "expected a 16-bit PNG (depth/disparity), got 8-bit");
  cv::Mat out;
  m.convertTo(out, CV_32F, 1.0 / scale);
  return out;
}

void writePng16(const fs::path& path, const cv::Mat& map, double scale) {
  requireFloatMap(path, map, false);
  if (!(scale > 0) || !std::isfinite(scale)) fail(path, "PNG depth scale must be a positive number");
  cv::Mat out(map.size(), CV_16U);
  for (int r = 0; r < map.rows; ++r) {
    const float* s = map.ptr<float>(r);
    auto* d = out.ptr<std::uint16_t>(r);
    for (int c = 0; c < map.cols; ++c) {
      const double v = static_cast<double>(s[c]) * scale;
      if (!std::isfinite(s[c]) || s[c] <= 0) {
        d[c] = 0;
      } else if (v > 65535.5) {
        fail(path,
             fmt::format("value {} at ({}, {}) times scale {} does not fit 16 bits", s[c], c, r, scale));
      } else {
        d[c] = static_cast<std::uint16_t>(std::lround(v));
      }
    }
  }
  writeAtomic(path, [&](const fs::path& tmp) {
    if (!cv::imwrite(tmp.string(), out)) throw Error("the PNG encoder failed");
  });
}

// ----------------------------------------------------------------------------------------------------
// dispatch
cv::Mat readFloatMap(const fs::path& path, double png_scale) {
  const std::string ext = lowerExt(path);
  cv::Mat m;
  if (ext == ".pfm") {
    m = readPfm(path);
  } else if (ext == ".exr") {
    m = readExr(path);
  } else if (ext == ".tif" || ext == ".tiff") {
    m = readFloatTiff(path);
  } else if (ext == ".png") {
    m = readPng16(path, png_scale);
  } else {
    fail(path, "unknown depth/disparity format (expected .pfm, .exr, .tif, .tiff or 16-bit .png)");
  }
  if (m.channels() != 1)
    fail(path, fmt::format("expected a single-channel map, got {} channels", m.channels()));
  return m;
}

void writeFloatMap(const fs::path& path, const cv::Mat& map, double png_scale) {
  const std::string ext = lowerExt(path);
  if (ext == ".pfm") {
    writePfm(path, map);
  } else if (ext == ".exr") {
    writeExr(path, map);
  } else if (ext == ".tif" || ext == ".tiff") {
    writeFloatTiff(path, map);
  } else if (ext == ".png") {
    writePng16(path, map, png_scale);
  } else {
    fail(path, "unknown depth/disparity format (expected .pfm, .exr, .tif, .tiff or .png)");
  }
}

cv::Mat validMask(const cv::Mat& map) {
  CV_Assert(map.type() == CV_32FC1);
  cv::Mat mask(map.size(), CV_8U);
  for (int r = 0; r < map.rows; ++r) {
    const float* s = map.ptr<float>(r);
    auto* d = mask.ptr<std::uint8_t>(r);
    for (int c = 0; c < map.cols; ++c) d[c] = (std::isfinite(s[c]) && s[c] > 0) ? 255 : 0;
  }
  return mask;
}

std::size_t sanitizeInvalid(cv::Mat& map) {
  CV_Assert(map.type() == CV_32FC1);
  std::size_t n = 0;
  for (int r = 0; r < map.rows; ++r) {
    float* s = map.ptr<float>(r);
    for (int c = 0; c < map.cols; ++c) {
      if (std::isfinite(s[c]) && s[c] > 0) {
        ++n;
      } else {
        s[c] = 0.0f;
      }
    }
  }
  return n;
}

}  // namespace endodepth::data
