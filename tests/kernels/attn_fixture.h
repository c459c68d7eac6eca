// Shared helpers of the attention-and-matching tests (fixtures from tests/reference/gen_attention.py).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "runtime/error.h"
#include "runtime/tensor.h"
#include "tests/support/compare.h"
#include "tests/support/fixtures.h"

namespace endodepth::attn_test {

inline constexpr const char* kFix = "attention.safetensors";

inline Tensor fixtureTensor(const std::string& name, bool requires_grad = false) {
  return Tensor::fromHost(testing::fixtureValues(kFix, name), testing::fixtureShape(kFix, name),
                          requires_grad);
}

inline std::vector<float> fixture(const std::string& name) {
  return testing::fixtureValues(kFix, name);
}

// testing::allClose, also printing the largest absolute error and the scale-aware relative error
// max |a - e| / max |e| over the finite expected entries (the figures docs/kernels.md quotes).
inline ::testing::AssertionResult closeReport(const std::vector<float>& a, const std::vector<double>& e,
                                              double rtol, double atol, const std::string& what) {
  double err = 0.0, scale = 0.0;
  for (std::size_t i = 0; i < std::min(a.size(), e.size()); ++i) {
    if (!std::isfinite(e[i])) continue;
    err = std::max(err, std::fabs(a[i] - e[i]));
    scale = std::max(scale, std::fabs(e[i]));
  }
  std::printf("[ error    ] %-48s max abs %.2e  max abs / max |ref| %.2e\n", what.c_str(), err,
              scale > 0 ? err / scale : err);
  return testing::allClose(a, e, rtol, atol, what);
}
inline ::testing::AssertionResult closeReport(const Tensor& a, const std::vector<float>& e, double rtol,
                                              double atol, const std::string& what) {
  if (!a.defined()) return ::testing::AssertionFailure() << what << ": tensor is undefined";
  return closeReport(a.toHost(), std::vector<double>(e.begin(), e.end()), rtol, atol, what);
}

}  // namespace endodepth::attn_test
