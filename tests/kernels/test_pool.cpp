// Average pooling (k = stride) and resizing (bilinear align_corners=False, nearest): forward against double,
// gradient checks, PyTorch references on odd shapes (down-, up- and mixed scaling, 1-pixel inputs).
// Tolerances: forward 1e-5 relative + 1e-6 absolute; gradients 1e-3 relative (gradcheck.h); PyTorch
// (float64): 1e-5 relative + 1e-6 of the largest magnitude; nearest 1e-6 + 1e-7 (its forward is exact, its
// gradient is an fp32 sum of the copies against PyTorch's float64 sum).
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "runtime/ops_pool.h"
#include "runtime/ops_resize.h"
#include "tests/kernels/cnn_fixture.h"
#include "tests/support/gradcheck.h"

namespace endodepth {
namespace {

using testing::GradInput;
using testing::randomValues;

std::vector<double> refAvgPool(const Shape& s, int k, const std::vector<double>& x) {
  const std::int64_t NC = s[0] * s[1], H = s[2], W = s[3], Ho = H / k, Wo = W / k;
  std::vector<double> y;
  for (std::int64_t p = 0; p < NC; ++p)
    for (std::int64_t oy = 0; oy < Ho; ++oy)
      for (std::int64_t ox = 0; ox < Wo; ++ox) {
        double acc = 0.0;
        for (int a = 0; a < k; ++a)
          for (int b = 0; b < k; ++b)
            acc += x[static_cast<std::size_t>((p * H + oy * k + a) * W + ox * k + b)];
        y.push_back(acc / (k * k));
      }
  return y;
}

// PyTorch's source index (fp32 ratio, as the kernels) and weights along one axis.
void srcBilinear(int o, int in, int out, int& i0, int& i1, double& l0, double& l1) {
  if (in == out) {
    i0 = i1 = o;
    l0 = 1;
    l1 = 0;
    return;
  }
  const float ratio = static_cast<float>(in) / static_cast<float>(out);
  float r = ratio * (static_cast<float>(o) + 0.5f) - 0.5f;
  r = r < 0 ? 0 : r;
  i0 = static_cast<int>(r);
  i1 = i0 + (i0 < in - 1 ? 1 : 0);
  l1 = r - static_cast<float>(i0);
  l0 = 1.0 - l1;
}

std::vector<double> refBilinear(const Shape& s, int Ho, int Wo, const std::vector<double>& x) {
  const int NC = static_cast<int>(s[0] * s[1]), H = static_cast<int>(s[2]), W = static_cast<int>(s[3]);
  std::vector<double> y;
  for (int p = 0; p < NC; ++p)
    for (int oy = 0; oy < Ho; ++oy)
      for (int ox = 0; ox < Wo; ++ox) {
        int y0, y1, x0, x1;
        double a0, a1, b0, b1;
        srcBilinear(oy, H, Ho, y0, y1, a0, a1);
        srcBilinear(ox, W, Wo, x0, x1, b0, b1);
        auto at = [&](int yy, int xx) { return x[static_cast<std::size_t>((p * H + yy) * W + xx)]; };
        y.push_back(a0 * (b0 * at(y0, x0) + b1 * at(y0, x1)) + a1 * (b0 * at(y1, x0) + b1 * at(y1, x1)));
      }
  return y;
}

int srcNearest(int o, int in, int out) {
  if (out == in) return o;
  if (out == 2 * in) return o >> 1;
  const float ratio = static_cast<float>(in) / static_cast<float>(out);
  return std::min(static_cast<int>(std::floor(static_cast<float>(o) * ratio)), in - 1);
}

std::vector<double> refNearest(const Shape& s, int Ho, int Wo, const std::vector<double>& x) {
  const int NC = static_cast<int>(s[0] * s[1]), H = static_cast<int>(s[2]), W = static_cast<int>(s[3]);
  std::vector<double> y;
  for (int p = 0; p < NC; ++p)
    for (int oy = 0; oy < Ho; ++oy)
      for (int ox = 0; ox < Wo; ++ox)
        y.push_back(x[static_cast<std::size_t>((p * H + srcNearest(oy, H, Ho)) * W + srcNearest(ox, W, Wo))]);
  return y;
}

TEST(AvgPool2d, GradCheck) {
  for (int k : {2, 3, 4}) {
    const Shape s{2, 3, 9, 11};  // 9 and 11 leave dropped rows / columns for every k
    EXPECT_TRUE(testing::gradCheck(
        "avgPool2d k" + std::to_string(k), [k](const std::vector<Tensor>& t) { return avgPool2d(t[0], k); },
        [&](const auto& in) { return refAvgPool(s, k, in[0]); },
        {GradInput{s, randomValues(594, -1, 1, 111)}}));
  }
}

TEST(AvgPool2d, WideRows) {
  // Rows longer than one 64-element work-item segment.
  const Shape s{1, 2, 4, 139};
  EXPECT_TRUE(testing::gradCheck(
      "avgPool2d k2 wide", [](const std::vector<Tensor>& t) { return avgPool2d(t[0], 2); },
      [&](const auto& in) { return refAvgPool(s, 2, in[0]); },
      {GradInput{s, randomValues(1112, -1, 1, 112)}}));
}

TEST(AvgPool2d, ShapeErrorsNameTheOp) {
  try {
    avgPool2d(Tensor::zeros({1, 2, 7, 20}), 8);
    FAIL() << "no error";
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("avgPool2d"), std::string::npos) << e.what();
  }
}

struct ResizeCase {
  Shape in;
  int Ho, Wo;
};

class ResizeGrad : public ::testing::TestWithParam<ResizeCase> {};

TEST_P(ResizeGrad, Bilinear) {
  const ResizeCase c = GetParam();
  EXPECT_TRUE(testing::gradCheck(
      "resizeBilinear", [&](const std::vector<Tensor>& t) { return resizeBilinear(t[0], c.Ho, c.Wo); },
      [&](const auto& in) { return refBilinear(c.in, c.Ho, c.Wo, in[0]); },
      {GradInput{c.in, randomValues(static_cast<std::size_t>(shapeNumel(c.in)), -1, 1, 121)}}));
}

TEST_P(ResizeGrad, Nearest) {
  const ResizeCase c = GetParam();
  EXPECT_TRUE(testing::gradCheck(
      "resizeNearest", [&](const std::vector<Tensor>& t) { return resizeNearest(t[0], c.Ho, c.Wo); },
      [&](const auto& in) { return refNearest(c.in, c.Ho, c.Wo, in[0]); },
      {GradInput{c.in, randomValues(static_cast<std::size_t>(shapeNumel(c.in)), -1, 1, 122)}}));
}

INSTANTIATE_TEST_SUITE_P(Sizes, ResizeGrad,
                         ::testing::Values(ResizeCase{{2, 3, 5, 7}, 11, 16},   // up
                                           ResizeCase{{2, 2, 13, 17}, 5, 6},   // down
                                           ResizeCase{{1, 2, 4, 9}, 9, 4},     // mixed
                                           ResizeCase{{2, 2, 1, 3}, 3, 7},     // from one row
                                           ResizeCase{{1, 2, 5, 6}, 10, 6},    // 2x and same
                                           ResizeCase{{1, 1, 3, 4}, 12, 16},   // 4x
                                           ResizeCase{{1, 1, 3, 67}, 5, 131},  // wide rows: several segments
                                           ResizeCase{{1, 1, 4, 150}, 3, 70}),
                         [](const ::testing::TestParamInfo<ResizeCase>& p) {
                           const ResizeCase& c = p.param;
                           return std::to_string(c.in[2]) + "x" + std::to_string(c.in[3]) + "_to_" +
                                  std::to_string(c.Ho) + "x" + std::to_string(c.Wo) + "_n" +
                                  std::to_string(c.in[0]);
                         });

TEST(UpsampleNearest, IntegerFactor) {
  const Shape s{2, 3, 5, 7};
  EXPECT_TRUE(testing::gradCheck(
      "upsampleNearest x4", [](const std::vector<Tensor>& t) { return upsampleNearest(t[0], 4); },
      [&](const auto& in) {
        std::vector<double> y;
        for (int p = 0; p < 6; ++p)
          for (int oy = 0; oy < 20; ++oy)
            for (int ox = 0; ox < 28; ++ox)
              y.push_back(in[0][static_cast<std::size_t>((p * 5 + oy / 4) * 7 + ox / 4)]);
        return y;
      },
      {GradInput{s, randomValues(210, -1, 1, 131)}}));
}

TEST(PoolReference, AvgPoolMatchesPyTorch) {
  for (int k : {16, 8, 4, 2}) {
    testing::checkAgainstPyTorch(
        "avgpool_k" + std::to_string(k), {"x"}, [k](const auto& t) { return avgPool2d(t[0], k); }, 1e-5,
        1e-6);
  }
  testing::checkAgainstPyTorch(
      "avgpool_k3_odd", {"x"}, [](const auto& t) { return avgPool2d(t[0], 3); }, 1e-5, 1e-6);
}

TEST(ResizeReference, MatchesPyTorch) {
  for (const char* name :
       {"bilinear_up", "bilinear_down", "bilinear_mixed", "bilinear_from1", "bilinear_same"}) {
    const std::string p = name;
    const auto size = testing::fixtureValues(testing::kCnnFixture, p + ".size");
    testing::checkAgainstPyTorch(
        p, {"x"},
        [&](const auto& t) { return resizeBilinear(t[0], std::int64_t(size[0]), std::int64_t(size[1])); },
        1e-5, 1e-6);
  }
  for (const char* name : {"nearest_x4", "nearest_x2", "nearest_x3", "nearest_up", "nearest_down"}) {
    const std::string p = name;
    const auto size = testing::fixtureValues(testing::kCnnFixture, p + ".size");
    testing::checkAgainstPyTorch(
        p, {"x"},
        [&](const auto& t) { return resizeNearest(t[0], std::int64_t(size[0]), std::int64_t(size[1])); },
        1e-6, 1e-7);
  }
  testing::checkAgainstPyTorch(
      "nearest_x4", {"x"}, [](const auto& t) { return upsampleNearest(t[0], 4); }, 1e-6, 1e-7);
}

}  // namespace
}  // namespace endodepth
