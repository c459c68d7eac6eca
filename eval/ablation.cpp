#include "eval/ablation.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <random>

#include "data/plot.h"
#include "runtime/error.h"

namespace endodepth::eval {
namespace {

double frameMae(const FrameDepths& frames, const std::vector<std::size_t>& picks) {
  DepthMetrics m;
  for (const std::size_t f : picks) m.merge(frames[f]);
  return m.mae();
}

std::string num(double v, int precision) {
  return std::isfinite(v) ? fmt::format("{:.{}f}", v, precision) : std::string("nan");
}

std::string signedNum(double v, int precision) {
  return std::isfinite(v) ? fmt::format("{:+.{}f}", v, precision) : std::string("nan");
}

std::string pm(const MeanStd& m, double scale, int precision) {
  return num(scale * m.mean, precision) + " ± " + num(scale * m.sd, precision);
}

std::string seedList(const std::vector<std::uint64_t>& seeds) {
  std::string s;
  for (const std::uint64_t v : seeds) s += (s.empty() ? "" : ", ") + std::to_string(v);
  return s;
}

std::string verdictSentence(const AblationVariantSummary& v, const std::string& baseline_label,
                            double baseline_sd, const BootstrapOptions& b) {
  const PairedDifference& d = *v.paired;
  const bool excludes0 = d.ci_low > 0.0 || d.ci_high < 0.0;
  const std::string change =
      d.mean == 0.0 ? fmt::format("the same as {} on average over the seeds", baseline_label)
                    : fmt::format("{} than {} by {:.2f} mm on average over the seeds",
                                  d.mean < 0 ? "lower" : "higher", baseline_label, std::fabs(d.mean));
  std::string s = fmt::format(
      "{}: depth MAE {} ({:.0f}% CI [{:+.2f}, {:+.2f}] mm; {}'s std over the seeds {:.2f} mm): ", v.label,
      change, 100.0 * b.level, d.ci_low, d.ci_high, baseline_label, baseline_sd);
  if (v.exceeds_noise) return s + "the difference exceeds the noise.";
  if (!excludes0) return s + "within the noise (the interval includes 0).";
  return s + "within the noise (the interval excludes 0, but the difference is not larger than " +
         baseline_label + "'s std over the seeds).";
}

}  // namespace

MeanStd meanStd(const std::vector<double>& values) {
  MeanStd m;
  m.n = values.size();
  if (values.empty()) return m;
  double sum = 0;
  for (const double v : values) sum += v;
  m.mean = sum / static_cast<double>(values.size());
  if (values.size() < 2) return m;
  double ss = 0;
  for (const double v : values) ss += (v - m.mean) * (v - m.mean);
  m.sd = std::sqrt(ss / static_cast<double>(values.size() - 1));
  return m;
}

double sortedQuantile(const std::vector<double>& sorted, double q) {
  if (sorted.empty()) throw Error("sortedQuantile: no values");
  const double h = std::clamp(q, 0.0, 1.0) * static_cast<double>(sorted.size() - 1);
  const auto lo = static_cast<std::size_t>(std::floor(h));
  const std::size_t hi = std::min(lo + 1, sorted.size() - 1);
  return sorted[lo] + (h - static_cast<double>(lo)) * (sorted[hi] - sorted[lo]);
}

PairedDifference pairedMaeDifference(const std::vector<FrameDepths>& variant,
                                     const std::vector<FrameDepths>& baseline, const BootstrapOptions& o) {
  if (o.resamples < 1) throw Error(fmt::format("bootstrap: {} resamples; need at least 1", o.resamples));
  if (!(o.level > 0.0 && o.level < 1.0))
    throw Error(fmt::format("bootstrap: level {} not in (0, 1)", o.level));
  if (variant.empty() || variant.size() != baseline.size()) {
    throw Error(fmt::format("paired difference: {} seeds of the variant, {} of the baseline", variant.size(),
                            baseline.size()));
  }
  const std::size_t nf = variant[0].size();
  if (nf == 0) throw Error("paired difference: no test frame");
  for (std::size_t s = 0; s < variant.size(); ++s) {
    if (variant[s].size() != nf || baseline[s].size() != nf) {
      throw Error(
          fmt::format("paired difference: seed {} has {} frames of the variant and {} of the baseline; "
                      "expected {}",
                      s, variant[s].size(), baseline[s].size(), nf));
    }
  }
  const std::size_t ns = variant.size();
  PairedDifference d;
  d.bootstrap = o;
  std::vector<std::size_t> all(nf);
  for (std::size_t f = 0; f < nf; ++f) all[f] = f;
  for (std::size_t s = 0; s < ns; ++s)
    d.per_seed.push_back(frameMae(variant[s], all) - frameMae(baseline[s], all));
  d.mean = meanStd(d.per_seed).mean;

  std::mt19937_64 rng(o.rng_seed);
  std::vector<double> stats(static_cast<std::size_t>(o.resamples));
  std::vector<std::size_t> picks(nf);
  for (double& stat : stats) {
    double sum = 0;
    for (std::size_t k = 0; k < ns; ++k) {
      const std::size_t s = static_cast<std::size_t>(rng() % ns);
      for (std::size_t& f : picks) f = static_cast<std::size_t>(rng() % nf);
      sum += frameMae(variant[s], picks) - frameMae(baseline[s], picks);
    }
    stat = sum / static_cast<double>(ns);
  }
  std::sort(stats.begin(), stats.end());
  d.ci_low = sortedQuantile(stats, (1.0 - o.level) / 2.0);
  d.ci_high = sortedQuantile(stats, (1.0 + o.level) / 2.0);
  return d;
}

bool exceedsNoise(const PairedDifference& d, double baseline_seed_std) {
  if (!std::isfinite(baseline_seed_std)) return false;
  const bool excludes0 = d.ci_low > 0.0 || d.ci_high < 0.0;
  return excludes0 && std::fabs(d.mean) > baseline_seed_std;
}

AblationSummary summarizeAblation(const std::vector<std::uint64_t>& seeds,
                                  const std::vector<AblationRuns>& variants, const std::string& baseline_key,
                                  const BootstrapOptions& options) {
  if (seeds.empty()) throw Error("ablation summary: no seed");
  if (variants.empty()) throw Error("ablation summary: no variant");
  AblationSummary out;
  out.seeds = seeds;
  out.bootstrap = options;
  const std::vector<FrameResult>& ref = variants[0].runs.at(0).frames;
  out.frames = ref.size();
  std::vector<std::vector<FrameDepths>> depths;  // [variant][seed][frame]
  for (const AblationRuns& v : variants) {
    if (v.runs.size() != seeds.size()) {
      throw Error(
          fmt::format("ablation summary: {} has {} runs for {} seeds", v.label, v.runs.size(), seeds.size()));
    }
    AblationVariantSummary a;
    a.key = v.key;
    a.label = v.label;
    std::vector<FrameDepths> per_seed;
    for (std::size_t s = 0; s < v.runs.size(); ++s) {
      const EvalResult& r = v.runs[s];
      bool same = r.frames.size() == ref.size();
      for (std::size_t f = 0; same && f < ref.size(); ++f) same = r.frames[f].name == ref[f].name;
      if (!same) {
        throw Error(
            fmt::format("ablation summary: {} at seed {} was evaluated on other test frames than {} at "
                        "seed {}",
                        v.label, seeds[s], variants[0].label, seeds[0]));
      }
      a.mae.push_back(r.all.depth.mae());
      a.rmse.push_back(r.all.depth.rmse());
      a.epe.push_back(r.all.disp.epe());
      a.bad3.push_back(r.all.disp.badRate());
      FrameDepths fd;
      for (const FrameResult& f : r.frames) fd.push_back(f.metrics.depth);
      per_seed.push_back(std::move(fd));
    }
    a.mae_stats = meanStd(a.mae);
    a.rmse_stats = meanStd(a.rmse);
    a.epe_stats = meanStd(a.epe);
    a.bad3_stats = meanStd(a.bad3);
    depths.push_back(std::move(per_seed));
    out.variants.push_back(std::move(a));
  }
  const auto base = std::find_if(variants.begin(), variants.end(),
                                 [&](const AblationRuns& v) { return v.key == baseline_key; });
  if (base == variants.end()) return out;
  const auto bi = static_cast<std::size_t>(base - variants.begin());
  out.baseline_key = base->key;
  out.baseline_label = base->label;
  const double base_sd = out.variants[bi].mae_stats.sd;
  out.baseline_mae_sd = base_sd;
  for (std::size_t i = 0; i < out.variants.size(); ++i) {
    if (i == bi) continue;
    AblationVariantSummary& a = out.variants[i];
    a.paired = pairedMaeDifference(depths[i], depths[bi], options);
    a.exceeds_noise = exceedsNoise(*a.paired, base_sd);
    a.verdict = verdictSentence(a, out.baseline_label, base_sd, options);
  }
  return out;
}

std::string formatAblationTables(const AblationSummary& s, int precision) {
  const BootstrapOptions& b = s.bootstrap;
  std::string t = fmt::format("Mean ± sample std over {} seeds ({}), pixel-weighted over {} test frames:\n\n",
                              s.seeds.size(), seedList(s.seeds), s.frames);
  t += "| model | MAE (mm) | RMSE (mm) | EPE (px) | 3px (%) |\n|---|---:|---:|---:|---:|\n";
  for (const AblationVariantSummary& v : s.variants) {
    t += fmt::format("| {} | {} | {} | {} | {} |\n", v.label, pm(v.mae_stats, 1, precision),
                     pm(v.rmse_stats, 1, precision), pm(v.epe_stats, 1, precision),
                     pm(v.bad3_stats, 100, precision));
  }
  if (s.baseline_key.empty()) {
    t += "\nNo paired differences: the baseline (sttr) is not among the variants.\n";
  } else {
    t += fmt::format(
        "\nPaired MAE difference to {} (variant - {}, seed by seed), {:.0f}% percentile-bootstrap CI\n"
        "over seeds and test frames ({} resamples, RNG seed {}):\n\n",
        s.baseline_label, s.baseline_label, 100.0 * b.level, b.resamples, b.rng_seed);
    t += "| model | per seed (mm) | mean (mm) | CI (mm) | exceeds the noise |\n|---|---|---:|---|---|\n";
    for (const AblationVariantSummary& v : s.variants) {
      if (!v.paired) continue;
      std::string per;
      for (const double d : v.paired->per_seed) per += (per.empty() ? "" : ", ") + signedNum(d, precision);
      t += fmt::format("| {} | {} | {} | [{}, {}] | {} |\n", v.label, per,
                       signedNum(v.paired->mean, precision), signedNum(v.paired->ci_low, precision),
                       signedNum(v.paired->ci_high, precision), v.exceeds_noise ? "yes" : "no");
    }
    t += "\n";
    for (const AblationVariantSummary& v : s.variants) {
      if (v.paired) t += "- " + v.verdict + "\n";
    }
  }
  t += "\nEvery seed:\n\n";
  t += "| model | seed | MAE (mm) | RMSE (mm) | EPE (px) | 3px (%) |\n|---|---:|---:|---:|---:|---:|\n";
  for (const AblationVariantSummary& v : s.variants) {
    for (std::size_t i = 0; i < s.seeds.size(); ++i) {
      t +=
          fmt::format("| {} | {} | {} | {} | {} | {} |\n", v.label, s.seeds[i], num(v.mae[i], precision),
                      num(v.rmse[i], precision), num(v.epe[i], precision), num(100.0 * v.bad3[i], precision));
    }
  }
  return t;
}

std::string formatAblationText(const AblationSummary& s, int precision) {
  std::size_t w = 5;
  for (const AblationVariantSummary& v : s.variants) w = std::max(w, v.label.size());
  std::string t = fmt::format("{:<{}}  {:>16}  {:>16}  {:>14}  {:>14}\n", "model", w, "MAE (mm)", "RMSE (mm)",
                              "EPE (px)", "3px (%)");
  for (const AblationVariantSummary& v : s.variants) {
    t += fmt::format("{:<{}}  {:>16}  {:>16}  {:>14}  {:>14}\n", v.label, w, pm(v.mae_stats, 1, precision),
                     pm(v.rmse_stats, 1, precision), pm(v.epe_stats, 1, precision),
                     pm(v.bad3_stats, 100, precision));
  }
  for (const AblationVariantSummary& v : s.variants) {
    if (v.paired) t += v.verdict + "\n";
  }
  return t;
}

std::string formatAblationCsv(const AblationSummary& s) {
  std::string csv =
      "variant,label,seed,mae_mm,rmse_mm,epe_px,bad3,mae_diff_mm,mae_diff_ci_low,mae_diff_ci_high\n";
  auto f6 = [](double v) { return std::isfinite(v) ? fmt::format("{:.6f}", v) : std::string("nan"); };
  for (const AblationVariantSummary& v : s.variants) {
    const PairedDifference* d = v.paired ? &*v.paired : nullptr;
    for (std::size_t i = 0; i < s.seeds.size(); ++i) {
      csv += fmt::format("{},{},{},{},{},{},{},{},,\n", v.key, v.label, s.seeds[i], f6(v.mae[i]),
                         f6(v.rmse[i]), f6(v.epe[i]), f6(v.bad3[i]), d ? f6(d->per_seed[i]) : "");
    }
    csv += fmt::format("{},{},mean,{},{},{},{},{},{},{}\n", v.key, v.label, f6(v.mae_stats.mean),
                       f6(v.rmse_stats.mean), f6(v.epe_stats.mean), f6(v.bad3_stats.mean),
                       d ? f6(d->mean) : "", d ? f6(d->ci_low) : "", d ? f6(d->ci_high) : "");
    csv +=
        fmt::format("{},{},std,{},{},{},{},{},,\n", v.key, v.label, f6(v.mae_stats.sd), f6(v.rmse_stats.sd),
                    f6(v.epe_stats.sd), f6(v.bad3_stats.sd), d ? f6(meanStd(d->per_seed).sd) : "");
  }
  return csv;
}

void writeAblationPlot(const std::filesystem::path& path, const AblationSummary& s) {
  struct Figure {
    const char* title;
    const char* unit;
    double scale;
    std::vector<double> AblationVariantSummary::*values;
  };
  const Figure figures[] = {{"depth MAE", "mm", 1.0, &AblationVariantSummary::mae},
                            {"depth RMSE", "mm", 1.0, &AblationVariantSummary::rmse},
                            {"EPE", "px", 1.0, &AblationVariantSummary::epe},
                            {"3-px error", "%", 100.0, &AblationVariantSummary::bad3}};
  const std::size_t nv = s.variants.size(), ns = s.seeds.size();
  std::vector<data::Panel> panels;
  for (const Figure& fig : figures) {
    data::Panel p{fig.title, fig.unit, false, {}, {}};
    data::Series mean{"mean", {}, {}, 6};
    for (std::size_t i = 0; i < nv; ++i) {
      p.x_ticks.emplace_back(static_cast<double>(i), s.variants[i].label);
      mean.x.push_back(static_cast<double>(i));
      mean.y.push_back(fig.scale * meanStd(s.variants[i].*fig.values).mean);
    }
    p.series.push_back(std::move(mean));
    for (std::size_t k = 0; k < ns; ++k) {
      // The seeds side by side around each variant's tick (up to +-0.25), so that equal values stay visible.
      const double dx = ns > 1 ? -0.25 + 0.5 * static_cast<double>(k) / static_cast<double>(ns - 1) : 0.0;
      data::Series seed{fmt::format("seed {}", s.seeds[k]), {}, {}, 3};
      for (std::size_t i = 0; i < nv; ++i) {
        seed.x.push_back(static_cast<double>(i) + dx);
        seed.y.push_back(fig.scale * (s.variants[i].*fig.values)[k]);
      }
      p.series.push_back(std::move(seed));
    }
    panels.push_back(std::move(p));
  }
  data::writeCurvesPng(path, panels, "variant", 480, 420);
}

}  // namespace endodepth::eval
