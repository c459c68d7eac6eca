// Shared by the CNN kernel tests: runs an op on the inputs of a PyTorch fixture (tests/reference/gen_cnn.py
// -> tests/reference/data/cnn.safetensors) and compares its output and input gradients with PyTorch's float64
// values.
#pragma once

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <string>
#include <vector>

#include "runtime/tensor.h"
#include "tests/support/compare.h"
#include "tests/support/fixtures.h"

namespace endodepth::testing {

inline constexpr const char* kCnnFixture = "cnn.safetensors";

inline bool cnnHas(const std::string& name) {
  return fixture(kCnnFixture).tensors.count(name) != 0;
}

inline Tensor cnnInput(const std::string& prefix, const std::string& name) {
  const std::string key = prefix + "." + name;
  return Tensor::fromHost(fixtureValues(kCnnFixture, key), fixtureShape(kCnnFixture, key),
                          cnnHas(prefix + ".grad_" + name));
}

// max_i |e_i| (at least 1e-30).
inline double maxAbs(const std::vector<float>& v) {
  double m = 1e-30;
  for (float x : v) m = std::max(m, static_cast<double>(std::fabs(x)));
  return m;
}

// Loads `names` from the fixture `prefix` (an input gets requires_grad when the fixture has its gradient),
// runs `op`, backpropagates the fixture's upstream gradient g and checks out and every grad_<name> with |a -
// e| <= rtol |e| + atol_rel * max|e|. Returns the largest error relative to max|e| seen (for the report).
inline double checkAgainstPyTorch(const std::string& prefix, const std::vector<std::string>& names,
                                  const std::function<Tensor(const std::vector<Tensor>&)>& op, double rtol,
                                  double atol_rel) {
  std::vector<Tensor> in;
  for (const auto& n : names) in.push_back(cnnInput(prefix, n));
  const Tensor y = op(in);
  const auto expect = fixtureValues(kCnnFixture, prefix + ".out");
  EXPECT_EQ(y.shape(), fixtureShape(kCnnFixture, prefix + ".out")) << prefix;
  const auto got = y.toHost();
  EXPECT_TRUE(allClose(got, expect, rtol, atol_rel * maxAbs(expect), prefix + " forward"));
  double worst = maxRelativeError(got, toDouble(expect));
  y.backward(Tensor::fromHost(fixtureValues(kCnnFixture, prefix + ".g"), y.shape()));
  for (std::size_t i = 0; i < names.size(); ++i) {
    const std::string key = prefix + ".grad_" + names[i];
    if (!cnnHas(key)) continue;
    const auto ge = fixtureValues(kCnnFixture, key);
    EXPECT_TRUE(in[i].grad().defined()) << key;
    if (!in[i].grad().defined()) continue;
    const auto ga = in[i].grad().toHost();
    EXPECT_TRUE(allClose(ga, ge, rtol, atol_rel * maxAbs(ge), key));
    worst = std::max(worst, maxRelativeError(ga, toDouble(ge)));
  }
  std::printf("[pytorch] %-22s max error / max|ref| over output and gradients: %.2e\n", prefix.c_str(),
              worst);
  return worst;
}

}  // namespace endodepth::testing
