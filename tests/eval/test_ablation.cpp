// eval/ablation.h, the statistics of a multi-seed ablation, against host computations written here: mean and
// sample std by hand, the bootstrap reproduced from its documented draws, and cases with a known answer
// (identical variants: an interval of exactly [0, 0]; a constant offset: an interval of one point).
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "eval/ablation.h"
#include "runtime/error.h"

namespace endodepth::eval {
namespace {

DepthMetrics depth(double sum_abs, std::int64_t count) {
  DepthMetrics m;
  m.sum_abs = sum_abs;
  m.sum_sq = sum_abs * sum_abs / static_cast<double>(std::max<std::int64_t>(count, 1));
  m.count = count;
  return m;
}

// seeds x frames of per-frame sums, deterministic but irregular: counts differ from frame to frame (and one
// frame has no GT pixel), so that pixel weighting matters.
std::vector<FrameDepths> makeRuns(std::size_t seeds, std::size_t frames, std::uint32_t salt) {
  std::mt19937 g(salt);
  std::vector<FrameDepths> out(seeds);
  for (std::size_t s = 0; s < seeds; ++s) {
    for (std::size_t f = 0; f < frames; ++f) {
      const std::int64_t count = f == 2 ? 0 : 100 + static_cast<std::int64_t>(g() % 900);
      const double mae = 5.0 + static_cast<double>(g() % 1000) / 100.0;
      out[s].push_back(depth(mae * static_cast<double>(count), count));
    }
  }
  return out;
}

// The statistic for given draws, computed from the definition: per drawn seed, sum the drawn frames' absolute
// errors and pixel counts on each side, divide, subtract; average over the drawn seeds.
double statistic(const std::vector<FrameDepths>& v, const std::vector<FrameDepths>& b,
                 const std::vector<std::size_t>& seed_draws,
                 const std::vector<std::vector<std::size_t>>& frame_draws) {
  double total = 0;
  for (std::size_t k = 0; k < seed_draws.size(); ++k) {
    double va = 0, ba = 0;
    double vc = 0, bc = 0;
    for (const std::size_t f : frame_draws[k]) {
      va += v[seed_draws[k]][f].sum_abs;
      vc += static_cast<double>(v[seed_draws[k]][f].count);
      ba += b[seed_draws[k]][f].sum_abs;
      bc += static_cast<double>(b[seed_draws[k]][f].count);
    }
    total += (vc > 0 ? va / vc : 0.0) - (bc > 0 ? ba / bc : 0.0);
  }
  return total / static_cast<double>(seed_draws.size());
}

TEST(AblationStats, MeanAndSampleStdByHand) {
  const MeanStd m = meanStd({1.0, 2.0, 3.0, 4.0});
  EXPECT_EQ(m.n, 4u);
  EXPECT_DOUBLE_EQ(m.mean, 2.5);
  // sum of squared deviations 2.25 + 0.25 + 0.25 + 2.25 = 5, over n - 1 = 3
  EXPECT_DOUBLE_EQ(m.sd, std::sqrt(5.0 / 3.0));
  const MeanStd one = meanStd({7.0});
  EXPECT_DOUBLE_EQ(one.mean, 7.0);
  EXPECT_TRUE(std::isnan(one.sd)) << "no std from one seed";
  EXPECT_TRUE(std::isnan(meanStd({}).mean));
}

TEST(AblationStats, QuantileInterpolatesBetweenOrderStatistics) {
  const std::vector<double> x{0.0, 10.0, 20.0, 40.0};
  EXPECT_DOUBLE_EQ(sortedQuantile(x, 0.0), 0.0);
  EXPECT_DOUBLE_EQ(sortedQuantile(x, 1.0), 40.0);
  EXPECT_DOUBLE_EQ(sortedQuantile(x, 0.5), 15.0);               // position 1.5
  EXPECT_DOUBLE_EQ(sortedQuantile(x, 0.9), 20.0 + 0.7 * 20.0);  // position 2.7
  EXPECT_DOUBLE_EQ(sortedQuantile({3.0}, 0.025), 3.0);
  EXPECT_THROW(sortedQuantile({}, 0.5), Error);
}

TEST(AblationStats, PairedDifferenceMatchesTheBootstrapReproducedHere) {
  const std::size_t S = 3, F = 5;
  const std::vector<FrameDepths> v = makeRuns(S, F, 11), b = makeRuns(S, F, 12);
  BootstrapOptions o;
  o.resamples = 500;
  o.rng_seed = 77;
  const PairedDifference d = pairedMaeDifference(v, b, o);

  // Per seed: every frame once.
  std::vector<std::size_t> all(F);
  for (std::size_t f = 0; f < F; ++f) all[f] = f;
  double mean = 0;
  ASSERT_EQ(d.per_seed.size(), S);
  for (std::size_t s = 0; s < S; ++s) {
    const double expect = statistic(v, b, {s}, {all});
    EXPECT_NEAR(d.per_seed[s], expect, 1e-12) << "seed " << s;
    mean += expect / static_cast<double>(S);
  }
  EXPECT_NEAR(d.mean, mean, 1e-12);

  // The resamples: one mt19937_64, each index its next output modulo the count, a seed then its F frames.
  std::mt19937_64 rng(77);
  std::vector<double> stats;
  for (int r = 0; r < o.resamples; ++r) {
    std::vector<std::size_t> sd;
    std::vector<std::vector<std::size_t>> fd;
    for (std::size_t k = 0; k < S; ++k) {
      sd.push_back(static_cast<std::size_t>(rng() % S));
      std::vector<std::size_t> frames;
      for (std::size_t j = 0; j < F; ++j) frames.push_back(static_cast<std::size_t>(rng() % F));
      fd.push_back(frames);
    }
    stats.push_back(statistic(v, b, sd, fd));
  }
  std::sort(stats.begin(), stats.end());
  // 2.5% and 97.5% of 500 sorted values: positions 0.025 * 499 = 12.475 and 0.975 * 499 = 486.525.
  const double lo = stats[12] + 0.475 * (stats[13] - stats[12]);
  const double hi = stats[486] + 0.525 * (stats[487] - stats[486]);
  EXPECT_NEAR(d.ci_low, lo, 1e-9);
  EXPECT_NEAR(d.ci_high, hi, 1e-9);
  EXPECT_LT(d.ci_low, d.ci_high);
  EXPECT_EQ(d.bootstrap.resamples, 500);

  // The same options give the same interval; another RNG seed another one.
  const PairedDifference again = pairedMaeDifference(v, b, o);
  EXPECT_EQ(again.ci_low, d.ci_low);
  EXPECT_EQ(again.ci_high, d.ci_high);
  o.rng_seed = 78;
  EXPECT_NE(pairedMaeDifference(v, b, o).ci_low, d.ci_low);
}

TEST(AblationStats, IdenticalVariantsGiveExactlyZero) {
  const std::vector<FrameDepths> v = makeRuns(4, 6, 5);
  const PairedDifference d = pairedMaeDifference(v, v);
  EXPECT_EQ(d.mean, 0.0);
  EXPECT_EQ(d.ci_low, 0.0);
  EXPECT_EQ(d.ci_high, 0.0);
  EXPECT_EQ(d.bootstrap.resamples, 2000) << "the default";
  EXPECT_FALSE(exceedsNoise(d, 0.0)) << "an interval [0, 0] does not exclude 0";

  // Through the summary: a variant identical to the baseline is "the same", within the noise.
  std::vector<AblationRuns> runs(2);
  runs[0] = {"sttr", "STTR", {}};
  for (const FrameDepths& seed : v) {
    EvalResult r;
    for (std::size_t f = 0; f < seed.size(); ++f) {
      FrameResult fr;
      fr.name = "pair_" + std::to_string(f);
      fr.metrics.depth = seed[f];
      r.all.depth.merge(seed[f]);
      r.frames.push_back(fr);
    }
    runs[0].runs.push_back(r);
  }
  runs[1] = {"n2n", "STTR+L_n2n", runs[0].runs};
  const AblationSummary s = summarizeAblation({1, 2, 3, 4}, runs, "sttr");
  ASSERT_TRUE(s.variants[1].paired.has_value());
  EXPECT_EQ(s.variants[1].paired->ci_low, 0.0);
  EXPECT_EQ(s.variants[1].paired->ci_high, 0.0);
  EXPECT_FALSE(s.variants[1].exceeds_noise);
  EXPECT_NE(s.variants[1].verdict.find("the same as STTR"), std::string::npos) << s.variants[1].verdict;
  EXPECT_NE(s.variants[1].verdict.find("within the noise (the interval includes 0)"), std::string::npos);
}

TEST(AblationStats, ConstantOffsetGivesAOnePointIntervalAndTheRule) {
  // Every frame of the variant 1.5 mm worse per pixel: every resample's difference is 1.5 mm.
  const std::vector<FrameDepths> b = makeRuns(3, 4, 9);
  std::vector<FrameDepths> v = b;
  for (FrameDepths& seed : v)
    for (DepthMetrics& m : seed) m.sum_abs += 1.5 * static_cast<double>(m.count);
  const PairedDifference d = pairedMaeDifference(v, b);
  EXPECT_NEAR(d.mean, 1.5, 1e-12);
  // A resample that draws only the frame without GT pixels has difference 0 on both sides' MAE of 0; with 4
  // frames that is rare but possible, so only the upper bound is exact.
  EXPECT_NEAR(d.ci_high, 1.5, 1e-12);
  EXPECT_GT(d.ci_low, 0.0);
  EXPECT_TRUE(exceedsNoise(d, 1.0)) << "interval above 0 and 1.5 > the baseline's std 1.0";
  EXPECT_FALSE(exceedsNoise(d, 2.0)) << "1.5 is within the baseline's seed std 2.0";
  EXPECT_FALSE(exceedsNoise(d, std::nan(""))) << "no std (one seed): no verdict of an effect";
  PairedDifference neg = d;
  neg.mean = -1.5;
  neg.ci_low = -1.6;
  neg.ci_high = -1.4;
  EXPECT_TRUE(exceedsNoise(neg, 1.0)) << "a lower MAE counts the same way";
  neg.ci_high = 0.1;
  EXPECT_FALSE(exceedsNoise(neg, 1.0)) << "an interval containing 0";
}

TEST(AblationStats, BadShapesAndOptionsAreErrors) {
  const std::vector<FrameDepths> v = makeRuns(2, 3, 1);
  EXPECT_THROW(pairedMaeDifference(v, makeRuns(3, 3, 1)), Error);
  EXPECT_THROW(pairedMaeDifference(v, makeRuns(2, 4, 1)), Error);
  EXPECT_THROW(pairedMaeDifference({}, {}), Error);
  BootstrapOptions o;
  o.resamples = 0;
  EXPECT_THROW(pairedMaeDifference(v, v, o), Error);
  o.resamples = 10;
  o.level = 1.0;
  EXPECT_THROW(pairedMaeDifference(v, v, o), Error);
}

// An evaluation with the given per-frame depth sums (the ALL figures their merge) and fixed disparity
// figures.
EvalResult evalOf(const FrameDepths& frames, double epe, double bad3) {
  EvalResult r;
  for (std::size_t f = 0; f < frames.size(); ++f) {
    FrameResult fr;
    fr.index = f;
    fr.name = "pair_" + std::to_string(f);
    fr.metrics.depth = frames[f];
    r.all.depth.merge(frames[f]);
    r.frames.push_back(fr);
  }
  r.all.disp.count = 1000;
  r.all.disp.sum_abs = 1000 * epe;
  r.all.disp.bad_pixels = static_cast<std::int64_t>(std::lround(1000 * bad3));
  return r;
}

TEST(AblationStats, SummaryAggregatesEverySeedAndPairsWithTheBaseline) {
  const std::vector<std::uint64_t> seeds{3, 5, 8};
  const std::vector<FrameDepths> base = makeRuns(3, 4, 21), op = makeRuns(3, 4, 22);
  // The baseline listed second (as with --only op,sttr): pairing is by key, not position.
  std::vector<AblationRuns> runs(2);
  runs[0] = {"op", "STTR+L_OP", {}};
  runs[1] = {"sttr", "STTR", {}};
  for (std::size_t s = 0; s < 3; ++s) {
    runs[0].runs.push_back(evalOf(op[s], 1.0 + 0.1 * static_cast<double>(s), 0.05));
    runs[1].runs.push_back(evalOf(base[s], 1.5, 0.10 + 0.01 * static_cast<double>(s)));
  }
  BootstrapOptions o;
  o.resamples = 300;
  const AblationSummary sum = summarizeAblation(seeds, runs, "sttr", o);
  EXPECT_EQ(sum.baseline_key, "sttr");
  EXPECT_EQ(sum.baseline_label, "STTR");
  EXPECT_EQ(sum.frames, 4u);
  ASSERT_EQ(sum.variants.size(), 2u);
  const AblationVariantSummary& a = sum.variants[0];
  const AblationVariantSummary& bl = sum.variants[1];
  EXPECT_FALSE(bl.paired.has_value());
  EXPECT_TRUE(bl.verdict.empty());
  ASSERT_TRUE(a.paired.has_value());

  // The per-seed MAE: the pixel-weighted merge of the frames, by hand.
  std::vector<double> base_mae;
  for (std::size_t s = 0; s < 3; ++s) {
    double sa = 0, c = 0, sb = 0, cb = 0;
    for (const DepthMetrics& m : op[s]) sa += m.sum_abs, c += static_cast<double>(m.count);
    for (const DepthMetrics& m : base[s]) sb += m.sum_abs, cb += static_cast<double>(m.count);
    EXPECT_NEAR(a.mae[s], sa / c, 1e-12);
    EXPECT_NEAR(bl.mae[s], sb / cb, 1e-12);
    EXPECT_NEAR(a.paired->per_seed[s], sa / c - sb / cb, 1e-12);
    base_mae.push_back(sb / cb);
  }
  const double bm = (base_mae[0] + base_mae[1] + base_mae[2]) / 3.0;
  double ss = 0;
  for (const double x : base_mae) ss += (x - bm) * (x - bm);
  EXPECT_NEAR(bl.mae_stats.mean, bm, 1e-12);
  EXPECT_NEAR(bl.mae_stats.sd, std::sqrt(ss / 2.0), 1e-12);
  EXPECT_NEAR(sum.baseline_mae_sd, std::sqrt(ss / 2.0), 1e-12);
  EXPECT_NEAR(a.epe_stats.mean, 1.1, 1e-12);
  EXPECT_NEAR(a.epe_stats.sd, 0.1, 1e-12);
  EXPECT_NEAR(bl.bad3_stats.mean, 0.11, 1e-12);
  EXPECT_EQ(a.exceeds_noise, exceedsNoise(*a.paired, sum.baseline_mae_sd));
  EXPECT_NE(a.verdict.find("STTR+L_OP: depth MAE"), std::string::npos) << a.verdict;
  EXPECT_NE(a.verdict.find(a.exceeds_noise ? "exceeds the noise" : "within the noise"), std::string::npos)
      << a.verdict;

  // The report: means +- std, the interval, one CSV row per seed plus mean and std.
  const std::string md = formatAblationTables(sum);
  EXPECT_NE(md.find("| STTR+L_OP | "), std::string::npos) << md;
  EXPECT_NE(md.find("300 resamples"), std::string::npos) << md;
  EXPECT_NE(md.find("- " + a.verdict), std::string::npos) << md;
  const std::string csv = formatAblationCsv(sum);
  std::stringstream in(csv);
  std::string line;
  std::vector<std::string> lines;
  while (std::getline(in, line)) lines.push_back(line);
  ASSERT_EQ(lines.size(), 1u + 2u * 5u) << csv;
  EXPECT_EQ(lines[0].rfind("variant,label,seed,mae_mm,", 0), 0u);
  EXPECT_EQ(lines[1].rfind("op,STTR+L_OP,3,", 0), 0u) << lines[1];
  EXPECT_EQ(lines[4].rfind("op,STTR+L_OP,mean,", 0), 0u) << lines[4];
  EXPECT_EQ(lines[10].rfind("sttr,STTR,std,", 0), 0u) << lines[10];

  // The plot: four panels.
  const auto png = std::filesystem::temp_directory_path() /
                   ("endodepth_ablation_plot_" + std::to_string(::getpid()) + ".png");
  writeAblationPlot(png, sum);
  const cv::Mat img = cv::imread(png.string(), cv::IMREAD_COLOR);
  ASSERT_FALSE(img.empty());
  EXPECT_EQ(img.cols, 4 * 480);
  EXPECT_EQ(img.rows, 420);
  if (std::getenv("ENDODEPTH_KEEP_TEST_OUTPUT") == nullptr) std::filesystem::remove(png);

  // Without the baseline: aggregates only.
  const AblationSummary nob = summarizeAblation(seeds, {runs[0]}, "sttr", o);
  EXPECT_TRUE(nob.baseline_key.empty());
  EXPECT_FALSE(nob.variants[0].paired.has_value());
  EXPECT_NE(formatAblationTables(nob).find("No paired differences"), std::string::npos);
}

TEST(AblationStats, SummaryRefusesMismatchedRuns) {
  const std::vector<FrameDepths> r = makeRuns(2, 3, 4);
  AblationRuns a{"sttr", "STTR", {evalOf(r[0], 1, 0), evalOf(r[1], 1, 0)}};
  AblationRuns b{"op", "STTR+L_OP", {evalOf(r[0], 1, 0)}};
  EXPECT_THROW(summarizeAblation({1, 2}, {a, b}, "sttr"), Error) << "one run for two seeds";
  b.runs.push_back(evalOf(r[1], 1, 0));
  b.runs[1].frames[2].name = "other";
  EXPECT_THROW(summarizeAblation({1, 2}, {a, b}, "sttr"), Error) << "other test frames";
  b.runs[1].frames[2].name = a.runs[1].frames[2].name;
  EXPECT_NO_THROW(summarizeAblation({1, 2}, {a, b}, "sttr"));
}

}  // namespace
}  // namespace endodepth::eval
