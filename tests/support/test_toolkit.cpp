// The test toolkit must catch what it is there to catch: a wrong gradient, a backward that ignores
// accumulation, a backward that reads its (garbage) destination, and it must report the worst element.
#include <gtest/gtest.h>

#include <cmath>

#include "runtime/autograd.h"
#include "runtime/error.h"
#include "runtime/ops.h"
#include "tests/support/compare.h"
#include "tests/support/fixtures.h"
#include "tests/support/gradcheck.h"

namespace endodepth {
namespace {

using testing::GradInput;

// y = 2x whose backward is supplied by the test.
Tensor twiceWithBackward(const Tensor& x, std::function<void(const Tensor& g, GradSlot)> bwd) {
  Tensor y;
  {
    NoGradGuard ng;
    y = scale(x, 2.0f);
  }
  if (needsGrad({x})) {
    record("twice", {x}, {y}, [x, bwd](const std::vector<Tensor>& g) { bwd(g[0], gradSlot(x)); });
  }
  return y;
}

std::vector<double> refTwice(const std::vector<std::vector<double>>& in) {
  std::vector<double> o(in[0]);
  for (auto& v : o) v *= 2.0;
  return o;
}

const std::vector<GradInput> kInput{GradInput{{9}, testing::randomValues(9, -1, 1, 3)}};

TEST(GradCheck, AcceptsACorrectBackward) {
  EXPECT_TRUE(testing::gradCheck(
      "twice",
      [](const auto& t) {
        return twiceWithBackward(t[0],
                                 [](const Tensor& g, GradSlot s) { axpbyInto(2.0f, g, s.beta, s.grad); });
      },
      refTwice, kInput));
}

TEST(GradCheck, CatchesAWrongGradient) {
  const auto r = testing::gradCheck(
      "twice",
      [](const auto& t) {
        return twiceWithBackward(t[0],
                                 [](const Tensor& g, GradSlot s) { axpbyInto(2.01f, g, s.beta, s.grad); });
      },
      refTwice, kInput);
  EXPECT_FALSE(r);
  EXPECT_NE(std::string(r.message()).find("worst at"), std::string::npos) << r.message();
}

TEST(GradCheck, CatchesABackwardThatOverwritesInsteadOfAccumulating) {
  const auto r = testing::gradCheck(
      "twice",
      [](const auto& t) {
        return twiceWithBackward(t[0], [](const Tensor& g, GradSlot s) { axpbyInto(2.0f, g, 0.0f, s.grad); });
      },
      refTwice, kInput);
  EXPECT_FALSE(r);
  EXPECT_NE(std::string(r.message()).find("accumulated"), std::string::npos) << r.message();
}

TEST(GradCheck, CatchesABackwardThatReadsItsUninitialisedDestination) {
  // Always accumulating (beta = 1) reads the fresh, NaN-poisoned buffer.
  const auto r = testing::gradCheck(
      "twice",
      [](const auto& t) {
        return twiceWithBackward(t[0], [](const Tensor& g, GradSlot s) { axpbyInto(2.0f, g, 1.0f, s.grad); });
      },
      refTwice, kInput);
  EXPECT_FALSE(r);
}

TEST(GradCheck, CatchesAWrongForward) {
  const auto r = testing::gradCheck(
      "scale", [](const auto& t) { return scale(t[0], 2.001f); }, refTwice, kInput);
  EXPECT_FALSE(r);
  EXPECT_NE(std::string(r.message()).find("forward"), std::string::npos);
}

TEST(AllClose, ReportsTheWorstElement) {
  const auto r = testing::allClose(std::vector<float>{1.0f, 2.0f, 3.5f, 4.0f},
                                   std::vector<float>{1.0f, 2.1f, 3.0f, 4.0f}, 1e-3, 1e-6, "probe");
  ASSERT_FALSE(r);
  const std::string msg = r.message();
  EXPECT_NE(msg.find("2 of 4"), std::string::npos) << msg;
  EXPECT_NE(msg.find("worst at [2]"), std::string::npos) << msg;
  EXPECT_NE(msg.find("probe"), std::string::npos) << msg;
  EXPECT_TRUE(testing::allClose(std::vector<float>{1.0f}, std::vector<float>{1.0005f}, 1e-3, 0));
  EXPECT_FALSE(testing::allClose(std::vector<float>{NAN}, std::vector<float>{1.0f}, 1, 1));
  EXPECT_FALSE(testing::allClose(std::vector<float>{1.0f}, std::vector<float>{1.0f, 2.0f}, 1, 1));
}

TEST(Fixtures, PyTorchFixtureIsReadable) {
  const auto& f = testing::fixture("basic.safetensors");
  EXPECT_TRUE(f.contains("add.a"));
  EXPECT_EQ(f.metadata.at("generator"), "tests/reference/gen_basic.py");
  EXPECT_EQ(testing::fixtureShape("basic.safetensors", "add.a"), (Shape{3, 5, 7}));
  EXPECT_THROW(testing::fixture("nope.safetensors"), Error);
}

TEST(Fixtures, SharedDataIsFoundOrSkipped) {
  const auto dir = testing::sharedDataDir();
  if (!dir)
    GTEST_SKIP() << "no real-data fixtures (../shared/data or $ENDODEPTH_TEST_DATA); nothing to check";
  EXPECT_TRUE(std::filesystem::exists(*dir / "README.md")) << *dir;
}

}  // namespace
}  // namespace endodepth
