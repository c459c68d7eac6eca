#include "data/plot.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/imgproc.hpp>

#include "data/image_io.h"

namespace endodepth::data {
namespace {

const cv::Scalar kColours[] = {{31, 119, 180},  {255, 127, 14}, {44, 160, 44},   {214, 39, 40},
                               {148, 103, 189}, {140, 86, 75},  {227, 119, 194}, {23, 190, 207}};  // RGB

void drawPanel(cv::Mat& img, const cv::Rect& area, const Panel& p, const std::string& x_label) {
  const int left = 70, right = 16, top = 30, bottom = 46;
  const cv::Rect plot(area.x + left, area.y + top, area.width - left - right, area.height - top - bottom);
  const auto font = cv::FONT_HERSHEY_SIMPLEX;
  const cv::Scalar black(0, 0, 0), grid(225, 225, 225);
  const std::string title = p.y_label.empty() ? p.title : p.title + " (" + p.y_label + ")";
  cv::putText(img, title, {area.x + left, area.y + 20}, font, 0.55, black, 1, cv::LINE_AA);
  double x0 = std::numeric_limits<double>::infinity(), x1 = -x0, y0 = x0, y1 = -x0;
  auto ty = [&](double y) { return p.log_y ? std::log10(y) : y; };
  auto usable = [&](double y) { return std::isfinite(y) && (!p.log_y || y > 0); };
  for (const auto& s : p.series) {
    for (std::size_t i = 0; i < s.x.size() && i < s.y.size(); ++i) {
      if (!usable(s.y[i]) || !std::isfinite(s.x[i])) continue;
      x0 = std::min(x0, s.x[i]);
      x1 = std::max(x1, s.x[i]);
      y0 = std::min(y0, ty(s.y[i]));
      y1 = std::max(y1, ty(s.y[i]));
    }
  }
  cv::rectangle(img, plot, black, 1);
  if (!(x0 <= x1)) {
    cv::putText(img, "no data yet", {plot.x + 10, plot.y + plot.height / 2}, font, 0.5, black, 1,
                cv::LINE_AA);
    return;
  }
  for (const auto& t : p.x_ticks) {
    x0 = std::min(x0, t.first - 0.5);
    x1 = std::max(x1, t.first + 0.5);
  }
  if (x1 == x0) x1 = x0 + 1;
  if (y1 == y0) {
    y0 -= 0.5;
    y1 += 0.5;
  }
  const double pad = 0.05 * (y1 - y0);
  y0 -= pad;
  y1 += pad;
  auto px = [&](double x) {
    return plot.x + static_cast<int>(std::lround((x - x0) / (x1 - x0) * plot.width));
  };
  auto py = [&](double y) {
    return plot.y + plot.height - static_cast<int>(std::lround((ty(y) - y0) / (y1 - y0) * plot.height));
  };
  for (int t = 0; t <= 4; ++t) {  // ticks and grid
    const double fy = y0 + (y1 - y0) * t / 4.0, fx = x0 + (x1 - x0) * t / 4.0;
    const int gy = plot.y + plot.height - plot.height * t / 4, gx = plot.x + plot.width * t / 4;
    if (t > 0 && t < 4) {
      cv::line(img, {plot.x + 1, gy}, {plot.x + plot.width - 1, gy}, grid, 1);
      cv::line(img, {gx, plot.y + 1}, {gx, plot.y + plot.height - 1}, grid, 1);
    }
    const double y_label = p.log_y ? std::pow(10.0, fy) : fy;
    cv::putText(img, tickLabel(y_label, p.log_y ? 0.0 : (y1 - y0) / 4), {area.x + 4, gy + 4}, font, 0.4,
                black, 1, cv::LINE_AA);
    if (p.x_ticks.empty()) {
      cv::putText(img, tickLabel(fx, (x1 - x0) / 4), {gx - 14, plot.y + plot.height + 16}, font, 0.4, black,
                  1, cv::LINE_AA);
    }
  }
  for (const auto& [x, label] : p.x_ticks) {
    int base = 0;
    const cv::Size size = cv::getTextSize(label, font, 0.4, 1, &base);
    cv::line(img, {px(x), plot.y + plot.height}, {px(x), plot.y + plot.height - 5}, black, 1);
    cv::putText(img, label, {px(x) - size.width / 2, plot.y + plot.height + 16}, font, 0.4, black, 1,
                cv::LINE_AA);
  }
  cv::putText(img, x_label, {plot.x + plot.width / 2 - 15, area.y + area.height - 8}, font, 0.45, black, 1,
              cv::LINE_AA);
  for (std::size_t k = 0; k < p.series.size(); ++k) {
    const auto& s = p.series[k];
    const cv::Scalar c = kColours[k % 8];
    const cv::Scalar bgr(c[2], c[1], c[0]);
    std::vector<cv::Point> pts;
    for (std::size_t i = 0; i < s.x.size() && i < s.y.size(); ++i) {
      if (usable(s.y[i]) && std::isfinite(s.x[i])) pts.emplace_back(px(s.x[i]), py(s.y[i]));
    }
    const int ly = plot.y + 14 + 16 * static_cast<int>(k);
    if (s.marker > 0) {
      for (const cv::Point& q : pts) cv::circle(img, q, s.marker, bgr, cv::FILLED, cv::LINE_AA);
      cv::circle(img, {plot.x + plot.width - 140, ly - 4}, s.marker, bgr, cv::FILLED, cv::LINE_AA);
    } else {
      if (pts.size() == 1) cv::circle(img, pts[0], 3, bgr, cv::FILLED, cv::LINE_AA);
      if (pts.size() > 1) cv::polylines(img, pts, false, bgr, 2, cv::LINE_AA);
      cv::line(img, {plot.x + plot.width - 150, ly - 4}, {plot.x + plot.width - 130, ly - 4}, bgr, 2,
               cv::LINE_AA);
    }
    cv::putText(img, s.name, {plot.x + plot.width - 124, ly}, font, 0.4, black, 1, cv::LINE_AA);
  }
}

}  // namespace

std::string tickLabel(double v, double step) {
  if (step > 0 && std::fabs(v) < 1e-9 * step) v = 0;  // no "-0.00" from rounding noise at zero
  const double a = std::fabs(v);
  if (a != 0 && (a < 1e-2 || a >= 1e4)) return fmt::format("{:.1e}", v);
  if (!(step > 0) || !std::isfinite(step)) return fmt::format("{:.3g}", v);
  // Enough decimals for the step's first significant digit, and one more when the step has a second (0.25, 5.9).
  int decimals = static_cast<int>(std::ceil(-std::log10(step) - 1e-9));
  const double mantissa = step * std::pow(10.0, decimals);
  if (std::fabs(mantissa - std::round(mantissa)) > 1e-6 * mantissa) ++decimals;
  decimals = std::clamp(decimals, 0, 6);
  return fmt::format("{:.{}f}", v, decimals);
}

void writeCurvesPng(const std::filesystem::path& path, const std::vector<Panel>& panels,
                    const std::string& x_label, int panel_width, int height) {
  const int n = std::max<int>(1, static_cast<int>(panels.size()));
  cv::Mat img(height, panel_width * n, CV_8UC3, cv::Scalar(255, 255, 255));
  for (int i = 0; i < static_cast<int>(panels.size()); ++i) {
    drawPanel(img, cv::Rect(i * panel_width, 0, panel_width, height), panels[static_cast<std::size_t>(i)],
              x_label);
  }
  cv::Mat rgb;
  cv::cvtColor(img, rgb, cv::COLOR_BGR2RGB);  // writeImage8 takes RGB
  writeImage8(path, rgb);
}

}  // namespace endodepth::data
