#include "tests/support/compare.h"

#include <fmt/format.h>

#include <cmath>
#include <cstring>

namespace endodepth::testing {

std::vector<double> toDouble(const std::vector<float>& v) {
  return {v.begin(), v.end()};
}

::testing::AssertionResult allClose(const std::vector<float>& actual, const std::vector<double>& expected,
                                    double rtol, double atol, const std::string& what) {
  if (actual.size() != expected.size()) {
    return ::testing::AssertionFailure()
           << what << ": size mismatch: actual " << actual.size() << ", expected " << expected.size();
  }
  std::size_t bad = 0, worst = 0;
  double worst_ratio = -1.0, max_abs = 0.0, max_rel = 0.0;
  for (std::size_t i = 0; i < actual.size(); ++i) {
    const double a = actual[i], e = expected[i];
    if (std::isnan(e) && std::isnan(a)) continue;
    // A non-finite value on either side counts only as an exact match (inf == inf).
    const double err =
        (!std::isfinite(e) || !std::isfinite(a)) ? (a == e ? 0.0 : INFINITY) : std::fabs(a - e);
    const double ratio = err == 0.0 ? 0.0 : err / (atol + rtol * std::fabs(e));
    if (!(ratio <= 1.0)) ++bad;
    if (ratio > worst_ratio) {
      worst_ratio = ratio;
      worst = i;
    }
    max_abs = std::max(max_abs, err);
    if (e != 0.0) max_rel = std::max(max_rel, err / std::fabs(e));
  }
  if (bad == 0) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << fmt::format(
             "{}: {} of {} elements outside |a-e| <= {:g} + {:g}|e|; worst at [{}]: actual {:.9g}, expected "
             "{:.9g} "
             "(error {:.3g}); max abs error {:.3g}, max rel error {:.3g}",
             what, bad, actual.size(), atol, rtol, worst, actual[worst], expected[worst],
             std::fabs(actual[worst] - expected[worst]), max_abs, max_rel);
}

::testing::AssertionResult allClose(const std::vector<float>& actual, const std::vector<float>& expected,
                                    double rtol, double atol, const std::string& what) {
  return allClose(actual, toDouble(expected), rtol, atol, what);
}

::testing::AssertionResult allClose(const Tensor& actual, const std::vector<float>& expected, double rtol,
                                    double atol, const std::string& what) {
  if (!actual.defined()) return ::testing::AssertionFailure() << what << ": tensor is undefined";
  return allClose(actual.toHost(), toDouble(expected), rtol, atol, what);
}

::testing::AssertionResult bitwiseEqual(const std::vector<float>& a, const std::vector<float>& b,
                                        const std::string& what) {
  if (a.size() != b.size()) {
    return ::testing::AssertionFailure() << what << ": sizes differ: " << a.size() << " vs " << b.size();
  }
  for (std::size_t i = 0; i < a.size(); ++i) {
    if (std::memcmp(&a[i], &b[i], sizeof(float)) != 0) {
      return ::testing::AssertionFailure()
             << fmt::format("{}: first difference at [{}]: {:.9g} vs {:.9g}", what, i, a[i], b[i]);
    }
  }
  return ::testing::AssertionSuccess();
}

double maxRelativeError(const std::vector<float>& actual, const std::vector<double>& expected) {
  double num = 0.0, den = 0.0;
  for (std::size_t i = 0; i < actual.size() && i < expected.size(); ++i) {
    num = std::max(num, std::fabs(actual[i] - expected[i]));
    den = std::max(den, std::fabs(expected[i]));
  }
  return num / std::max(den, 1e-30);
}

}  // namespace endodepth::testing
