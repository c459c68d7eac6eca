// Layout ops: reshape (view), permute, gather along the last axis.
// Tolerances: these ops move values, so forward and PyTorch comparisons are exact (0); gradients 1e-3 (gradcheck.h).
#include <gtest/gtest.h>

#include "runtime/error.h"
#include "runtime/ops.h"
#include "runtime/ops_layout.h"
#include "tests/support/compare.h"
#include "tests/support/fixtures.h"
#include "tests/support/gradcheck.h"

namespace endodepth {
namespace {

using testing::allClose;
using testing::GradInput;
using testing::randomValues;

constexpr const char* kFix = "layout.safetensors";

std::vector<double> refPermute(const std::vector<double>& x, const Shape& s, const std::vector<int>& dims) {
  const int nd = static_cast<int>(s.size());
  std::vector<std::int64_t> stride(s.size(), 1);
  for (int i = nd - 2; i >= 0; --i) stride[i] = stride[i + 1] * s[i + 1];
  Shape os(s.size());
  for (int i = 0; i < nd; ++i) os[i] = s[dims[i]];
  std::vector<double> out(x.size());
  std::vector<std::int64_t> idx(s.size(), 0);
  for (std::size_t o = 0; o < out.size(); ++o) {
    std::int64_t r = static_cast<std::int64_t>(o), src = 0;
    for (int i = nd - 1; i >= 0; --i) {
      idx[i] = r % os[i];
      r /= os[i];
    }
    for (int i = 0; i < nd; ++i) src += idx[i] * stride[dims[i]];
    out[o] = x[static_cast<std::size_t>(src)];
  }
  return out;
}

TEST(Permute, GradCheckOverRanksAndOrders) {
  struct Case {
    Shape s;
    std::vector<int> dims;
  };
  for (const Case& c : {Case{{2, 3, 5, 7}, {0, 2, 3, 1}}, Case{{2, 3, 5, 7}, {3, 1, 0, 2}},
                        Case{{4, 9, 5}, {1, 0, 2}}, Case{{6, 11}, {1, 0}}, Case{{13}, {0}}}) {
    const auto n = static_cast<std::size_t>(shapeNumel(c.s));
    EXPECT_TRUE(testing::gradCheck(
        "permute", [&](const std::vector<Tensor>& t) { return permute(t[0], c.dims); },
        [&](const auto& in) { return refPermute(in[0], c.s, c.dims); },
        {GradInput{c.s, randomValues(n, -1, 1, 5)}}));
  }
}

TEST(Reshape, IsAViewWithGradient) {
  const Tensor x = Tensor::fromHost({1, 2, 3, 4, 5, 6}, {2, 3}, true);
  const Tensor y = reshape(x, {3, -1});
  EXPECT_EQ(y.shape(), (Shape{3, 2}));
  EXPECT_EQ(y.impl()->storage, x.impl()->storage) << "no copy";
  y.backward(Tensor::fromHost({1, 2, 3, 4, 5, 6}, {3, 2}));
  EXPECT_TRUE(allClose(x.grad(), {1, 2, 3, 4, 5, 6}, 0, 0, "dx"));
  EXPECT_THROW(reshape(x, {4, -1}), Error);
  EXPECT_THROW(reshape(x, {-1, -1}), Error);
  EXPECT_THROW(reshape(x, {7}), Error);
  EXPECT_TRUE(testing::gradCheck(
      "reshape",
      [](const std::vector<Tensor>& t) {
        return mul(reshape(t[0], {5, 3}), reshape(t[0], {5, 3}));
      },
      [](const auto& in) {
        std::vector<double> o(in[0]);
        for (auto& v : o) v = v * v;
        return o;
      },
      {GradInput{{3, 5}, randomValues(15, -1, 1, 6)}}));
}

TEST(Permute, RejectsBadDims) {
  const Tensor x = Tensor::zeros({2, 3, 4});
  EXPECT_THROW(permute(x, {0, 1}), Error);
  EXPECT_THROW(permute(x, {0, 1, 1}), Error);
  EXPECT_THROW(permute(x, {0, 1, 3}), Error);
  EXPECT_THROW(permute(Tensor::zeros({1, 2, 3, 4, 5}), {0, 1, 2, 3, 4}), Error);
}

TEST(Gather, GradCheckWithRepeatedAndOutOfRangeIndices) {
  const Shape xs{3, 2, 9}, is{3, 2, 5};
  std::vector<double> idx(30);
  for (std::size_t i = 0; i < idx.size(); ++i)
    idx[i] = static_cast<double>((i * 7) % 11) - 1;  // -1..9: some out
  idx[0] = idx[1] = idx[2] = 4;                      // repeats
  EXPECT_TRUE(testing::gradCheck(
      "gatherLastAxis", [](const std::vector<Tensor>& t) { return gatherLastAxis(t[0], t[1]); },
      [&](const auto& in) {
        std::vector<double> o(30);
        for (std::size_t i = 0; i < o.size(); ++i) {
          const auto r = i / 5;
          const int j = static_cast<int>(in[1][i]);
          o[i] = (j >= 0 && j < 9) ? in[0][r * 9 + static_cast<std::size_t>(j)] : 0.0;
        }
        return o;
      },
      {GradInput{xs, randomValues(54, -1, 1, 7)}, GradInput{is, idx, false}}));
  EXPECT_THROW(gatherLastAxis(Tensor::zeros({3, 9}), Tensor::zeros({2, 5})), Error);
}

TEST(LayoutReference, MatchesPyTorch) {
  {
    const Tensor x = Tensor::fromHost(testing::fixtureValues(kFix, "permute.x"),
                                      testing::fixtureShape(kFix, "permute.x"), true);
    const Tensor y = permute(x, {0, 2, 3, 1});
    EXPECT_EQ(y.shape(), testing::fixtureShape(kFix, "permute.out"));
    EXPECT_TRUE(allClose(y, testing::fixtureValues(kFix, "permute.out"), 0, 0, "permute"));
    y.backward(Tensor::fromHost(testing::fixtureValues(kFix, "permute.g"), y.shape()));
    EXPECT_TRUE(allClose(x.grad(), testing::fixtureValues(kFix, "permute.grad_x"), 0, 0, "permute grad"));
  }
  {
    const Tensor x = Tensor::fromHost(testing::fixtureValues(kFix, "gather.x"),
                                      testing::fixtureShape(kFix, "gather.x"), true);
    const Tensor i = Tensor::fromHost(testing::fixtureValues(kFix, "gather.index"),
                                      testing::fixtureShape(kFix, "gather.index"));
    const Tensor y = gatherLastAxis(x, i);
    EXPECT_TRUE(allClose(y, testing::fixtureValues(kFix, "gather.out"), 0, 0, "gather"));
    y.backward(Tensor::fromHost(testing::fixtureValues(kFix, "gather.g"), y.shape()));
    EXPECT_TRUE(allClose(x.grad(), testing::fixtureValues(kFix, "gather.grad_x"), 1e-6, 1e-7, "gather grad"));
  }
}

}  // namespace
}  // namespace endodepth
