// concat / narrow / sliceChannels / crop2d / centerCrop2d: exact copies, so forward and gradients are exact.
// Tolerances: forward exact (rtol 0); gradients 1e-3 relative (gradcheck.h); PyTorch: exact.
#include <gtest/gtest.h>

#include "runtime/ops_tensor.h"
#include "tests/kernels/cnn_fixture.h"
#include "tests/support/gradcheck.h"

namespace endodepth {
namespace {

using testing::GradInput;
using testing::randomValues;

const testing::GradCheckOptions kExact{.fwd_rtol = 0.0, .fwd_atol = 0.0};

// Generic reference: y[outer][axis][inner] from the inputs' blocks.
std::vector<double> refConcat(const std::vector<std::vector<double>>& xs,
                              const std::vector<std::int64_t>& axis, std::int64_t outer, std::int64_t inner) {
  std::vector<double> y;
  for (std::int64_t o = 0; o < outer; ++o)
    for (std::size_t i = 0; i < xs.size(); ++i)
      for (std::int64_t j = 0; j < axis[i] * inner; ++j)
        y.push_back(xs[i][static_cast<std::size_t>(o * axis[i] * inner + j)]);
  return y;
}

TEST(Concat, ChannelsGradCheck) {
  EXPECT_TRUE(testing::gradCheck(
      "concat channels",
      [](const std::vector<Tensor>& t) {
        return concat({t[0], t[1], t[2]}, 1);
      },
      [](const auto& in) {
        return refConcat(in, {3, 1, 4}, 2, 35);
      },
      {GradInput{{2, 3, 5, 7}, randomValues(210, -1, 1, 141)},
       GradInput{{2, 1, 5, 7}, randomValues(70, -1, 1, 142)},
       GradInput{{2, 4, 5, 7}, randomValues(280, -1, 1, 143), false}},
      kExact));
}

TEST(Concat, OtherAxesAndRepeatedOperand) {
  EXPECT_TRUE(testing::gradCheck(
      "concat last axis",
      [](const std::vector<Tensor>& t) {
        return concat({t[0], t[1]}, -1);
      },
      [](const auto& in) {
        return refConcat(in, {3, 5}, 6, 1);
      },
      {GradInput{{2, 3, 3}, randomValues(18, -1, 1, 144)},
       GradInput{{2, 3, 5}, randomValues(30, -1, 1, 145)}},
      kExact));
  EXPECT_TRUE(testing::gradCheck(
      "concat(x, x) batch",
      [](const std::vector<Tensor>& t) {
        return concat({t[0], t[0]}, 0);
      },
      [](const auto& in) {
        return refConcat({in[0], in[0]}, {2, 2}, 1, 12);
      },
      {GradInput{{2, 3, 2, 2}, randomValues(24, -1, 1, 146)}},
      // two different contributions to one gradient: a second backward is not bit-for-bit twice the first
      testing::GradCheckOptions{.fwd_rtol = 0.0, .fwd_atol = 0.0, .check_accumulate = false}));
}

TEST(Narrow, ChannelSliceAndCrop) {
  EXPECT_TRUE(testing::gradCheck(
      "sliceChannels", [](const std::vector<Tensor>& t) { return sliceChannels(t[0], 2, 5); },
      [](const auto& in) {
        std::vector<double> y;
        for (int n = 0; n < 2; ++n)
          for (int j = 0; j < 5 * 20; ++j) y.push_back(in[0][static_cast<std::size_t>((n * 9 + 2) * 20 + j)]);
        return y;
      },
      {GradInput{{2, 9, 4, 5}, randomValues(360, -1, 1, 151)}}, kExact));
  EXPECT_TRUE(testing::gradCheck(
      "crop2d", [](const std::vector<Tensor>& t) { return crop2d(t[0], 2, 1, 6, 4); },
      [](const auto& in) {
        std::vector<double> y;
        for (int p = 0; p < 6; ++p)
          for (int yy = 0; yy < 6; ++yy)
            for (int xx = 0; xx < 4; ++xx)
              y.push_back(in[0][static_cast<std::size_t>((p * 9 + 2 + yy) * 7 + 1 + xx)]);
        return y;
      },
      {GradInput{{2, 3, 9, 7}, randomValues(378, -1, 1, 152)}}, kExact));
  // centre crop of 2n+1 = 11 to 8: offset (11 - 8) // 2 = 1
  const Tensor x = Tensor::fromHost(std::vector<float>(11 * 11, 1.0f), {1, 1, 11, 11});
  EXPECT_EQ(centerCrop2d(x, 8, 10).shape(), (Shape{1, 1, 8, 10}));
}

TEST(Narrow, WideRowsCrop) {
  // Rows longer than one 64-element segment; the window starts inside the first segment and ends in the
  // third.
  EXPECT_TRUE(testing::gradCheck(
      "crop2d wide", [](const std::vector<Tensor>& t) { return crop2d(t[0], 1, 30, 2, 100); },
      [](const auto& in) {
        std::vector<double> y;
        for (int p = 0; p < 2; ++p)
          for (int yy = 0; yy < 2; ++yy)
            for (int xx = 0; xx < 100; ++xx)
              y.push_back(in[0][static_cast<std::size_t>((p * 4 + 1 + yy) * 150 + 30 + xx)]);
        return y;
      },
      {GradInput{{1, 2, 4, 150}, randomValues(1200, -1, 1, 153)}}, kExact));
}

TEST(Narrow, ErrorsNameTheOp) {
  const Tensor x = Tensor::zeros({2, 3, 4, 5});
  EXPECT_THROW(narrow(x, 1, 2, 2), std::exception);
  EXPECT_THROW(crop2d(x, 1, 1, 4, 2), std::exception);
  try {
    concat({x, Tensor::zeros({2, 3, 5, 5})}, 1);
    FAIL() << "no error";
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("concat"), std::string::npos) << e.what();
  }
}

TEST(TensorReference, MatchesPyTorch) {
  testing::checkAgainstPyTorch(
      "concat", {"a", "b", "c"},
      [](const auto& t) {
        return concat({t[0], t[1], t[2]}, 1);
      },
      0.0, 0.0);
  testing::checkAgainstPyTorch(
      "narrow", {"x"}, [](const auto& t) { return sliceChannels(t[0], 2, 5); }, 0.0, 0.0);
  testing::checkAgainstPyTorch(
      "crop", {"x"}, [](const auto& t) { return crop2d(t[0], 2, 1, 6, 4); }, 0.0, 0.0);
}

}  // namespace
}  // namespace endodepth
