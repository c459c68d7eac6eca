// Procedural noise for the synthetic generator: seeded 3-D value noise with an analytic gradient, and a
// counter-based random generator so that every pair of a synthetic dataset is reproducible on its own.
#pragma once

#include <cstdint>

namespace endodepth::data::synth_detail {

// SplitMix64: a fast, well-mixed 64-bit hash / generator step.
std::uint64_t splitmix64(std::uint64_t x);

// A small deterministic generator (xoshiro-like quality is not needed; SplitMix64 stream).
class Rng {
 public:
  explicit Rng(std::uint64_t seed) : state_(seed) {}
  std::uint64_t next() { return splitmix64(state_ += 0x9E3779B97F4A7C15ULL); }
  double uniform() { return static_cast<double>(next() >> 11) * (1.0 / 9007199254740992.0); }  // [0, 1)
  double uniform(double a, double b) { return a + (b - a) * uniform(); }
  int integer(int lo, int hi) { return lo + static_cast<int>(uniform() * (hi - lo + 1)); }  // [lo, hi]
  double normal();  // standard normal (Box-Muller)

 private:
  std::uint64_t state_;
};

// A well-mixed 32-bit hash of an integer lattice point (the value noise's lattice values).
std::uint32_t latticeHash(std::int32_t x, std::int32_t y, std::int32_t z, std::uint32_t seed);

// k log(1 + exp(x / k)) and its derivative (a smooth max(0, x)).
double softplus(double x, double k, double* deriv);

// Value noise in [-1, 1] on the integer lattice with quintic interpolation (C2); `grad` (3 doubles) receives
// the analytic gradient when non-null.
double valueNoise3(double x, double y, double z, std::uint32_t seed, double* grad = nullptr);

}  // namespace endodepth::data::synth_detail
