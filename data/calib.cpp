#include "data/calib.h"

#include <fmt/format.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <nlohmann/json.hpp>
#include <opencv2/calib3d.hpp>
#include <sstream>

#include "runtime/error.h"

namespace endodepth::data {

namespace {

bool allFinite(const cv::Mat& m) {
  cv::Mat d;
  m.convertTo(d, CV_64F);
  for (auto it = d.begin<double>(); it != d.end<double>(); ++it) {
    if (!std::isfinite(*it)) return false;
  }
  return true;
}

cv::Mat readMatKey(const cv::FileStorage& fsto, const fs::path& path,
                   std::initializer_list<const char*> names, bool required = true) {
  for (const char* n : names) {
    const cv::FileNode node = fsto[n];
    if (node.empty() || node.isNone()) continue;
    // OpenCV allocates rows x cols (a missing or non-numeric 'rows' reads as INT_MAX) or 'sizes' before it
    // compares them with the number of values: check the claimed size first.
    if (node.isMap()) {
      const int rows = static_cast<int>(node["rows"]), cols = static_cast<int>(node["cols"]);
      const std::size_t values = node["data"].size();
      if (!node["sizes"].empty() || rows < 0 || cols < 0 ||
          static_cast<std::uint64_t>(rows) * static_cast<std::uint64_t>(cols) > values) {
        throw Error(fmt::format("{}: key '{}' is not a 2-D matrix of its values ({}x{}, {} values)",
                                path.string(), n, rows, cols, values));
      }
    }
    cv::Mat m;
    try {
      node >> m;
    } catch (const cv::Exception& e) {
      throw Error(fmt::format("{}: key '{}' is not a valid opencv-matrix: {}", path.string(), n,
                              e.err.find("nelems") != std::string::npos
                                  ? std::string("the number of values in 'data' is not rows x cols")
                                  : e.err));
    } catch (const std::exception& e) {
      throw Error(fmt::format("{}: key '{}' is not a matrix: {}", path.string(), n, e.what()));
    }
    if (m.empty())
      throw Error(fmt::format("{}: key '{}' is empty or not an opencv-matrix", path.string(), n));
    if (m.channels() != 1) {
      throw Error(fmt::format("{}: key '{}' must be a single-channel matrix, got {} channels", path.string(),
                              n, m.channels()));
    }
    cv::Mat d;
    m.convertTo(d, CV_64F);
    return d;
  }
  if (required) {
    std::string list;
    for (const char* n : names) list += (list.empty() ? "" : " or ") + std::string("'") + n + "'";
    throw Error(fmt::format("{}: missing calibration key {}", path.string(), list));
  }
  return {};
}

void requireShape(const cv::Mat& m, int rows, int cols, const std::string& where, const char* key) {
  if (m.rows != rows || m.cols != cols) {
    throw Error(fmt::format("{}: key '{}' must be {}x{}, got {}x{}", where, key, rows, cols, m.rows, m.cols));
  }
}

void requireFinite(const cv::Mat& m, const std::string& where, const char* key) {
  if (!m.empty() && !allFinite(m))
    throw Error(fmt::format("{}: key '{}' has a non-finite value", where, key));
}

nlohmann::json matToJson(const cv::Mat& m) {
  nlohmann::json rows = nlohmann::json::array();
  cv::Mat d;
  m.convertTo(d, CV_64F);
  for (int r = 0; r < d.rows; ++r) {
    nlohmann::json row = nlohmann::json::array();
    for (int c = 0; c < d.cols; ++c) row.push_back(d.at<double>(r, c));
    rows.push_back(row);
  }
  return rows;
}

cv::Mat jsonToMat(const nlohmann::json& j, const fs::path& path, const char* key, int rows, int cols) {
  if (!j.is_array() || static_cast<int>(j.size()) != rows) {
    throw Error(fmt::format("{}: key '{}' must be a {}x{} array of arrays", path.string(), key, rows, cols));
  }
  cv::Mat m(rows, cols, CV_64F);
  for (int r = 0; r < rows; ++r) {
    if (!j[r].is_array() || static_cast<int>(j[r].size()) != cols) {
      throw Error(
          fmt::format("{}: key '{}' must be a {}x{} array of arrays", path.string(), key, rows, cols));
    }
    for (int c = 0; c < cols; ++c) {
      if (!j[r][c].is_number()) throw Error(fmt::format("{}: key '{}' has a non-number", path.string(), key));
      m.at<double>(r, c) = j[r][c].get<double>();
    }
  }
  requireFinite(m, path.string(), key);
  return m;
}

double jsonNumber(const nlohmann::json& j, const fs::path& path, const char* key) {
  if (!j.contains(key)) throw Error(fmt::format("{}: missing calibration key '{}'", path.string(), key));
  if (!j[key].is_number()) throw Error(fmt::format("{}: key '{}' must be a number", path.string(), key));
  const double v = j[key].get<double>();
  if (!std::isfinite(v)) throw Error(fmt::format("{}: key '{}' is not finite", path.string(), key));
  return v;
}

// An image size read as a double, as an int; a value outside int's range (undefined behaviour in a cast) is an
// error. Negative values are left to Camera::validate.
int imageSize(double v, const std::string& where, const char* key) {
  if (!(v > -2147483648.0 && v < 2147483648.0)) {
    throw Error(fmt::format("{}: key '{}' is not an image size (got {})", where, key, v));
  }
  return static_cast<int>(v);
}

// All numbers in a text (for Hamlyn's loosely formatted intrinsics.txt): [-+]digits[.digits][e[-+]digits],
// [-+].digits, [-+]nan, [-+]inf (not followed by a letter, digit or '_'). Scanned by hand: std::regex recurses
// once per character and overflows the stack on a long run of digits, and std::stod throws std::out_of_range
// for 1e999; strtod gives +-inf (rejected as non-finite by the callers) or a denormal.
std::vector<double> numbersIn(const std::string& text) {
  const std::size_t n = text.size();
  auto digit = [&](std::size_t k) { return k < n && std::isdigit(static_cast<unsigned char>(text[k])) != 0; };
  auto word = [&](std::size_t k) {
    return k < n && (std::isalnum(static_cast<unsigned char>(text[k])) != 0 || text[k] == '_');
  };
  auto named = [&](std::size_t k, const char* w) {
    for (int i = 0; i < 3; ++i) {
      if (k + i >= n || std::tolower(static_cast<unsigned char>(text[k + i])) != w[i]) return false;
    }
    return !word(k + 3);
  };
  std::vector<double> out;
  std::size_t i = 0;
  while (i < n) {
    std::size_t j = i + ((text[i] == '-' || text[i] == '+') ? 1 : 0);
    std::size_t end = j;
    if (digit(j) || (j < n && text[j] == '.' && digit(j + 1))) {
      while (digit(end)) ++end;
      if (end < n && text[end] == '.') {
        ++end;
        while (digit(end)) ++end;
      }
      std::size_t e = end;
      if (e < n && (text[e] == 'e' || text[e] == 'E')) {
        ++e;
        if (e < n && (text[e] == '-' || text[e] == '+')) ++e;
        if (digit(e)) {
          while (digit(e)) ++e;
          end = e;
        }
      }
    } else if (named(j, "nan") || named(j, "inf")) {
      end = j + 3;
    } else {
      ++i;
      continue;
    }
    out.push_back(std::strtod(text.substr(i, end - i).c_str(), nullptr));
    i = end;
  }
  return out;
}

}  // namespace

// -------------------------------------------------------------------------------------------------
// StereoCalib
void validateStereoCalib(const StereoCalib& c) {
  const std::string& w = c.source.empty() ? std::string("stereo calibration") : c.source;
  requireShape(c.M1, 3, 3, w, "M1");
  requireShape(c.M2, 3, 3, w, "M2");
  requireShape(c.R, 3, 3, w, "R");
  requireShape(c.T, 3, 1, w, "T");
  for (auto [m, k] : {std::pair{&c.D1, "D1"}, std::pair{&c.D2, "D2"}}) {
    const int n = static_cast<int>(m->total());
    if (!(n == 4 || n == 5 || n == 8 || n == 12 || n == 14) || (m->rows != 1 && m->cols != 1)) {
      throw Error(
          fmt::format("{}: key '{}' must be a vector of 4, 5, 8, 12 or 14 distortion coefficients, got {}x{}",
                      w, k, m->rows, m->cols));
    }
  }
  for (auto [m, k] : {std::pair{&c.M1, "M1"}, std::pair{&c.D1, "D1"}, std::pair{&c.M2, "M2"},
                      std::pair{&c.D2, "D2"}, std::pair{&c.R, "R"}, std::pair{&c.T, "T"}}) {
    requireFinite(*m, w, k);
  }
  for (auto [m, k] : {std::pair{&c.M1, "M1"}, std::pair{&c.M2, "M2"}}) {
    if (!(m->at<double>(0, 0) > 0 && m->at<double>(1, 1) > 0)) {
      throw Error(fmt::format("{}: key '{}' must have positive focal lengths", w, k));
    }
  }
  const double det = cv::determinant(c.R);
  if (std::abs(det - 1.0) > 1e-3) {
    throw Error(fmt::format("{}: key 'R' is not a rotation matrix (determinant {:.6f})", w, det));
  }
  if (cv::norm(c.T) <= 0) throw Error(fmt::format("{}: key 'T' is zero (no baseline)", w));
}

StereoCalib loadStereoCalib(const fs::path& path) {
  requireFile(path, "stereo calibration");
  std::error_code ec;
  if (fs::file_size(path, ec) == 0 && !ec)
    throw Error(fmt::format("{}: the calibration file is empty", path.string()));
  {
    // OpenCV 4.6's XML parser reads a null pointer when the file ends inside a tag (after "type_id="): an XML file
    // must end with a tag.
    const std::string text = readFile(path, "stereo calibration");
    // OpenCV 4.6's YAML parser loops forever on some inputs with NUL bytes; no calibration text holds one.
    if (text.find('\0') != std::string::npos) {
      throw Error(fmt::format("{}: cannot parse calibration file: it holds NUL bytes (not a text file)",
                              path.string()));
    }
    const auto first = text.find_first_not_of(" \t\r\n"), last = text.find_last_not_of(" \t\r\n");
    if (first != std::string::npos && text.compare(first, 5, "<?xml") == 0 && text[last] != '>') {
      throw Error(fmt::format("{}: cannot parse calibration file: truncated XML (it does not end with a tag)",
                              path.string()));
    }
  }
  cv::FileStorage fsto;
  try {
    fsto.open(path.string(), cv::FileStorage::READ);
  } catch (const cv::Exception& e) {
    // e.err is OpenCV's own words ("Missing , between the elements"), without its source location.
    throw Error(fmt::format("{}: cannot parse calibration file: {}", path.string(), e.err));
  } catch (const std::exception& e) {  // std::length_error from OpenCV 4.6's YAML parser
    throw Error(fmt::format("{}: cannot parse calibration file: {}", path.string(), e.what()));
  }
  if (!fsto.isOpened()) throw Error(fmt::format("{}: cannot parse calibration file", path.string()));
  // fsto[key] asserts (cv::Exception) when the top level is a sequence.
  if (!fsto.root().isMap()) {
    throw Error(
        fmt::format("{}: cannot parse calibration file: the top level is not a map of keys", path.string()));
  }
  StereoCalib c;
  c.source = path.string();
  c.M1 = readMatKey(fsto, path, {"M1", "K1"});
  c.D1 = readMatKey(fsto, path, {"D1"});
  c.M2 = readMatKey(fsto, path, {"M2", "K2"});
  c.D2 = readMatKey(fsto, path, {"D2"});
  c.R = readMatKey(fsto, path, {"R"});
  c.T = readMatKey(fsto, path, {"T"});
  for (auto [m, k] : {std::pair{&c.R, "R"}, std::pair{&c.T, "T"}}) requireFinite(*m, c.source, k);
  if (c.R.total() == 3) {
    cv::Mat rot;
    cv::Rodrigues(c.R.reshape(1, 3), rot);
    c.R = rot;
  }
  if (c.T.total() == 3) c.T = c.T.reshape(1, 3);
  const cv::Mat size = readMatKey(fsto, path, {"image_size"}, false);
  if (!size.empty() && size.total() == 2 && allFinite(size)) {
    // The SCARED toolkit stores [height, width].
    c.image_size = cv::Size(imageSize(size.at<double>(1), c.source, "image_size"),
                            imageSize(size.at<double>(0), c.source, "image_size"));
  }
  validateStereoCalib(c);
  return c;
}

void writeStereoCalib(const fs::path& path, const StereoCalib& c) {
  validateStereoCalib(c);
  writeAtomic(path, [&](const fs::path& tmp) {
    cv::FileStorage out(tmp.string(), cv::FileStorage::WRITE);
    if (!out.isOpened()) throw Error("OpenCV cannot open it for writing");
    out << "M1" << c.M1 << "D1" << c.D1 << "M2" << c.M2 << "D2" << c.D2 << "R" << c.R << "T" << c.T;
    if (c.image_size.area() > 0) {
      out << "image_size" << cv::Mat(cv::Matx12d(c.image_size.height, c.image_size.width));
    }
    out.release();
  });
}

// ------------------------------------------------------------------------------------------------- Camera
void Camera::validate(std::string_view what) const {
  for (auto [v, k] : {std::pair{fx, "fx"}, std::pair{fy, "fy"}, std::pair{cx, "cx"}, std::pair{cy, "cy"},
                      std::pair{baseline_mm, "baseline_mm"}, std::pair{doffs, "doffs"}}) {
    if (!std::isfinite(v)) throw Error(fmt::format("{}: camera value '{}' is not finite", what, k));
  }
  if (!(fx > 0 && fy > 0))
    throw Error(fmt::format("{}: focal lengths must be positive (fx={}, fy={})", what, fx, fy));
  if (!(baseline_mm > 0))
    throw Error(fmt::format("{}: baseline must be positive (got {})", what, baseline_mm));
  if (width < 0 || height < 0) throw Error(fmt::format("{}: negative image size", what));
  // Plausibility: values far beyond any camera are a unit mix-up or a corrupt file, and would give depths of
  // 1e30 mm or nonsense without any other error.
  const double side = std::max({1e4, static_cast<double>(width), static_cast<double>(height)});
  if (fx > 1e6 || fy > 1e6)
    throw Error(fmt::format("{}: focal lengths of {} / {} px are implausible (at most 1e6)", what, fx, fy));
  if (std::abs(cx) > 10 * side || std::abs(cy) > 10 * side)
    throw Error(fmt::format("{}: principal point ({}, {}) px is implausible", what, cx, cy));
  if (baseline_mm > 1e4)
    throw Error(fmt::format("{}: a baseline of {} mm is implausible (at most 10 m)", what, baseline_mm));
  if (std::abs(doffs) > 10 * side)
    throw Error(
        fmt::format("{}: doffs {} px is implausible (the principal points' difference, at most {} px)", what,
                    doffs, 10 * side));
}

void writeCalibJson(const fs::path& path, const RectifiedCalib& calib) {
  const Camera& c = calib.camera;
  c.validate(path.string());
  nlohmann::json j;
  j["fx"] = c.fx;
  j["fy"] = c.fy;
  j["cx"] = c.cx;
  j["cy"] = c.cy;
  j["baseline_mm"] = c.baseline_mm;
  j["doffs"] = c.doffs;
  j["width"] = c.width;
  j["height"] = c.height;
  j["depth_from_disparity"] = fmt::format("Z_mm = {:.6f} / (d_px + {:.6f})", c.fx * c.baseline_mm, c.doffs);
  for (auto [m, k] : {std::pair{&calib.R1, "R1"}, std::pair{&calib.R2, "R2"}, std::pair{&calib.P1, "P1"},
                      std::pair{&calib.P2, "P2"}, std::pair{&calib.Q, "Q"}}) {
    if (!m->empty()) j[k] = matToJson(*m);
  }
  if (!calib.note.empty()) j["note"] = calib.note;
  writeFileAtomic(path, j.dump(2) + "\n");
}

RectifiedCalib readCalibJson(const fs::path& path) {
  const std::string text = readFile(path, "calibration JSON");
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(text);
  } catch (const std::exception& e) {
    throw Error(fmt::format("{}: invalid JSON: {}", path.string(), e.what()));
  }
  if (!j.is_object()) throw Error(fmt::format("{}: expected a JSON object", path.string()));
  RectifiedCalib out;
  Camera& c = out.camera;
  const char* kkey =
      j.contains("K") ? "K" : (j.contains("K_rectified_cropped") ? "K_rectified_cropped" : nullptr);
  if (kkey) {
    const cv::Mat K = jsonToMat(j[kkey], path, kkey, 3, 3);
    c.fx = K.at<double>(0, 0);
    c.fy = K.at<double>(1, 1);
    c.cx = K.at<double>(0, 2);
    c.cy = K.at<double>(1, 2);
  } else {
    c.fx = jsonNumber(j, path, "fx");
    c.fy = jsonNumber(j, path, "fy");
    c.cx = jsonNumber(j, path, "cx");
    c.cy = jsonNumber(j, path, "cy");
  }
  if (j.contains("baseline_mm")) {
    c.baseline_mm = jsonNumber(j, path, "baseline_mm");
  } else if (j.contains("baseline")) {
    c.baseline_mm = jsonNumber(j, path, "baseline");
  } else {
    throw Error(fmt::format("{}: missing calibration key 'baseline_mm'", path.string()));
  }
  if (j.contains("doffs")) c.doffs = jsonNumber(j, path, "doffs");
  if (j.contains("width")) c.width = imageSize(jsonNumber(j, path, "width"), path.string(), "width");
  if (j.contains("height")) c.height = imageSize(jsonNumber(j, path, "height"), path.string(), "height");
  if (j.contains("image_size_wh") && j["image_size_wh"].is_array() && j["image_size_wh"].size() == 2) {
    const nlohmann::json& wh = j["image_size_wh"];
    if (!wh[0].is_number() || !wh[1].is_number()) {
      throw Error(fmt::format("{}: key 'image_size_wh' must be two numbers", path.string()));
    }
    c.width = imageSize(wh[0].get<double>(), path.string(), "image_size_wh");
    c.height = imageSize(wh[1].get<double>(), path.string(), "image_size_wh");
  }
  for (auto [m, k, r, cl] :
       {std::tuple{&out.R1, "R1", 3, 3}, std::tuple{&out.R2, "R2", 3, 3}, std::tuple{&out.P1, "P1", 3, 4},
        std::tuple{&out.P2, "P2", 3, 4}, std::tuple{&out.Q, "Q", 4, 4}}) {
    if (j.contains(k)) *m = jsonToMat(j[k], path, k, r, cl);
  }
  if (j.contains("note") && j["note"].is_string()) out.note = j["note"].get<std::string>();
  c.validate(path.string());
  return out;
}

