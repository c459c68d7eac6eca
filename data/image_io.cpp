#include "data/image_io.h"

#include <fmt/format.h>

#include <unistd.h>

#include <cstdio>
#include <functional>
#include <mutex>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "runtime/error.h"

namespace endodepth::data {
namespace {

// Runs `f` with the process's stderr sent to a temporary file and returns what was written there. Decoding is
// serialised by the mutex (no part of endodepth decodes images from several threads at once).
template <typename F>
std::string captureStderr(F&& f) {
  static std::mutex mutex;
  std::lock_guard<std::mutex> lock(mutex);
  std::FILE* tmp = std::tmpfile();
  if (tmp == nullptr) {
    f();
    return {};
  }
  std::fflush(stderr);
  const int saved = ::dup(STDERR_FILENO);
  ::dup2(::fileno(tmp), STDERR_FILENO);
  auto restore = [&] {
    std::fflush(stderr);
    ::dup2(saved, STDERR_FILENO);
    ::close(saved);
  };
  try {
    f();
  } catch (...) {
    restore();
    std::fclose(tmp);
    throw;
  }
  restore();
  std::string text;
  std::rewind(tmp);
  char buf[512];
  std::size_t n = 0;
  while ((n = std::fread(buf, 1, sizeof buf, tmp)) > 0 && text.size() < 4096) text.append(buf, n);
  std::fclose(tmp);
  while (!text.empty() && (text.back() == '\n' || text.back() == '\r')) text.pop_back();
  for (char& c : text)
    if (c == '\n') c = ';';
  return text;
}

}  // namespace

namespace {
// cv::imread / cv::imdecode behind `decode`, with OpenCV's exceptions and the codecs' stderr turned into
// messages naming `name`.
cv::Mat decodeWith(const std::function<cv::Mat()>& decode, std::string_view what, const std::string& name,
                   std::string* why) {
  cv::Mat m;
  std::string cv_error;
  const std::string said = captureStderr([&] {
    try {
      m = decode();
    } catch (const cv::Exception& e) {
      cv_error = e.err.empty() ? e.what() : e.err;
    }
  });
  if (!cv_error.empty()) {
    const bool too_big = cv_error.find("CV_IO_MAX_IMAGE_PIXELS") != std::string::npos;
    throw Error(fmt::format("{}: cannot decode {}: {}", what, name,
                            too_big ? "the image is larger than OpenCV's limit of 2^30 pixels "
                                      "(OPENCV_IO_MAX_IMAGE_PIXELS)"
                                    : cv_error));
  }
  if (m.empty()) {
    if (why != nullptr) *why = said;
    if (!said.empty()) throw Error(fmt::format("{}: cannot decode {}: {}", what, name, said));
    return m;
  }
  if (!said.empty()) std::fprintf(stderr, "endodepth: note: %s: %s\n", name.c_str(), said.c_str());
  return m;
}
}  // namespace

cv::Mat decodeImage(const fs::path& path, int flags, std::string_view what, std::string* why) {
  requireFile(path, what);
  return decodeWith([&] { return cv::imread(path.string(), flags); }, what, path.string(), why);
}

cv::Mat decodeImageBytes(std::string_view bytes, int flags, std::string_view what, const std::string& name) {
  if (bytes.empty()) throw Error(fmt::format("{}: {} is empty", what, name));
  // imdecode takes a non-const Mat header; it only reads the buffer.
  const cv::Mat buf(1, static_cast<int>(bytes.size()), CV_8U, const_cast<char*>(bytes.data()));
  cv::Mat m = decodeWith([&] { return cv::imdecode(buf, flags); }, what, name, nullptr);
  if (m.empty()) throw Error(fmt::format("{}: cannot decode {}", what, name));
  return m;
}

cv::Mat readRgb8(const fs::path& path, std::string_view what, bool allow_gray) {
  cv::Mat raw = decodeImage(path, cv::IMREAD_UNCHANGED, what);
  if (raw.empty()) throw Error(fmt::format("{}: cannot decode image {}", what, path.string()));
  if (raw.depth() == CV_16U) {
    raw.convertTo(raw, CV_8U, 1.0 / 257.0);
  } else if (raw.depth() != CV_8U) {
    throw Error(fmt::format("{}: {} has an unsupported pixel type (expected 8- or 16-bit), got depth code {}",
                            what, path.string(), raw.depth()));
  }
  cv::Mat rgb;
  switch (raw.channels()) {
    case 3:
      cv::cvtColor(raw, rgb, cv::COLOR_BGR2RGB);
      break;
    case 4:
      cv::cvtColor(raw, rgb, cv::COLOR_BGRA2RGB);
      break;
    case 1:
      if (!allow_gray) {
        throw Error(fmt::format("{}: {} has 1 channel; expected a colour image with 3 or 4 channels", what,
                                path.string()));
      }
      cv::cvtColor(raw, rgb, cv::COLOR_GRAY2RGB);
      break;
    default:
      throw Error(
          fmt::format("{}: {} has {} channels; expected 3 or 4", what, path.string(), raw.channels()));
  }
  return rgb;
}

cv::Mat readMask8(const fs::path& path, std::string_view what) {
  cv::Mat raw = decodeImage(path, cv::IMREAD_UNCHANGED, what);
  if (raw.empty()) throw Error(fmt::format("{}: cannot decode image {}", what, path.string()));
  if (raw.channels() != 1) {
    throw Error(
        fmt::format("{}: {} has {} channels; a mask must have 1", what, path.string(), raw.channels()));
  }
  if (raw.depth() == CV_16U) raw.convertTo(raw, CV_8U, 1.0 / 257.0);
  if (raw.depth() != CV_8U) throw Error(fmt::format("{}: {} is not an 8-bit mask", what, path.string()));
  return raw;
}

void writeImage8(const fs::path& path, const cv::Mat& img) {
  if (img.empty() || img.depth() != CV_8U || (img.channels() != 1 && img.channels() != 3)) {
    throw Error(fmt::format("cannot write {}: expected an 8-bit image with 1 or 3 channels", path.string()));
  }
  cv::Mat out;  // a new buffer: converting into a header of `img` would swap the caller's pixels in place
  if (img.channels() == 3) {
    cv::cvtColor(img, out, cv::COLOR_RGB2BGR);
  } else {
    out = img;
  }
  writeAtomic(path, [&](const fs::path& tmp) {
    if (!cv::imwrite(tmp.string(), out)) throw Error("the image encoder failed");
  });
}

void requireSameSize(const cv::Mat& a, const cv::Mat& b, std::string_view what_a, std::string_view what_b) {
  if (a.size() != b.size()) {
    throw Error(fmt::format("size mismatch: {} is {}x{} but {} is {}x{}", what_a, a.cols, a.rows, what_b,
                            b.cols, b.rows));
  }
}

}  // namespace endodepth::data
