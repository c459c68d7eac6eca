// The statistics of a multi-seed ablation (`endodepth ablation --seeds`, docs/ablation.md, "Several seeds"):
// every variant is trained once per seed from the same initial weights and evaluated on the same test frames;
// these functions turn the evaluations into means and sample standard deviations over the seeds, the paired
// MAE difference of each variant to the baseline (seed by seed) with a percentile-bootstrap confidence
// interval over seeds and test frames, and a verdict on whether the difference exceeds the noise.
//
//   std::vector<AblationRuns> runs = {{"sttr", "STTR", {r_sttr_s1, r_sttr_s2}}, {"op", "STTR+L_OP", {...}}};
//   AblationSummary s = summarizeAblation({1, 2}, runs, "sttr");
//   fmt::print("{}", formatAblationTables(s));
//   writeAblationPlot("ablation.png", s);
//
// The bootstrap (pairedMaeDifference): a resample draws S seeds with replacement out of the S seeds and, for
// each drawn seed, F frames with replacement out of the F test frames; the same frames for the variant and
// the baseline (the pairing is by seed and by frame). Its statistic is the mean over the drawn seeds of
// MAE(variant) - MAE(baseline), each MAE pixel-weighted from the drawn frames' sums and counts (a frame drawn
// twice counts twice; a draw without a GT pixel has MAE 0, as DepthMetrics::mae()). Every index is the next
// output of one std::mt19937_64 seeded with BootstrapOptions::rng_seed, modulo the count (seed first, then
// its frames, resample after resample). The interval's bounds are the (1 - level) / 2 and (1 + level) / 2
// quantiles of the resampled statistics, linearly interpolated between order statistics (the sorted values
// x_0..x_{B-1}, the quantile q at position q (B - 1)).
//
// The rule (exceedsNoise): a variant's MAE difference exceeds the noise when its confidence interval excludes
// 0 and the absolute mean paired difference is larger than the baseline's sample standard deviation of MAE
// over the seeds. The interval covers the test frames' sampling and the seeds seen; the second condition asks
// the difference to stand out against what a change of seed alone does to the baseline.
#pragma once

#include <cstdint>
#include <filesystem>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "eval/evaluation.h"
#include "loss/metrics.h"

namespace endodepth::eval {

struct MeanStd {
  std::size_t n = 0;
  double mean = std::numeric_limits<double>::quiet_NaN();
  double sd = std::numeric_limits<double>::quiet_NaN();  // sample standard deviation (n - 1); NaN for n < 2
};
MeanStd meanStd(const std::vector<double>& values);

// The q-quantile (0 <= q <= 1) of sorted values, linearly interpolated at position q (n - 1). Throws
// endodepth::Error on an empty vector.
double sortedQuantile(const std::vector<double>& sorted, double q);

struct BootstrapOptions {
  int resamples = 2000;
  double level = 0.95;
  std::uint64_t rng_seed = 20240601;
};

// The per-frame depth sums of one run (a variant at one seed), in test-frame order.
using FrameDepths = std::vector<DepthMetrics>;

struct PairedDifference {
  std::vector<double> per_seed;  // MAE(variant) - MAE(baseline) at each seed, mm
  double mean = 0;               // their mean: the point estimate
  double ci_low = 0, ci_high = 0;
  BootstrapOptions bootstrap;
};

// variant[s][f], baseline[s][f]: the frames of seed s (the same frames, in the same order, for every seed and
// both sides). Throws endodepth::Error when the shapes differ, there is no seed or frame, or the options are
// out of range (resamples < 1, level outside (0, 1)).
PairedDifference pairedMaeDifference(const std::vector<FrameDepths>& variant,
                                     const std::vector<FrameDepths>& baseline,
                                     const BootstrapOptions& options = {});

// The rule above. False when the baseline's standard deviation is not finite (fewer than two seeds).
bool exceedsNoise(const PairedDifference& d, double baseline_seed_std);

// One variant's evaluations, one per seed in the order of the seeds.
struct AblationRuns {
  std::string key, label;
  std::vector<EvalResult> runs;
};

struct AblationVariantSummary {
  std::string key, label;
  // Per seed (pixel-weighted ALL figures): depth MAE / RMSE in mm, EPE in px, 3-px error as a share.
  std::vector<double> mae, rmse, epe, bad3;
  MeanStd mae_stats, rmse_stats, epe_stats, bad3_stats;
  std::optional<PairedDifference> paired;  // absent for the baseline itself and without a baseline
  bool exceeds_noise = false;
  std::string verdict;  // one sentence; empty for the baseline
};

struct AblationSummary {
  std::vector<std::uint64_t> seeds;
  std::string baseline_key, baseline_label;  // empty when the baseline is not among the variants
  double baseline_mae_sd = std::numeric_limits<double>::quiet_NaN();  // the baseline's MAE std over seeds
  std::size_t frames = 0;                                             // test frames of every run
  BootstrapOptions bootstrap;
  std::vector<AblationVariantSummary> variants;
};

// Throws endodepth::Error when a variant has not one run per seed or the runs' test frames differ (by name).
AblationSummary summarizeAblation(const std::vector<std::uint64_t>& seeds,
                                  const std::vector<AblationRuns>& variants, const std::string& baseline_key,
                                  const BootstrapOptions& options = {});

// Markdown: the table of means +- std per variant (MAE, RMSE, EPE, 3-px error in %), the paired differences
// with their intervals, one sentence per variant, and every seed's figures.
std::string formatAblationTables(const AblationSummary& s, int precision = 2);
// The same in text form for the terminal (no per-seed table).
std::string formatAblationText(const AblationSummary& s, int precision = 2);
// One row per variant and seed, then the rows "mean" and "std" of each variant; columns variant, label, seed,
// mae_mm, rmse_mm, epe_px, bad3, mae_diff_mm (the paired difference: per seed, its mean, its std),
// mae_diff_ci_low, mae_diff_ci_high (on the mean row).
std::string formatAblationCsv(const AblationSummary& s);
// One panel per figure (MAE, RMSE, EPE, 3-px error): a point per seed and a larger one for the mean of each
// variant. Writes atomically; throws endodepth::Error naming the file on failure.
void writeAblationPlot(const std::filesystem::path& path, const AblationSummary& s);

}  // namespace endodepth::eval
