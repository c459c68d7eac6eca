#include "data/visualize.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <limits>
#include <opencv2/imgproc.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "runtime/error.h"

namespace endodepth::data {
namespace {

bool validDepth(float z) {
  return std::isfinite(z) && z > 0.0f;
}

void requireFloat(const cv::Mat& m, const char* what) {
  if (m.type() != CV_32FC1)
    throw Error(fmt::format("{}: expected a CV_32FC1 map, got type {}", what, m.type()));
}

// The value at `pct` percent of sorted values (index floor(n * pct / 100), clamped).
float percentileOfSorted(const std::vector<float>& sorted, double pct) {
  const auto idx = static_cast<std::size_t>(static_cast<double>(sorted.size()) * pct / 100.0);
  return sorted[std::min(sorted.size() - 1, idx)];
}

// Turbo colours of a CV_8UC1 index image, as RGB.
cv::Mat turboRgb(const cv::Mat& grey) {
  cv::Mat bgr, rgb;
  cv::applyColorMap(grey, bgr, cv::COLORMAP_TURBO);
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  return rgb;
}

}  // namespace

ValueRange depthPercentileRange(const cv::Mat& depth, double lo_pct, double hi_pct) {
  requireFloat(depth, "depthPercentileRange");
  std::vector<float> valid;
  valid.reserve(depth.total());
  for (int y = 0; y < depth.rows; ++y) {
    const float* p = depth.ptr<float>(y);
    for (int x = 0; x < depth.cols; ++x)
      if (validDepth(p[x])) valid.push_back(p[x]);
  }
  if (valid.empty()) return {};
  std::sort(valid.begin(), valid.end());
  return {percentileOfSorted(valid, lo_pct), percentileOfSorted(valid, hi_pct)};
}

cv::Mat colourDepth(const cv::Mat& depth) {
  return colourDepth(depth, depthPercentileRange(depth));
}

cv::Mat colourDepth(const cv::Mat& depth, ValueRange range) {
  requireFloat(depth, "colourDepth");
  cv::Mat grey(depth.size(), CV_8UC1, cv::Scalar(0));
  float span = range.hi - range.lo;  // negative: a reversed scale
  if (std::fabs(span) < 1e-6f) span = 1e-6f;
  for (int y = 0; y < depth.rows; ++y) {
    const float* z = depth.ptr<float>(y);
    std::uint8_t* g = grey.ptr<std::uint8_t>(y);
    for (int x = 0; x < depth.cols; ++x) {
      const float t = validDepth(z[x]) ? std::clamp((z[x] - range.lo) / span, 0.0f, 1.0f) : 1.0f;
      g[x] = static_cast<std::uint8_t>(std::lround(255.0f * (1.0f - t)));  // near = red
    }
  }
  cv::Mat rgb = turboRgb(grey);
  for (int y = 0; y < depth.rows; ++y) {
    const float* z = depth.ptr<float>(y);
    for (int x = 0; x < depth.cols; ++x)
      if (!validDepth(z[x])) rgb.at<cv::Vec3b>(y, x) = cv::Vec3b(0, 0, 0);
  }
  return rgb;
}

cv::Mat colourDepthWithScale(const cv::Mat& depth, ValueRange range, std::string_view label) {
  const cv::Mat map = colourDepth(depth, range);
  const int H = map.rows, bar_w = std::max(12, H / 24), text_w = 8 * std::max(6, H / 20);
  const double font = std::max(0.35, H / 640.0);
  // Room above the bar for the label (about 20 font px high) over the top tick's number (centred on the tick).
  const int margin = std::max(14, static_cast<int>(42 * font)), thick = font > 0.6 ? 2 : 1;
  cv::Mat out(H, map.cols + bar_w + text_w + 8, CV_8UC3, cv::Scalar(255, 255, 255));
  map.copyTo(out(cv::Rect(0, 0, map.cols, H)));
  const int top = margin, bottom = H - margin / 2, x0 = map.cols + 4;
  if (bottom - top < 8) return out;
  cv::Mat grey(bottom - top, 1, CV_8UC1);
  for (int y = 0; y < grey.rows; ++y)  // near (lo) at the top = red, as in the map
    grey.at<std::uint8_t>(y) = static_cast<std::uint8_t>(std::lround(255.0 * (1.0 - y / (grey.rows - 1.0))));
  cv::Mat bar;
  cv::resize(turboRgb(grey), bar, cv::Size(bar_w, grey.rows), 0, 0, cv::INTER_NEAREST);
  bar.copyTo(out(cv::Rect(x0, top, bar_w, bar.rows)));
  const cv::Scalar black(0, 0, 0);
  cv::putText(out, std::string(label), cv::Point(x0, top - std::max(6, static_cast<int>(20 * font))),
              cv::FONT_HERSHEY_SIMPLEX, font * 0.9, black, thick, cv::LINE_AA);
  for (int i = 0; i <= 4; ++i) {
    const int y = top + static_cast<int>(std::lround(i * (bar.rows - 1) / 4.0));
    const double v = range.lo + (range.hi - range.lo) * i / 4.0;
    cv::line(out, cv::Point(x0 + bar_w, y), cv::Point(x0 + bar_w + 4, y), black, 1);
    cv::putText(out, fmt::format("{:.0f}", v), cv::Point(x0 + bar_w + 6, y + static_cast<int>(5 * font)),
                cv::FONT_HERSHEY_SIMPLEX, font, black, thick, cv::LINE_AA);
  }
  return out;
}

Cloud cloudFromDepth(const cv::Mat& depth, const cv::Mat& occlusion, const cv::Mat& rgb,
                     const Camera& camera) {
  requireFloat(depth, "renderPointCloud");
  if (rgb.size() != depth.size() || rgb.type() != CV_8UC3)
    throw Error("renderPointCloud: the colours must be CV_8UC3 of the depth's size");
  if (!occlusion.empty() && (occlusion.size() != depth.size() || occlusion.type() != CV_32FC1))
    throw Error("renderPointCloud: the occlusion map must be CV_32FC1 of the depth's size");
  Cloud c;
  std::vector<float> zs;
  for (int y = 0; y < depth.rows; ++y) {
    for (int x = 0; x < depth.cols; ++x) {
      const float z = depth.at<float>(y, x);
      if (!validDepth(z) || (!occlusion.empty() && occlusion.at<float>(y, x) > 0.5f)) continue;
      c.points.emplace_back(static_cast<float>((x - camera.cx) * z / camera.fx),
                            static_cast<float>((y - camera.cy) * z / camera.fy), z);
      c.colours.push_back(rgb.at<cv::Vec3b>(y, x));
      zs.push_back(z);
    }
  }
  if (!zs.empty()) {
    std::nth_element(zs.begin(), zs.begin() + static_cast<std::ptrdiff_t>(zs.size() / 2), zs.end());
    c.median_depth = zs[zs.size() / 2];
  }
  return c;
}

Cloud readPly(const fs::path& path) {
  const std::string bytes = readFile(path, "point cloud");
  const auto bad = [&](const std::string& why) {
    return Error(
        fmt::format("{}: {} (expected a binary little-endian PLY with float x, y, z and uchar red, green, "
                    "blue, as endodepth writes)",
                    path.string(), why));
  };
  const std::size_t end = bytes.find("end_header\n");
  if (bytes.rfind("ply\n", 0) != 0 || end == std::string::npos) throw bad("not a PLY file");
  std::istringstream header(bytes.substr(0, end));
  std::string line;
  std::vector<std::string> props;
  long long count = -1;
  bool format_ok = false;
  while (std::getline(header, line)) {
    std::istringstream w(line);
    std::string key;
    w >> key;
    if (key == "format") {
      std::string f, v;
      w >> f >> v;
      format_ok = f == "binary_little_endian" && v == "1.0";
    } else if (key == "element") {
      std::string name;
      w >> name >> count;
      if (name != "vertex" || count < 0) throw bad(fmt::format("element '{}'", line));
    } else if (key == "property") {
      std::string type, name;
      w >> type >> name;
      props.push_back(type + " " + name);
    }
  }
  if (!format_ok) throw bad("not binary little-endian 1.0");
  const std::vector<std::string> want{"float x",   "float y",     "float z",
                                      "uchar red", "uchar green", "uchar blue"};
  if (props != want || count < 0) throw bad("other vertex properties");
  const std::size_t data = end + 11;
  if (bytes.size() - data != static_cast<std::size_t>(count) * 15) {
    throw bad(fmt::format("{} vertices need {} bytes after the header, the file has {}", count, count * 15,
                          bytes.size() - data));
  }
  Cloud c;
  c.points.resize(static_cast<std::size_t>(count));
  c.colours.resize(static_cast<std::size_t>(count));
  std::vector<float> zs;
  for (std::size_t i = 0; i < c.points.size(); ++i) {
    const char* p = bytes.data() + data + 15 * i;
    std::memcpy(&c.points[i][0], p, 12);
    std::memcpy(&c.colours[i][0], p + 12, 3);
    if (!std::isfinite(c.points[i][0]) || !std::isfinite(c.points[i][1]) || !std::isfinite(c.points[i][2]))
      throw bad(fmt::format("vertex {} is not finite", i));
    zs.push_back(c.points[i][2]);
  }
  if (!zs.empty()) {
    std::nth_element(zs.begin(), zs.begin() + static_cast<std::ptrdiff_t>(zs.size() / 2), zs.end());
    c.median_depth = zs[zs.size() / 2];
  }
  return c;
}

CloudPose orbitPose(const Cloud& cloud, double yaw_deg, double pitch_deg) {
  const double zc = cloud.median_depth;
  const cv::Vec3d centre(0.0, 0.0, zc);
  const double a = yaw_deg * CV_PI / 180.0, b = pitch_deg * CV_PI / 180.0;
  const cv::Matx33d ry(std::cos(a), 0, std::sin(a), 0, 1, 0, -std::sin(a), 0, std::cos(a));
  const cv::Matx33d rx(1, 0, 0, 0, std::cos(b), -std::sin(b), 0, std::sin(b), std::cos(b));
  CloudPose p;
  p.R = rx * ry;
  const double pull = 0.6 * zc;  // the virtual camera steps back so that the turned cloud stays in view
  p.t = centre - p.R * centre + cv::Vec3d(0.0, 0.0, pull);
  return p;
}

cv::Mat renderPointCloud(const cv::Mat& depth, const cv::Mat& occlusion, const cv::Mat& rgb,
                         const Camera& camera, double yaw_deg, double pitch_deg) {
  const Cloud cloud = cloudFromDepth(depth, occlusion, rgb, camera);
  cv::Mat out(depth.size(), CV_8UC3, cv::Scalar(40, 40, 40));
  if (cloud.points.empty()) return out;
  const CloudPose pose = orbitPose(cloud, yaw_deg, pitch_deg);
  cv::Mat zbuf(depth.size(), CV_64FC1, cv::Scalar(std::numeric_limits<double>::infinity()));
  for (std::size_t i = 0; i < cloud.points.size(); ++i) {
    const cv::Vec3d q = pose.R * cv::Vec3d(cloud.points[i]) + pose.t;
    if (q[2] <= 1e-3) continue;
    const int u = static_cast<int>(std::lround(camera.fx * q[0] / q[2] + camera.cx));
    const int v = static_cast<int>(std::lround(camera.fy * q[1] / q[2] + camera.cy));
    for (int dv = 0; dv < 2; ++dv) {
      for (int du = 0; du < 2; ++du) {
        const int uu = u + du, vv = v + dv;
        if (uu < 0 || vv < 0 || uu >= out.cols || vv >= out.rows) continue;
        double& zb = zbuf.at<double>(vv, uu);
        if (q[2] < zb) {
          zb = q[2];
          out.at<cv::Vec3b>(vv, uu) = cloud.colours[i];
        }
      }
    }
  }
  return out;
}

cv::Mat depthErrorMap(const cv::Mat& pred, const cv::Mat& gt, float max_depth) {
  requireFloat(pred, "depthErrorMap (prediction)");
  requireFloat(gt, "depthErrorMap (ground truth)");
  if (pred.size() != gt.size()) {
    throw Error(fmt::format("depthErrorMap: prediction is {}x{} but ground truth is {}x{}", pred.cols,
                            pred.rows, gt.cols, gt.rows));
  }
  const float nan = std::numeric_limits<float>::quiet_NaN();
  cv::Mat err(gt.size(), CV_32FC1, cv::Scalar(nan));
  for (int y = 0; y < gt.rows; ++y) {
    const float* p = pred.ptr<float>(y);
    const float* g = gt.ptr<float>(y);
    float* e = err.ptr<float>(y);
    for (int x = 0; x < gt.cols; ++x) {
      const bool evaluated = validDepth(g[x]) && (max_depth <= 0.0f || g[x] <= max_depth);
      if (evaluated && std::isfinite(p[x])) e[x] = p[x] - g[x];
    }
  }
  return err;
}

cv::Mat colourError(const cv::Mat& error, float max_abs, float* used_scale) {
  requireFloat(error, "colourError");
  if (!(max_abs > 0.0f)) {
    std::vector<float> a;
    a.reserve(error.total());
    for (int y = 0; y < error.rows; ++y) {
      const float* e = error.ptr<float>(y);
      for (int x = 0; x < error.cols; ++x)
        if (std::isfinite(e[x])) a.push_back(std::fabs(e[x]));
    }
    max_abs = 0.0f;
    if (!a.empty()) {
      std::sort(a.begin(), a.end());
      max_abs = percentileOfSorted(a, 98.0);
    }
    max_abs = std::max(max_abs, 1e-6f);
  }
  if (used_scale != nullptr) *used_scale = max_abs;
  cv::Mat grey(error.size(), CV_8UC1, cv::Scalar(0));
  for (int y = 0; y < error.rows; ++y) {
    const float* e = error.ptr<float>(y);
    std::uint8_t* g = grey.ptr<std::uint8_t>(y);
    for (int x = 0; x < error.cols; ++x) {
      const float t = std::isfinite(e[x]) ? std::clamp(std::fabs(e[x]) / max_abs, 0.0f, 1.0f) : 0.0f;
      g[x] = static_cast<std::uint8_t>(std::lround(255.0f * t));
    }
  }
  cv::Mat rgb = turboRgb(grey);
  for (int y = 0; y < error.rows; ++y) {
    const float* e = error.ptr<float>(y);
    for (int x = 0; x < error.cols; ++x)
      if (!std::isfinite(e[x])) rgb.at<cv::Vec3b>(y, x) = cv::Vec3b(0, 0, 0);
  }
  return rgb;
}

std::size_t writePly(const fs::path& path, const cv::Mat& depth, const cv::Mat& occlusion, const cv::Mat& rgb,
                     const Camera& cam, std::string_view comment) {
  requireFloat(depth, path.string().c_str());
  if (rgb.type() != CV_8UC3 || rgb.size() != depth.size()) {
    throw Error(fmt::format("{}: the colour image must be CV_8UC3 of the depth's size {}x{}", path.string(),
                            depth.cols, depth.rows));
  }
  if (!occlusion.empty() && (occlusion.type() != CV_32FC1 || occlusion.size() != depth.size())) {
    throw Error(fmt::format("{}: the occlusion map must be CV_32FC1 of the depth's size {}x{}", path.string(),
                            depth.cols, depth.rows));
  }
  if (!(cam.fx > 0 && cam.fy > 0)) {
    throw Error(
        fmt::format("{}: the camera has no focal length (fx {}, fy {})", path.string(), cam.fx, cam.fy));
  }
  struct Point {
    float x, y, z;
    std::uint8_t r, g, b;
  };
  std::vector<Point> pts;
  for (int y = 0; y < depth.rows; ++y) {
    for (int x = 0; x < depth.cols; ++x) {
      const float z = depth.at<float>(y, x);
      if (!validDepth(z)) continue;
      if (!occlusion.empty() && occlusion.at<float>(y, x) > 0.5f) continue;
      const cv::Vec3b c = rgb.at<cv::Vec3b>(y, x);
      pts.push_back({static_cast<float>((x - cam.cx) * z / cam.fx),
                     static_cast<float>((y - cam.cy) * z / cam.fy), z, c[0], c[1], c[2]});
    }
  }
  std::string comment_line(comment);
  std::replace(comment_line.begin(), comment_line.end(), '\n', ' ');
  writeAtomic(path, [&](const fs::path& tmp) {
    std::ofstream f(tmp, std::ios::binary);
    if (!f) throw Error(fmt::format("{}: cannot open for writing", tmp.string()));
    f << "ply\nformat binary_little_endian 1.0\ncomment " << comment_line << "\nelement vertex " << pts.size()
      << "\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\n"
         "property uchar blue\nend_header\n";
    for (const Point& p : pts) {
      f.write(reinterpret_cast<const char*>(&p.x), 12);
      f.write(reinterpret_cast<const char*>(&p.r), 3);
    }
    f.close();
    if (!f) throw Error(fmt::format("{}: write failed", tmp.string()));
  });
  return pts.size();
}

}  // namespace endodepth::data
