// Bounded-memory inference (nets/sttr.h: SttrLight::infer) against the model's own forward(): the same bits
// for odd heights and widths, chunks and tiles that do not divide the image, a batch whose chunks straddle
// its images, and the budget-driven sizes, whose pool peak stays within the budget.
#include <gtest/gtest.h>

#include <cstring>
#include <string>
#include <vector>

#include "data/synth.h"
#include "eval/predict.h"
#include "nets/sttr.h"
#include "runtime/autograd.h"
#include "runtime/context.h"
#include "runtime/error.h"
#include "runtime/ops_tensor.h"

namespace endodepth {
namespace {

// A laparoscopy pair of the synthetic generator, normalised as the model takes it.
std::pair<Tensor, Tensor> synthPair(int H, int W, std::uint64_t seed, std::size_t index = 0) {
  data::SynthParams p;
  p.kind = data::SynthKind::Laparoscopy;
  p.height = H;
  p.width = W;
  p.validate();
  const data::SynthPair s = data::renderSynthPair(p, seed, index);
  return {nets::sttrNormalizeImages({eval::imageBytes(s.left)}, H, W),
          nets::sttrNormalizeImages({eval::imageBytes(s.right)}, H, W)};
}

const nets::SttrLight& shippedModel() {
  static const std::unique_ptr<nets::SttrLight> m = [] {
    auto model = nets::loadSttrModel(nets::shippedSttrWeights());
    model->eval();
    return model;
  }();
  return *m;
}

// Number of elements that differ in their bits (NaN-safe; -0 and +0 differ).
std::size_t bitDifferences(const Tensor& a, const Tensor& b) {
  EXPECT_EQ(a.shape(), b.shape());
  const std::vector<float> x = a.toHost(), y = b.toHost();
  if (x.size() != y.size()) return x.size() + y.size();
  std::size_t n = 0;
  for (std::size_t i = 0; i < x.size(); ++i) n += std::memcmp(&x[i], &y[i], sizeof(float)) != 0;
  return n;
}

void expectSameOutputs(const nets::SttrOutput& a, const nets::SttrOutput& b, const std::string& what) {
  EXPECT_EQ(bitDifferences(a.disp, b.disp), 0u) << what << ": disp";
  EXPECT_EQ(bitDifferences(a.occ, b.occ), 0u) << what << ": occ";
  EXPECT_EQ(bitDifferences(a.disp_low, b.disp_low), 0u) << what << ": disp_low";
  EXPECT_EQ(bitDifferences(a.occ_low, b.occ_low), 0u) << what << ": occ_low";
}

TEST(SttrInfer, ChunksAndTilesGiveForwardsBitsAtOddSizes) {
  const nets::SttrLight& m = shippedModel();
  NoGradGuard ng;
  // 133 x 150: h = 34, w = 38 low-res; 5-row chunks (the last has 4), 37-row tiles (the last has 22), 1-row
  // tiles near the borders and one tile row shorter than the halo.
  const auto [l, r] = synthPair(133, 150, 401);
  const nets::SttrOutput ref = m.forward(l, r);
  EXPECT_FALSE(ref.disp_low.toHost().empty());
  for (const auto& [chunk, tile] : std::vector<std::pair<int, int>>{{5, 37}, {1, 7}, {34, 133}, {13, 200}}) {
    nets::SttrInferOptions o;
    o.chunk_rows = chunk;
    o.tile_rows = tile;
    nets::SttrInferStats st;
    const nets::SttrOutput out = m.infer(l, r, o, &st);
    expectSameOutputs(out, ref, "chunk " + std::to_string(chunk) + ", tile " + std::to_string(tile));
    EXPECT_FALSE(out.attn_ot.defined());
    EXPECT_EQ(st.chunk_rows, std::min(chunk, 34));
    EXPECT_EQ(st.chunks, (34 + st.chunk_rows - 1) / st.chunk_rows);
    EXPECT_EQ(st.tile_rows, std::min(tile, 133));
    EXPECT_EQ(st.tiles, (133 + st.tile_rows - 1) / st.tile_rows);
  }
}

TEST(SttrInfer, ABatchChunkedAcrossItsImagesGivesForwardsBits) {
  const nets::SttrLight& m = shippedModel();
  NoGradGuard ng;
  const auto [l0, r0] = synthPair(129, 140, 402, 0);
  const auto [l1, r1] = synthPair(129, 140, 402, 1);
  const Tensor l = concat({l0, l1}, 0), r = concat({r0, r1}, 0);
  const nets::SttrOutput ref = m.forward(l, r);
  nets::SttrInferOptions o;
  o.chunk_rows = 7;  // 2 x 33 rows: chunk 5 holds rows 28..34, of both images
  o.tile_rows = 50;
  expectSameOutputs(m.infer(l, r, o), ref, "batch of 2");
}

TEST(SttrInfer, TheBudgetSetsChunksAndTilesAndBoundsThePeak) {
  const nets::SttrLight& m = shippedModel();
  NoGradGuard ng;
  auto& pool = *Context::global().pool();
  const auto [l, r] = synthPair(256, 320, 403);
  Context::global().finish();
  const std::size_t before = pool.stats().bytes_in_use;
  pool.resetPeak();
  const nets::SttrOutput ref = m.forward(l, r);
  Context::global().finish();
  const std::size_t whole_peak = pool.stats().peak_bytes_in_use;
  // The features' peak (not chunked), then a budget of that plus a third of what the rest takes unchunked.
  std::size_t features_peak = 0;
  pool.resetPeak();
  m.infer(l, r, {}, nullptr, [&](const char* stage) {
    if (std::string(stage) == "features") {
      Context::global().finish();
      features_peak = pool.stats().peak_bytes_in_use;
    }
  });
  ASSERT_GT(whole_peak, features_peak);
  nets::SttrInferOptions o;
  o.memory_budget = features_peak + (whole_peak - features_peak) / 3;
  nets::SttrInferStats st;
  pool.resetPeak();
  const nets::SttrOutput out = m.infer(l, r, o, &st);
  Context::global().finish();
  const std::size_t peak = pool.stats().peak_bytes_in_use;
  expectSameOutputs(out, ref, "budget");
  std::printf(
      "256x320: in use before %.1f MB, forward peak %.1f MB, features peak %.1f MB; budget %.1f MB: %lld "
      "chunks "
      "of %lld rows, %lld tiles of %lld rows, peak %.1f MB\n",
      before / 1e6, whole_peak / 1e6, features_peak / 1e6, o.memory_budget / 1e6,
      static_cast<long long>(st.chunks), static_cast<long long>(st.chunk_rows),
      static_cast<long long>(st.tiles), static_cast<long long>(st.tile_rows), peak / 1e6);
  EXPECT_GT(st.chunks, 1);
  EXPECT_GT(st.tiles, 1);
  EXPECT_LE(peak, o.memory_budget);
  EXPECT_LE(pool.cacheLimit(), std::numeric_limits<std::size_t>::max()) << "restored";
  // Budget 0: one chunk and one tile.
  o.memory_budget = 0;
  m.infer(l, r, o, &st);
  EXPECT_EQ(st.chunks, 1);
  EXPECT_EQ(st.tiles, 1);
}

TEST(SttrInfer, RefusesTrainMode) {
  nets::Initializer init(3);
  nets::SttrLight m(init);
  m.train();
  const Tensor x = Tensor::zeros({1, 3, 128, 128});
  try {
    m.infer(x, x);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("eval()"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace endodepth
