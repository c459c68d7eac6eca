// Training-curve PNGs.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "data/plot.h"

namespace endodepth::data {
namespace {

TEST(Plot, WritesPanelsWithTheSeriesDrawn) {
  const auto path =
      std::filesystem::temp_directory_path() / ("endodepth_plot_" + std::to_string(::getpid()) + ".png");
  Series loss{"loss", {}, {}}, val{"MAE", {}, {}};
  for (int i = 1; i <= 50; ++i) {
    loss.x.push_back(i);
    loss.y.push_back(10.0 / i);
  }
  val.x = {10, 20, 30, 40, 50};
  val.y = {5, 4, NAN, 3, 2.5};  // a missing value is skipped
  writeCurvesPng(path, {Panel{"training losses", "", true, {loss}}, Panel{"validation", "mm", false, {val}},
                        Panel{"empty", "", false, {}}});
  const cv::Mat img = cv::imread(path.string(), cv::IMREAD_COLOR);
  ASSERT_FALSE(img.empty());
  EXPECT_EQ(img.cols, 3 * 640);
  EXPECT_EQ(img.rows, 420);
  // Each panel's first series is drawn in the first colour (RGB 31,119,180 -> BGR 180,119,31).
  auto count = [&](cv::Rect r, cv::Vec3b bgr) {
    int n = 0;
    for (int y = r.y; y < r.y + r.height; ++y)
      for (int x = r.x; x < r.x + r.width; ++x) n += img.at<cv::Vec3b>(y, x) == bgr ? 1 : 0;
    return n;
  };
  EXPECT_GT(count({0, 0, 640, 420}, {180, 119, 31}), 100);
  EXPECT_GT(count({640, 0, 640, 420}, {180, 119, 31}), 50);
  EXPECT_EQ(count({1280, 0, 640, 420}, {180, 119, 31}), 0) << "the empty panel draws no series";
  if (std::getenv("ENDODEPTH_KEEP_TEST_OUTPUT") == nullptr) std::filesystem::remove(path);
}

// Tick labels carry as many decimals as the tick step needs: five ticks 0.09 mm apart around 17.36 mm (an
// ablation's MAE axis) read 17.18 ... 17.54, where three significant digits repeated labels (17.5, 17.5).
TEST(Plot, TickLabelsTellNeighbouringTicksApart) {
  const double y0 = 17.18, step = 0.09;
  std::vector<std::string> labels;
  for (int t = 0; t <= 4; ++t) labels.push_back(tickLabel(y0 + step * t, step));
  EXPECT_EQ(labels, (std::vector<std::string>{"17.18", "17.27", "17.36", "17.45", "17.54"}));
  EXPECT_EQ(tickLabel(40.12, 5.9), "40.1");
  EXPECT_EQ(tickLabel(40.12, 6), "40");
  EXPECT_EQ(tickLabel(900, 300), "900");  // a step axis: no "9e+02"
  EXPECT_EQ(tickLabel(0.25, 0.25), "0.25");
  EXPECT_EQ(tickLabel(0.5, 0.1), "0.5");
  EXPECT_EQ(tickLabel(-1e-17, 0.05), "0.00") << "no negative zero from rounding noise";
  EXPECT_EQ(tickLabel(3.0e-3, 1e-3), "3.0e-03");
  EXPECT_EQ(tickLabel(25000, 5000), "2.5e+04");
  EXPECT_EQ(tickLabel(17.364, 0.0), "17.4") << "a log axis keeps three significant digits";
}

// Points over named categories (as `ablation` draws its variants and seeds): discs, no line between them.
TEST(Plot, DrawsMarkersOverCategories) {
  const auto path = std::filesystem::temp_directory_path() /
                    ("endodepth_plot_points_" + std::to_string(::getpid()) + ".png");
  Series pts{"seeds", {0, 1, 2}, {1.0, 3.0, 2.0}, 5};
  Panel p{"MAE", "mm", false, {pts}, {{0, "A"}, {1, "B"}, {2, "C"}}};
  writeCurvesPng(path, {p}, "variant", 400, 300);
  const cv::Mat img = cv::imread(path.string(), cv::IMREAD_COLOR);
  ASSERT_FALSE(img.empty());
  EXPECT_EQ(img.cols, 400);
  int n = 0, mid = 0;
  for (int y = 0; y < img.rows; ++y) {
    for (int x = 0; x < img.cols; ++x) {
      if (img.at<cv::Vec3b>(y, x) != cv::Vec3b(180, 119, 31)) continue;
      ++n;
      // Half a unit of margin: the categories sit at 1/6, 3/6, 5/6 of the plot area (x 70..384); nothing of
      // the first colour lies between the first and second category's discs except the legend's disc.
      if (x > 150 && x < 200 && y > 60) ++mid;
    }
  }
  EXPECT_GT(n, 3 * 40) << "three filled discs of radius 5";
  EXPECT_EQ(mid, 0) << "no line joins the points";
  if (std::getenv("ENDODEPTH_KEEP_TEST_OUTPUT") == nullptr) std::filesystem::remove(path);
}

}  // namespace
}  // namespace endodepth::data
