#include "data/synth_noise.h"

#include <cmath>

namespace endodepth::data::synth_detail {

std::uint64_t splitmix64(std::uint64_t x) {
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
  return x ^ (x >> 31);
}

double Rng::normal() {
  const double u1 = std::max(uniform(), 1e-300), u2 = uniform();
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586 * u2);
}

std::uint32_t latticeHash(std::int32_t x, std::int32_t y, std::int32_t z, std::uint32_t seed) {
  std::uint32_t h = seed ^ 0x27d4eb2dU;
  h ^= static_cast<std::uint32_t>(x) * 0x8da6b343U;
  h ^= static_cast<std::uint32_t>(y) * 0xd8163841U;
  h ^= static_cast<std::uint32_t>(z) * 0xcb1ab31fU;
  h = (h ^ (h >> 16)) * 0x7feb352dU;
  h = (h ^ (h >> 15)) * 0x846ca68bU;
  h ^= h >> 16;
  return h;
}

double softplus(double x, double k, double* deriv) {
  const double z = x / k;
  if (z > 20) {  // exp(-20) ~ 2e-9: the curve equals its asymptote to far below float precision
    *deriv = 1.0;
    return x;
  }
  const double e = std::exp(z);
  *deriv = e / (1.0 + e);
  return k * std::log1p(e);
}

namespace {

inline double lattice(std::int32_t x, std::int32_t y, std::int32_t z, std::uint32_t seed) {
  return static_cast<double>(latticeHash(x, y, z, seed)) * (2.0 / 4294967295.0) - 1.0;
}

inline double fade(double t) {
  return t * t * t * (t * (t * 6.0 - 15.0) + 10.0);
}
inline double dfade(double t) {
  return 30.0 * t * t * (t * (t - 2.0) + 1.0);
}

}  // namespace

double valueNoise3(double x, double y, double z, std::uint32_t seed, double* grad) {
  const double fx = std::floor(x), fy = std::floor(y), fz = std::floor(z);
  const auto ix = static_cast<std::int32_t>(fx), iy = static_cast<std::int32_t>(fy),
             iz = static_cast<std::int32_t>(fz);
  const double tx = x - fx, ty = y - fy, tz = z - fz;
  const double a = lattice(ix, iy, iz, seed), b = lattice(ix + 1, iy, iz, seed);
  const double c = lattice(ix, iy + 1, iz, seed), d = lattice(ix + 1, iy + 1, iz, seed);
  const double e = lattice(ix, iy, iz + 1, seed), f = lattice(ix + 1, iy, iz + 1, seed);
  const double g = lattice(ix, iy + 1, iz + 1, seed), h = lattice(ix + 1, iy + 1, iz + 1, seed);
  const double u = fade(tx), v = fade(ty), w = fade(tz);
  // n = k0 + k1 u + k2 v + k3 w + k4 uv + k5 vw + k6 wu + k7 uvw
  const double k1 = b - a, k2 = c - a, k3 = e - a, k4 = a - b - c + d, k5 = a - c - e + g, k6 = a - b - e + f;
  const double k7 = -a + b + c - d + e - f - g + h;
  if (grad) {
    grad[0] = dfade(tx) * (k1 + k4 * v + k6 * w + k7 * v * w);
    grad[1] = dfade(ty) * (k2 + k5 * w + k4 * u + k7 * w * u);
    grad[2] = dfade(tz) * (k3 + k6 * u + k5 * v + k7 * u * v);
  }
  return a + k1 * u + k2 * v + k3 * w + k4 * u * v + k5 * v * w + k6 * w * u + k7 * u * v * w;
}

}  // namespace endodepth::data::synth_detail
