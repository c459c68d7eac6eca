// Training curves as a PNG: one panel per group of series (e.g. losses, validation MAE/RMSE), drawn with OpenCV.
// A panel can also show points over named categories (x_ticks), as `ablation` does for variants and seeds.
#pragma once

#include <filesystem>
#include <string>
#include <utility>
#include <vector>

namespace endodepth::data {

struct Series {
  std::string name;
  std::vector<double> x, y;  // non-finite y values are skipped
  int marker = 0;            // > 0: each point a filled disc of this radius (px) and no line joins them
};

struct Panel {
  std::string title;
  std::string y_label;
  bool log_y = false;  // logarithmic y axis (values <= 0 are skipped)
  std::vector<Series> series;
  // Category ticks (x value, label): when given, the x axis shows these labels instead of numbers and reaches
  // half a unit beyond the first and last tick.
  std::vector<std::pair<double, std::string>> x_ticks;
};

// The label of an axis tick at v on an axis whose ticks lie `step` apart: as many decimals as the step's first
// significant digit needs (so neighbouring ticks differ), one more when the step has a second (0.25, 5.9);
// scientific notation below 1e-2 or from 1e4 on; step <= 0 (a log axis): three significant digits.
std::string tickLabel(double v, double step);

// Draws the panels side by side (each `panel_width` x `height` pixels) with axes, ticks, a legend and the x label;
// writes the PNG atomically. Throws endodepth::Error naming the file on failure. Empty panels are drawn with a note.
void writeCurvesPng(const std::filesystem::path& path, const std::vector<Panel>& panels,
                    const std::string& x_label = "step", int panel_width = 640, int height = 420);

}  // namespace endodepth::data