// -------------------------------------------------------------------------------------------------
// Middlebury
Camera loadMiddleburyCalib(const fs::path& path) {
  const std::string text = readFile(path, "Middlebury calib.txt");
  std::map<std::string, std::string> kv;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    const auto eq = line.find('=');
    if (eq == std::string::npos) continue;
    std::string k = line.substr(0, eq);
    k.erase(std::remove_if(k.begin(), k.end(), ::isspace), k.end());
    kv[k] = line.substr(eq + 1);
  }
  auto need = [&](const char* k) -> const std::string& {
    auto it = kv.find(k);
    if (it == kv.end()) throw Error(fmt::format("{}: missing calibration key '{}'", path.string(), k));
    return it->second;
  };
  auto scalar = [&](const char* k) {
    const auto v = numbersIn(need(k));
    if (v.size() != 1 || !std::isfinite(v[0])) {
      throw Error(fmt::format("{}: key '{}' must be one finite number", path.string(), k));
    }
    return v[0];
  };
  auto matrix = [&](const char* k) {
    const auto v = numbersIn(need(k));
    if (v.size() != 9) throw Error(fmt::format("{}: key '{}' must be a 3x3 matrix", path.string(), k));
    for (double x : v) {
      if (!std::isfinite(x))
        throw Error(fmt::format("{}: key '{}' has a non-finite value", path.string(), k));
    }
    return v;
  };
  const auto cam0 = matrix("cam0");
  const auto cam1 = matrix("cam1");
  Camera c;
  c.fx = cam0[0];
  c.fy = cam0[4];
  c.cx = cam0[2];
  c.cy = cam0[5];
  c.doffs = scalar("doffs");
  c.baseline_mm = scalar("baseline");
  if (kv.count("width")) c.width = imageSize(scalar("width"), path.string(), "width");
  if (kv.count("height")) c.height = imageSize(scalar("height"), path.string(), "height");
  if (std::abs((cam1[2] - cam0[2]) - c.doffs) > 1e-3) {
    throw Error(fmt::format("{}: doffs {} disagrees with cam1.cx - cam0.cx = {}", path.string(), c.doffs,
                            cam1[2] - cam0[2]));
  }
  c.validate(path.string());
  return c;
}

// ------------------------------------------------------------------------------------------------- Hamlyn
Camera loadHamlynIntrinsics(const fs::path& path, double baseline_mm) {
  const auto v = numbersIn(readFile(path, "Hamlyn intrinsics"));
  Camera c;
  if (v.size() == 9 || v.size() == 12) {
    const int stride = v.size() == 9 ? 3 : 4;
    c.fx = v[0];
    c.cx = v[2];
    c.fy = v[stride + 1];
    c.cy = v[stride + 2];
  } else if (v.size() == 4) {
    c.fx = v[0];
    c.fy = v[1];
    c.cx = v[2];
    c.cy = v[3];
  } else {
    throw Error(fmt::format("{}: expected a 3x3 or 3x4 intrinsic matrix (or fx fy cx cy), found {} numbers",
                            path.string(), v.size()));
  }
  c.baseline_mm = baseline_mm;
  c.validate(path.string());
  return c;
}

}  // namespace endodepth::data
