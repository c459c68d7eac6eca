#include "tests/support/gradcheck.h"

#include <fmt/format.h>

#include <cmath>
#include <limits>
#include <random>

#include "runtime/autograd.h"
#include "tests/support/compare.h"

namespace endodepth::testing {
namespace {

std::vector<float> toFloat(const std::vector<double>& v) {
  return {v.begin(), v.end()};
}

double weightedSum(const std::vector<double>& out, const std::vector<double>& w) {
  double s = 0.0;
  for (std::size_t i = 0; i < out.size(); ++i) s += out[i] * w[i];
  return s;
}

}  // namespace

std::vector<double> randomValues(std::size_t n, double lo, double hi, std::uint32_t seed, double avoid) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> d(lo, hi);
  std::vector<double> v(n);
  for (auto& x : v) {
    do {
      x = d(rng);
    } while (std::fabs(x) < avoid);
  }
  return v;
}

::testing::AssertionResult gradCheck(const std::string& name, const DeviceFn& device,
                                     const ReferenceFn& reference, std::vector<GradInput> inputs,
                                     const GradCheckOptions& o) {
  // Round to fp32 so that both sides see identical inputs.
  std::vector<std::vector<double>> ref_in;
  for (auto& in : inputs) {
    if (static_cast<std::int64_t>(in.values.size()) != shapeNumel(in.shape)) {
      return ::testing::AssertionFailure() << name << ": input values do not match the shape";
    }
    for (auto& x : in.values) x = static_cast<double>(static_cast<float>(x));
    ref_in.push_back(in.values);
  }
  auto makeInputs = [&] {
    std::vector<Tensor> t;
    for (const auto& in : inputs)
      t.push_back(Tensor::fromHost(toFloat(in.values), in.shape, in.differentiable));
    return t;
  };

  // 1. forward
  const std::vector<double> ref_out = reference(ref_in);
  std::vector<Tensor> dev_in = makeInputs();
  // Poison the pool: buffers of the inputs' sizes, full of NaN, are released so that fresh gradient buffers
  // are likely to be handed these (beta = 0 must overwrite, never read).
  {
    NoGradGuard ng;
    constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();
    std::vector<Tensor> poison;
    for (int copy = 0; copy < 8; ++copy) {
      for (const auto& in : inputs) poison.push_back(Tensor::full(in.shape, kNaN));
      poison.push_back(Tensor::full({static_cast<std::int64_t>(ref_out.size())}, kNaN));
    }
  }
  Tensor out = device(dev_in);
  if (static_cast<std::size_t>(out.numel()) != ref_out.size()) {
    return ::testing::AssertionFailure()
           << fmt::format("{}: device output has {} elements ({}), reference {}", name, out.numel(),
                          out.shapeStr(), ref_out.size());
  }
  auto fwd = allClose(out.toHost(), ref_out, o.fwd_rtol, o.fwd_atol, name + " forward");
  if (!fwd) return fwd;

  // 2. backward against central differences of the reference
  std::vector<double> w = randomValues(ref_out.size(), -1.0, 1.0, o.seed);
  for (auto& x : w) x = static_cast<double>(static_cast<float>(x));
  const Tensor W = Tensor::fromHost(toFloat(w), out.shape());
  out.backward(W);
  std::vector<std::vector<float>> first_grads(inputs.size());
  for (std::size_t k = 0; k < inputs.size(); ++k) {
    if (!inputs[k].differentiable) continue;
    const Tensor g = dev_in[k].grad();
    if (!g.defined()) {
      return ::testing::AssertionFailure() << fmt::format("{}: input {} received no gradient", name, k);
    }
    first_grads[k] = g.toHost();
    std::vector<double> numeric(inputs[k].values.size());
    auto x = ref_in;
    for (std::size_t j = 0; j < numeric.size(); ++j) {
      const double x0 = x[k][j];
      const double h = o.eps * std::max(1.0, std::fabs(x0));
      x[k][j] = x0 + h;
      const double lp = weightedSum(reference(x), w);
      x[k][j] = x0 - h;
      const double lm = weightedSum(reference(x), w);
      x[k][j] = x0;
      numeric[j] = (lp - lm) / (2.0 * h);
    }
    double scale = 0.0;
    for (double v : numeric) scale = std::max(scale, std::fabs(v));
    auto r =
        allClose(first_grads[k], numeric, o.rtol, o.atol_scale * scale + 1e-12,
                 fmt::format("{} gradient of input {} (shape {})", name, k, shapeString(inputs[k].shape)));
    if (!r) return r;
  }

  // 3. accumulate: a second forward/backward adds exactly the same gradient again.
  if (o.check_accumulate) {
    Tensor out2 = device(dev_in);
    out2.backward(W);
    for (std::size_t k = 0; k < inputs.size(); ++k) {
      if (!inputs[k].differentiable) continue;
      std::vector<float> twice = first_grads[k];
      for (auto& v : twice) v = 2.0f * v;
      auto r =
          bitwiseEqual(dev_in[k].grad().toHost(), twice,
                       fmt::format("{} accumulated gradient of input {} (expected exactly 2x)", name, k));
      if (!r) return r;
    }
  }
  return ::testing::AssertionSuccess();
}

}  // namespace endodepth::testing
