// The ray-cast kinds of the synthetic generator: `things` (random solids with procedural textures) and
// `laparoscopy` (organ sheets and blobs, instruments, wet highlights, camera degradations). Layout,
// parameters and the exactness argument in docs/data.md, section 7.
#include "data/synth_raycast.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "runtime/error.h"

namespace endodepth::data::synth_detail {
namespace {

using V3 = cv::Vec3d;
constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kPi = 3.14159265358979323846;
constexpr double kScaredFocal = 1035.033325;  // rectified SCARED dataset_1 focal length at 1280x1024
constexpr double kHamlynFocalShare = 0.89;    // Hamlyn-like focal length / width (see docs/data.md)
constexpr double kHamlynBaseline = 5.2864;    // mm, the Hamlyn reader's default baseline

inline double smoothstep(double a, double b, double x) {
  const double t = std::clamp((x - a) / (b - a), 0.0, 1.0);
  return t * t * (3.0 - 2.0 * t);
}

inline V3 mix(const V3& a, const V3& b, double t) {
  return a * (1 - t) + b * t;
}

inline V3 mul(const V3& a, const V3& b) {
  return V3(a[0] * b[0], a[1] * b[1], a[2] * b[2]);
}

inline V3 unit(const V3& v) {
  const double n = cv::norm(v);
  return n > 0 ? v / n : V3(0, 0, 1);
}

double noise(const V3& q, std::uint32_t seed) {
  return valueNoise3(q[0], q[1], q[2], seed);
}

// Fractal sum of value noise, roughly in [-1, 1].
double fbm(const V3& q, std::uint32_t seed, int octaves) {
  double sum = 0, amp = 1, norm = 0, f = 1;
  for (int i = 0; i < octaves; ++i) {
    sum += amp * noise(q * f, seed + static_cast<std::uint32_t>(i) * 101U);
    norm += amp;
    amp *= 0.5;
    f *= 2.03;
  }
  return sum / norm * 1.6;
}

// Cellular noise: distances to the nearest and second-nearest feature point (one per unit cell), and a hash
// of the nearest cell.
struct Cell {
  double f1 = kInf, f2 = kInf;
  std::uint32_t id = 0;
};

Cell voronoi3(const V3& q, std::uint32_t seed) {
  const int ix = static_cast<int>(std::floor(q[0])), iy = static_cast<int>(std::floor(q[1])),
            iz = static_cast<int>(std::floor(q[2]));
  Cell c;
  constexpr double kU = 1.0 / 4294967296.0;
  for (int dz = -1; dz <= 1; ++dz) {
    for (int dy = -1; dy <= 1; ++dy) {
      for (int dx = -1; dx <= 1; ++dx) {
        const std::uint32_t h = latticeHash(ix + dx, iy + dy, iz + dz, seed);
        const std::uint32_t h2 = latticeHash(ix + dx, iy + dy, iz + dz, seed ^ 0x5bd1e995U);
        const V3 f(ix + dx + (h & 0xffffU) * (1.0 / 65536.0), iy + dy + (h >> 16) * (1.0 / 65536.0),
                   iz + dz + h2 * kU);
        const V3 e = f - q;
        const double d = std::sqrt(e.dot(e));
        if (d < c.f1) {
          c.f2 = c.f1;
          c.f1 = d;
          c.id = h2;
        } else if (d < c.f2) {
          c.f2 = d;
        }
      }
    }
  }
  return c;
}

// A random rotation (uniform unit quaternion).
cv::Matx33d randomRotation(Rng& rng) {
  double q[4], n = 0;
  do {
    n = 0;
    for (double& x : q) {
      x = rng.normal();
      n += x * x;
    }
  } while (n < 1e-6);
  n = std::sqrt(n);
  const double w = q[0] / n, x = q[1] / n, y = q[2] / n, z = q[3] / n;
  return cv::Matx33d(1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w), 2 * (x * y + z * w),
                     1 - 2 * (x * x + z * z), 2 * (y * z - x * w), 2 * (x * z - y * w), 2 * (y * z + x * w),
                     1 - 2 * (x * x + y * y));
}

// A rotation whose local z axis is `a` (unit).
cv::Matx33d frameAlong(const V3& a) {
  const V3 t = std::abs(a[0]) < 0.9 ? V3(1, 0, 0) : V3(0, 1, 0);
  const V3 x = unit(t - a * t.dot(a)), y = a.cross(x);
  return cv::Matx33d(x[0], x[1], x[2], y[0], y[1], y[2], a[0], a[1], a[2]);  // rows: world -> local
}

// ------------------------------------------------------------------------------------------------ materials
enum class Tex { Noise, Voronoi, Stripes, Checkers, Gradient, Tissue, Metal };

struct Material {
  Tex tex = Tex::Noise;
  V3 pal[4];          // palette (linear RGB)
  double scale = 10;  // feature size, mm
  V3 dir{1, 0, 0};    // stripes / gradient direction
  std::uint32_t seed = 1;
  double ks = 0.3, shininess = 40, bump = 0.1, bump_scale = 1;
  // Tissue: membrane pal[0], organ pal[1], fat pal[2], vessel pal[3]; amounts of organ, fat, blood.
  double organ = 0.5, fat = 0, blood = 0, vessel = 0.8, vessel_scale = 6, vessel_width = 0.06;
};

V3 palette(const Material& m, double t) {
  t = std::clamp(t, 0.0, 1.0) * 3.0;
  const int i = std::min(2, static_cast<int>(t));
  return mix(m.pal[i], m.pal[i + 1], t - i);
}

V3 tissueAlbedo(const Material& m, const V3& q) {
  const double o = m.organ * smoothstep(-0.6, 0.3, fbm(q / (3 * m.scale), m.seed, 2));
  V3 c = mix(m.pal[0], m.pal[1], o);
  c *= 1 + 0.10 * noise(q / 1.2, m.seed + 1) + 0.06 * noise(q / 0.4, m.seed + 2);
  if (m.fat > 0) {
    const double f = m.fat * smoothstep(0.15, 0.45, fbm(q / (2 * m.scale), m.seed + 3, 3));
    c = mix(c, m.pal[2] * (1 + 0.08 * noise(q / 0.8, m.seed + 4)), f);
  }
  if (m.blood > 0)
    c = mix(c, V3(0.55, 0.015, 0.02), m.blood * smoothstep(0.3, 0.6, fbm(q / (4 * m.scale), m.seed + 5, 3)));
  // Vessels: cell borders of a domain-warped cellular pattern (branching, crack-like), two scales.
  const V3 w(noise(q / 9, m.seed + 6), noise(q / 9, m.seed + 7), noise(q / 9, m.seed + 8));
  const V3 qv = q / m.vessel_scale + w * 0.6;
  const Cell c1 = voronoi3(qv, m.seed + 9);
  double v = 1 - smoothstep(0.0, m.vessel_width, c1.f2 - c1.f1);
  v *= 0.3 + 0.7 * smoothstep(-0.3, 0.3, noise(q / 7, m.seed + 10));    // vessels fade in and out
  const double fine = smoothstep(0.0, 0.5, noise(q / 5, m.seed + 12));  // capillaries, in patches
  if (fine > 0) {
    const Cell c2 = voronoi3(qv * 2.7, m.seed + 11);
    v = std::max(v, 0.5 * (1 - smoothstep(0.0, 0.7 * m.vessel_width, c2.f2 - c2.f1)) * fine);
  }
  return mix(c, m.pal[3], m.vessel * v);
}

V3 albedo(const Material& m, const V3& q) {
  switch (m.tex) {
    case Tex::Noise:
      return palette(m, 0.5 + 0.5 * fbm(q / m.scale, m.seed, 4));
    case Tex::Voronoi: {
      const Cell c = voronoi3(q / m.scale, m.seed);
      return palette(m, (c.id >> 8) * (1.0 / 16777216.0)) *
             (0.45 + 0.55 * smoothstep(0.0, 0.12, c.f2 - c.f1));
    }
    case Tex::Stripes: {
      const double ph = q.dot(m.dir) / m.scale + 0.6 * fbm(q / (3 * m.scale), m.seed, 2);
      return palette(m, smoothstep(-0.3, 0.3, std::sin(2 * kPi * ph)));
    }
    case Tex::Checkers: {
      const V3 g = q / m.scale;
      const int s = static_cast<int>(std::floor(g[0]) + std::floor(g[1]) + std::floor(g[2]));
      return palette(m, (s & 1) ? 0.9 : 0.1) * (1 + 0.1 * noise(g * 3, m.seed));
    }
    case Tex::Gradient: {
      const double t = q.dot(m.dir) / (6 * m.scale);
      return palette(m, t - std::floor(t));
    }
    case Tex::Tissue:
      return tissueAlbedo(m, q);
    case Tex::Metal:
      return m.pal[0] * (1 + 0.12 * noise(V3(q[0] * 3, q[1] * 3, q[2] * 0.15), m.seed) +
                         0.05 * noise(q * 0.5, m.seed + 1));
  }
  return m.pal[0];
}

// ------------------------------------------------------------------------------------------------ geometry
enum class Shape { Ellipsoid, Box, Cylinder, Prism, Sheet };

// A height field Z = h(X, Y) over the camera's X, Y (mm), softly clamped into [zlo, zhi], existing where
// the outline function (an ellipse with a noisy border) is positive; near the outline it curls away from the
// camera (rounded organ borders).
struct Sheet {
  double z0 = 100, a = 0, b = 0, c = 0, zr = 100;  // z0 (1 + a X/zr + b Y/zr + c (X^2 + Y^2)/zr^2)
  struct Bump {
    double x, y, s2inv, a;
  };
  struct Wave {
    double kx, ky, phi, a;
  };
  std::vector<Bump> bumps;
  std::vector<Wave> waves;
  bool outline = false;
  double ox = 0, oy = 0, cth = 1, sth = 0, rx = 50, ry = 50, curl = 0, onoise = 20;
  std::uint32_t oseed = 1;
  double zlo = 30, zhi = 200, clamp_k = 1;

  // Outline function m (> 0 inside) and its gradient.
  double mask(double X, double Y, double* mx, double* my) const {
    const double dx = X - ox, dy = Y - oy;
    const double xl = cth * dx + sth * dy, yl = -sth * dx + cth * dy;
    double g[3];
    const double n = valueNoise3(X / onoise, Y / onoise, 0.5, oseed, g);
    const double m = 1 - xl * xl / (rx * rx) - yl * yl / (ry * ry) + 0.3 * n;
    const double gx = -2 * xl / (rx * rx), gy = -2 * yl / (ry * ry);
    *mx = gx * cth - gy * sth + 0.3 * g[0] / onoise;
    *my = gx * sth + gy * cth + 0.3 * g[1] / onoise;
    return m;
  }

  // h and its gradient.
  double height(double X, double Y, double* hx, double* hy) const {
    const double xr = X / zr, yr = Y / zr;
    double h = z0 * (1 + a * xr + b * yr + c * (xr * xr + yr * yr));
    double gx = z0 * (a + 2 * c * xr) / zr, gy = z0 * (b + 2 * c * yr) / zr;
    for (const Bump& bp : bumps) {
      const double dx = X - bp.x, dy = Y - bp.y, q2 = (dx * dx + dy * dy) * bp.s2inv;
      if (q2 > 60) continue;
      const double e = bp.a * std::exp(-0.5 * q2);
      h += e;
      gx -= e * dx * bp.s2inv;
      gy -= e * dy * bp.s2inv;
    }
    for (const Wave& w : waves) {
      const double ph = w.kx * X + w.ky * Y + w.phi;
      h += w.a * std::sin(ph);
      const double cd = w.a * std::cos(ph);
      gx += cd * w.kx;
      gy += cd * w.ky;
    }
    if (outline && curl > 0) {
      double mx = 0, my = 0;
      const double m = mask(X, Y, &mx, &my);
      if (m < 0.5) {
        const double t = std::clamp(m / 0.5, 0.0, 1.0), s = 1 - t * t * (3 - 2 * t);
        const double ds = m > 0 ? -6 * t * (1 - t) / 0.5 : 0;  // d s / d m
        h += curl * z0 * s * s;
        gx += curl * z0 * 2 * s * ds * mx;
        gy += curl * z0 * 2 * s * ds * my;
      }
    }
    double d1 = 0, d2 = 0;
    const double up = zhi - softplus(zhi - h, clamp_k, &d1);
    const double lo = zlo + softplus(up - zlo, clamp_k, &d2);
    *hx = gx * d1 * d2;
    *hy = gy * d1 * d2;
    return lo;
  }
};

struct Prim {
  Shape shape = Shape::Ellipsoid;
  cv::Matx33d R = cv::Matx33d::eye();  // world -> local
  V3 c{0, 0, 0};                       // centre (world)
  V3 e{1, 1, 1};                // radii / half extents / (radius, -, half-length) / (-, -, half-height)
  std::vector<cv::Vec2d> poly;  // prism outline (local x, y)
  Sheet sheet;
  double bound = kInf;  // bounding sphere radius around c
  double near = 0;      // about the nearest depth (casting order: near first prunes far ones)
  int mat = 0;
  bool instrument = false;
  bool local_tex = true;  // texture in local coordinates (moves with the object), else world
};

struct Hit {
  double t = kInf;
  int prim = -1;
  V3 n{0, 0, -1};  // world normal, facing the ray
};

constexpr double kTmin = 1e-6;

// Each returns the ray parameter of the nearest hit in (kTmin, tmax) and its local normal, or kInf.
double hitEllipsoid(const V3& o, const V3& d, const V3& e, double tmax, V3& n) {
  const V3 os(o[0] / e[0], o[1] / e[1], o[2] / e[2]), ds(d[0] / e[0], d[1] / e[1], d[2] / e[2]);
  const double a = ds.dot(ds), b = os.dot(ds), c = os.dot(os) - 1, disc = b * b - a * c;
  if (disc < 0) return kInf;
  const double t = (-b - std::sqrt(disc)) / a;
  if (t <= kTmin || t >= tmax) return kInf;
  const V3 p = os + ds * t;
  n = V3(p[0] / e[0], p[1] / e[1], p[2] / e[2]);
  return t;
}

double hitBox(const V3& o, const V3& d, const V3& e, double tmax, V3& n) {
  double t0 = -kInf, t1 = kInf;
  int axis = 0;
  double sign = 1;
  for (int k = 0; k < 3; ++k) {
    if (std::abs(d[k]) < 1e-15) {
      if (std::abs(o[k]) > e[k]) return kInf;
      continue;
    }
    double ta = (-e[k] - o[k]) / d[k], tb = (e[k] - o[k]) / d[k];
    double s = -1;
    if (ta > tb) {
      std::swap(ta, tb);
      s = 1;
    }
    if (ta > t0) {
      t0 = ta;
      axis = k;
      sign = s;
    }
    t1 = std::min(t1, tb);
  }
  if (t0 > t1 || t0 <= kTmin || t0 >= tmax) return kInf;
  n = V3(0, 0, 0);
  n[axis] = sign;
  return t0;
}

double hitCylinder(const V3& o, const V3& d, double r, double h, double tmax, V3& n) {
  double best = kInf;
  const double a = d[0] * d[0] + d[1] * d[1], b = o[0] * d[0] + o[1] * d[1],
               c = o[0] * o[0] + o[1] * o[1] - r * r;
  if (a > 1e-15) {
    const double disc = b * b - a * c;
    if (disc >= 0) {
      const double t = (-b - std::sqrt(disc)) / a;
      if (t > kTmin && t < tmax && std::abs(o[2] + t * d[2]) <= h) {
        best = t;
        n = V3(o[0] + t * d[0], o[1] + t * d[1], 0);
      }
    }
  }
  if (std::abs(d[2]) > 1e-15) {
    for (double zc : {-h, h}) {
      const double t = (zc - o[2]) / d[2];
      if (t <= kTmin || t >= std::min(best, tmax)) continue;
      const double x = o[0] + t * d[0], y = o[1] + t * d[1];
      if (x * x + y * y <= r * r) {
        best = t;
        n = V3(0, 0, zc);
      }
    }
  }
  return best;
}

double cross2(double ax, double ay, double bx, double by) {
  return ax * by - ay * bx;
}

bool insidePolygon(const std::vector<cv::Vec2d>& poly, double x, double y) {
  bool in = false;
  for (std::size_t i = 0, j = poly.size() - 1; i < poly.size(); j = i++) {
    const cv::Vec2d &a = poly[i], &b = poly[j];
    if ((a[1] > y) != (b[1] > y) && x < (b[0] - a[0]) * (y - a[1]) / (b[1] - a[1]) + a[0]) in = !in;
  }
  return in;
}

double hitPrism(const V3& o, const V3& d, const std::vector<cv::Vec2d>& poly, double h, double tmax, V3& n) {
  double best = kInf;
  for (std::size_t i = 0; i < poly.size(); ++i) {
    const cv::Vec2d& p0 = poly[i];
    const cv::Vec2d& p1 = poly[(i + 1) % poly.size()];
    const double ex = p1[0] - p0[0], ey = p1[1] - p0[1];
    const double den = cross2(d[0], d[1], ex, ey);
    if (std::abs(den) < 1e-15) continue;
    const double t = cross2(p0[0] - o[0], p0[1] - o[1], ex, ey) / den;
    if (t <= kTmin || t >= std::min(best, tmax) || std::abs(o[2] + t * d[2]) > h) continue;
    const double s = ((o[0] + t * d[0] - p0[0]) * ex + (o[1] + t * d[1] - p0[1]) * ey) / (ex * ex + ey * ey);
    if (s < 0 || s > 1) continue;
    best = t;
    n = V3(ey, -ex, 0);
  }
  if (std::abs(d[2]) > 1e-15) {
    for (double zc : {-h, h}) {
      const double t = (zc - o[2]) / d[2];
      if (t <= kTmin || t >= std::min(best, tmax)) continue;
      if (insidePolygon(poly, o[0] + t * d[0], o[1] + t * d[1])) {
        best = t;
        n = V3(0, 0, zc);
      }
    }
  }
  return best;
}

// Sheet: the root of g(t) = o_z + t d_z - h(o_x + t d_x, o_y + t d_y) in the bracket where h is clamped
// (g < 0 at Z = zlo, g > 0 at Z = zhi): safeguarded Newton from `t_guess` (the previous ray's root).
double hitSheet(const Sheet& s, const V3& o, const V3& d, double tmax, double& t_guess, V3& n) {
  if (d[2] <= 1e-9) return kInf;
  double lo = (s.zlo - o[2]) / d[2], hi = (s.zhi - o[2]) / d[2];
  if (lo >= tmax) return kInf;
  double hx = 0, hy = 0;
  if (tmax < hi) {  // g increases along the ray (slopes are bounded): no root before tmax when g(tmax) < 0
    hi = tmax;
    if (o[2] + hi * d[2] - s.height(o[0] + hi * d[0], o[1] + hi * d[1], &hx, &hy) < 0) return kInf;
  }
  double t = (t_guess > lo && t_guess < hi) ? t_guess : 0.5 * (lo + hi);
  for (int it = 0; it < 60; ++it) {
    const double g = o[2] + t * d[2] - s.height(o[0] + t * d[0], o[1] + t * d[1], &hx, &hy);
    if (g < 0) {
      lo = t;
    } else {
      hi = t;
    }
    const double dg = d[2] - hx * d[0] - hy * d[1];
    double tn = dg > 0 ? t - g / dg : 0.5 * (lo + hi);
    if (!(tn > lo && tn < hi)) tn = 0.5 * (lo + hi);
    const bool done = std::abs(tn - t) < 1e-9 * (1 + t);
    t = tn;
    if (done || hi - lo < 1e-10 * (1 + t)) break;
  }
  t_guess = t;
  if (t <= kTmin || t >= tmax) return kInf;
  const double X = o[0] + t * d[0], Y = o[1] + t * d[1];
  if (s.outline) {
    double mx = 0, my = 0;
    if (s.mask(X, Y, &mx, &my) <= 0) return kInf;
  }
  s.height(X, Y, &hx, &hy);
  n = V3(hx, hy, -1);
  return t;
}

struct Light {
  V3 pos{0, 0, 0};
  bool point = true;  // point light with 1/r^2 falloff, else directional from -dir
  V3 dir{0, 0, 1};
  double exposure = 1, ambient = 0.03;
};

struct Scene {
  std::vector<Prim> prims;
  std::vector<Material> mats;
  Light light;
  // Laparoscopy camera effects (linear radiance): smoke veil.
  double haze = 0, haze_length = 80;
  V3 smoke{0.8, 0.75, 0.75};
  std::uint32_t haze_seed = 1;
  int instruments = 0;
};

// Nearest hit of the ray o + t d (d unit) with t < tmax; `cache` holds one Newton start per primitive.
Hit cast(const Scene& sc, const V3& o, const V3& d, double tmax, std::vector<double>& cache) {
  Hit best;
  best.t = tmax;
  for (std::size_t i = 0; i < sc.prims.size(); ++i) {
    const Prim& p = sc.prims[i];
    V3 nl;
    double t = kInf;
    if (p.shape == Shape::Sheet) {
      t = hitSheet(p.sheet, o, d, best.t, cache[i], nl);
      if (t < best.t) {
        best.t = t;
        best.prim = static_cast<int>(i);
        best.n = unit(nl);
      }
      continue;
    }
    const V3 oc = p.c - o;
    const double tc = oc.dot(d), dist2 = oc.dot(oc) - tc * tc;
    if (dist2 > p.bound * p.bound || tc + p.bound < 0 || tc - p.bound > best.t) continue;
    const V3 ol = p.R * (o - p.c), dl = p.R * d;
    switch (p.shape) {
      case Shape::Ellipsoid:
        t = hitEllipsoid(ol, dl, p.e, best.t, nl);
        break;
      case Shape::Box:
        t = hitBox(ol, dl, p.e, best.t, nl);
        break;
      case Shape::Cylinder:
        t = hitCylinder(ol, dl, p.e[0], p.e[2], best.t, nl);
        break;
      case Shape::Prism:
        t = hitPrism(ol, dl, p.poly, p.e[2], best.t, nl);
        break;
      case Shape::Sheet:
        break;
    }
    if (t < best.t) {
      best.t = t;
      best.prim = static_cast<int>(i);
      best.n = unit(p.R.t() * nl);
    }
  }
  if (best.prim < 0) best.t = kInf;
  if (best.prim >= 0 && best.n.dot(d) > 0) best.n = -best.n;
  return best;
}

// Diffuse and specular radiance of a hit seen from `eye` (ray direction d).
void shade(const Scene& sc, const Hit& h, const V3& eye, const V3& d, V3& diff, V3& spec) {
  const Prim& p = sc.prims[static_cast<std::size_t>(h.prim)];
  const Material& m = sc.mats[static_cast<std::size_t>(p.mat)];
  const V3 P = eye + d * h.t;
  const V3 q = p.local_tex ? V3(p.R * (P - p.c)) : P;
  V3 n = h.n;
  if (m.bump > 0) {
    double g[3];
    const double bs = 1.0 / m.bump_scale;
    valueNoise3(q[0] * bs, q[1] * bs, q[2] * bs, m.seed + 77, g);
    V3 gv = p.local_tex ? V3(p.R.t() * V3(g[0], g[1], g[2])) : V3(g[0], g[1], g[2]);
    gv -= n * gv.dot(n);
    n = unit(n - m.bump * gv);
  }
  V3 L;
  double irr = 1;
  if (sc.light.point) {
    L = sc.light.pos - P;
    const double r2 = L.dot(L);
    L /= std::sqrt(r2);
    irr = sc.light.exposure / r2;
  } else {
    L = -sc.light.dir;
    irr = sc.light.exposure;
  }
  const double ndl = std::max(0.0, n.dot(L));
  const V3 alb = albedo(m, q);
  diff = alb * (ndl * irr + sc.light.ambient);
  spec = V3(0, 0, 0);
  if (ndl > 0 && m.ks > 0) {
    const V3 H = unit(L - d);
    const double s = m.ks * std::pow(std::max(0.0, n.dot(H)), m.shininess) * irr;
    spec = V3(s, s * 0.98, s * 0.96);
  }
  if (sc.haze > 0) {
    const double a =
        sc.haze * (1 - std::exp(-P[2] / sc.haze_length)) * (0.6 + 0.4 * noise(P / 25.0, sc.haze_seed));
    diff = mix(diff, sc.smoke, a);
    spec *= 1 - a;
  }
}

// Casting order: nearest first, so that far primitives are rejected against the nearest hit so far.
void sortNearFirst(Scene& sc) {
  for (Prim& p : sc.prims) p.near = p.shape == Shape::Sheet ? p.sheet.z0 * 0.8 : p.c[2] - p.bound;
  std::stable_sort(sc.prims.begin(), sc.prims.end(),
                   [](const Prim& a, const Prim& b) { return a.near < b.near; });
}

// ------------------------------------------------------------------------------------------------ rendering
struct View {
  cv::Mat diff, spec;  // CV_64FC3 linear radiance
  cv::Mat z;           // CV_64FC1 depth (Z) of the pixel-centre ray; 0 = no hit
  cv::Mat P;           // CV_64FC3 3-D point of the pixel-centre ray
  cv::Mat id;          // CV_32SC1 primitive of the pixel-centre ray, -1 = none
};

// Renders one view from eye (ex, 0, 0): a ray through each pixel centre, then s x s rays in pixels at a
// geometric or colour edge (adaptive supersampling; the same rule in both views).
View renderView(const Scene& sc, const Camera& cam, double ex, int s) {
  const int W = cam.width, H = cam.height;
  View v;
  v.diff = cv::Mat(H, W, CV_64FC3, cv::Scalar::all(0));
  v.spec = cv::Mat(H, W, CV_64FC3, cv::Scalar::all(0));
  v.z = cv::Mat(H, W, CV_64F, cv::Scalar(0));
  v.P = cv::Mat(H, W, CV_64FC3, cv::Scalar::all(0));
  v.id = cv::Mat(H, W, CV_32S, cv::Scalar(-1));
  cv::Mat& id = v.id;
  std::vector<double> cache(sc.prims.size(), -1);
  const V3 eye(ex, 0, 0);
  auto ray = [&](double x, double y) { return unit(V3((x - cam.cx) / cam.fx, (y - cam.cy) / cam.fy, 1)); };
  for (int y = 0; y < H; ++y) {
    for (int x = 0; x < W; ++x) {
      const V3 d = ray(x, y);
      const Hit h = cast(sc, eye, d, kInf, cache);
      if (h.prim < 0) continue;
      V3 cd, cs;
      shade(sc, h, eye, d, cd, cs);
      v.diff.at<V3>(y, x) = cd;
      v.spec.at<V3>(y, x) = cs;
      const V3 P = eye + d * h.t;
      v.P.at<V3>(y, x) = P;
      v.z.at<double>(y, x) = P[2];
      id.at<int>(y, x) = h.prim;
    }
  }
  if (s <= 1) return v;
  cv::Mat edge(H, W, CV_8U, cv::Scalar(0));
  for (int y = 0; y < H; ++y) {
    for (int x = 0; x < W; ++x) {
      const int nb[4][2] = {{x + 1, y}, {x - 1, y}, {x, y + 1}, {x, y - 1}};
      for (const auto& q : nb) {
        if (q[0] < 0 || q[1] < 0 || q[0] >= W || q[1] >= H) continue;
        const double z0 = v.z.at<double>(y, x), z1 = v.z.at<double>(q[1], q[0]);
        const V3 c0 = v.diff.at<V3>(y, x), c1 = v.diff.at<V3>(q[1], q[0]);
        const double dc =
            std::max({std::abs(c0[0] - c1[0]), std::abs(c0[1] - c1[1]), std::abs(c0[2] - c1[2])});
        if (id.at<int>(y, x) != id.at<int>(q[1], q[0]) || std::abs(z0 - z1) > 0.01 * std::max(z0, z1) ||
            dc > 0.06) {
          edge.at<std::uint8_t>(y, x) = 1;
          break;
        }
      }
    }
  }
  const double inv = 1.0 / (s * s);
  for (int y = 0; y < H; ++y) {
    for (int x = 0; x < W; ++x) {
      if (!edge.at<std::uint8_t>(y, x)) continue;
      V3 ad(0, 0, 0), as(0, 0, 0);
      for (int j = 0; j < s; ++j) {
        for (int i = 0; i < s; ++i) {
          const V3 d = ray(x - 0.5 + (i + 0.5) / s, y - 0.5 + (j + 0.5) / s);
          const Hit h = cast(sc, eye, d, kInf, cache);
          if (h.prim < 0) continue;
          V3 cd, cs;
          shade(sc, h, eye, d, cd, cs);
          ad += cd * inv;
          as += cs * inv;
        }
      }
      v.diff.at<V3>(y, x) = ad;
      v.spec.at<V3>(y, x) = as;
    }
  }
  return v;
}

// ------------------------------------------------------------------------------------------------ scenes
Material randomThingsMaterial(Rng& rng, double size) {
  Material m;
  m.tex = static_cast<Tex>(rng.integer(0, 4));
  for (V3& c : m.pal) c = V3(rng.uniform(0.03, 0.95), rng.uniform(0.03, 0.95), rng.uniform(0.03, 0.95));
  m.scale = size * rng.uniform(0.04, 0.4);
  m.dir = unit(V3(rng.normal(), rng.normal(), rng.normal()));
  m.seed = static_cast<std::uint32_t>(rng.next());
  m.ks = rng.uniform() < 0.5 ? rng.uniform(0.1, 0.8) : 0.0;
  m.shininess = rng.uniform(10, 120);
  m.bump = rng.uniform() < 0.4 ? rng.uniform(0.05, 0.3) : 0.0;
  m.bump_scale = m.scale * rng.uniform(0.3, 1.0);
  return m;
}

// A random solid of bounding radius r at c.
Prim randomSolid(Rng& rng, const V3& c, double r) {
  Prim p;
  p.c = c;
  p.bound = r;
  p.R = randomRotation(rng);
  const int kind = rng.integer(0, 4);
  switch (kind) {
    case 0:
      p.shape = Shape::Ellipsoid;
      p.e = V3(r * rng.uniform(0.3, 1.0), r * rng.uniform(0.3, 1.0), r);
      break;
    case 1: {
      p.shape = Shape::Box;
      const V3 e(rng.uniform(0.2, 1.0), rng.uniform(0.2, 1.0), rng.uniform(0.2, 1.0));
      p.e = e * (r / cv::norm(e));
      break;
    }
    case 2: {
      p.shape = Shape::Cylinder;
      const double rr = rng.uniform(0.2, 0.8), hh = rng.uniform(0.3, 1.0), k = r / std::hypot(rr, hh);
      p.e = V3(rr * k, rr * k, hh * k);
      break;
    }
    case 3: {  // thin rod
      p.shape = Shape::Cylinder;
      const double rr = rng.uniform(0.02, 0.07);
      p.e = V3(rr * r, rr * r, r * std::sqrt(1 - rr * rr));
      break;
    }
    default: {  // extruded star-shaped polygon
      p.shape = Shape::Prism;
      const int nv = rng.integer(3, 8);
      const double hh = rng.uniform(0.15, 0.6), rad = std::sqrt(1 - hh * hh) * r;
      std::vector<double> ang(static_cast<std::size_t>(nv));
      for (double& a : ang) a = rng.uniform(0, 2 * kPi);
      std::sort(ang.begin(), ang.end());
      for (double a : ang) {
        const double rv = rad * rng.uniform(0.35, 1.0);
        p.poly.emplace_back(rv * std::cos(a), rv * std::sin(a));
      }
      p.e = V3(rad, rad, hh * r);
      break;
    }
  }
  return p;
}

Scene thingsScene(const SynthParams& sp, const Camera& cam, Rng& rng) {
  Scene sc;
  const double W = cam.width, fB = cam.fx * cam.baseline_mm;
  const double umax = 0.5 * cam.width / cam.fx, vmax = 0.5 * cam.height / cam.fy;
  const double dmax = sp.things_disparity_max * W * rng.uniform(0.4, 1.0);
  const double zmin = fB / dmax;
  const double zb = fB / (W * rng.uniform(0.01, 0.06));
  // Backdrop: a gently tilted, undulating sheet behind everything.
  {
    Prim p;
    p.shape = Shape::Sheet;
    p.local_tex = false;
    Sheet& s = p.sheet;
    s.z0 = zb;
    s.zr = zb;
    s.a = rng.uniform(-0.2, 0.2);
    s.b = rng.uniform(-0.2, 0.2);
    s.zlo = 0.75 * zb;
    s.zhi = 1.3 * zb;
    s.clamp_k = 0.01 * zb;
    for (int i = 0; i < 2; ++i) {
      const double th = rng.uniform(0, 2 * kPi), k = rng.uniform(3, 12) / zb;
      s.waves.push_back(
          {k * std::cos(th), k * std::sin(th), rng.uniform(0, 2 * kPi), rng.uniform(0, 0.03) * zb});
    }
    p.mat = static_cast<int>(sc.mats.size());
    sc.mats.push_back(randomThingsMaterial(rng, 0.5 * zb));
    sc.prims.push_back(std::move(p));
  }
  const int count = rng.integer(10, 30);
  const double d_back = fB / (0.75 * zb);
  for (int i = 0; i < count; ++i) {
    const double k = rng.uniform(0.05, 0.22);  // bounding radius / centre depth
    // The first object reaches the pair's largest disparity; the others are uniform in disparity.
    const double dhi = fB * (1 - k) / zmin;
    const double dc = i == 0 ? dhi : rng.uniform(std::min(d_back * 1.05, dhi), dhi);
    const double zc = fB / dc;
    const double spread = i == 0 ? 0.5 : 1.1;
    const V3 c(rng.uniform(-spread, spread) * umax * zc + 0.5 * cam.baseline_mm,
               rng.uniform(-spread, spread) * vmax * zc, zc);
    Prim p = randomSolid(rng, c, k * zc);
    p.mat = static_cast<int>(sc.mats.size());
    sc.mats.push_back(randomThingsMaterial(rng, k * zc));
    sc.prims.push_back(std::move(p));
  }
  sortNearFirst(sc);
  sc.light.point = false;
  sc.light.dir = unit(V3(rng.uniform(-0.7, 0.7), rng.uniform(-0.7, 0.7), 1));
  sc.light.ambient = rng.uniform(0.15, 0.4);
  sc.light.exposure = rng.uniform(0.6, 1.0) - sc.light.ambient * 0.5;
  return sc;
}

Material tissueMaterial(const SynthParams& sp, Rng& rng) {
  Material m;
  m.tex = Tex::Tissue;
  const double pale = rng.uniform(0, 1);
  m.pal[0] = V3(0.85 + 0.1 * pale, 0.3 + 0.25 * pale, 0.36 + 0.24 * pale);  // membrane, pink to white
  const double organ = rng.uniform();
  if (organ < 0.5) {
    m.pal[1] = V3(rng.uniform(0.15, 0.3), rng.uniform(0.02, 0.06), rng.uniform(0.07, 0.15));  // purple
  } else if (organ < 0.75) {
    m.pal[1] = V3(rng.uniform(0.25, 0.4), rng.uniform(0.03, 0.07), rng.uniform(0.03, 0.06));  // liver
  } else {
    m.pal[1] = V3(rng.uniform(0.7, 0.85), rng.uniform(0.22, 0.32), rng.uniform(0.24, 0.34));  // bowel
  }
  m.pal[2] = V3(rng.uniform(0.88, 0.96), rng.uniform(0.72, 0.82), rng.uniform(0.42, 0.55));  // fat
  m.pal[3] = V3(rng.uniform(0.45, 0.7), rng.uniform(0.01, 0.05), rng.uniform(0.03, 0.07));   // vessels
  m.organ = rng.uniform(0.4, 1.0);
  m.fat = rng.uniform() < 0.3 ? rng.uniform(0.3, 0.9) : 0.0;
  m.blood = rng.uniform() < 0.12 ? rng.uniform(0.5, 0.9) : 0.0;
  m.vessel = rng.uniform(0.7, 1.0);
  m.vessel_scale = rng.uniform(4, 12);
  m.vessel_width = rng.uniform(0.02, 0.06);
  m.scale = rng.uniform(5, 15);
  m.seed = static_cast<std::uint32_t>(rng.next());
  // Wet tissue: sharper and fewer highlights than the smooth-surface kinds, on gently perturbed normals.
  m.ks = 0.7 * rng.uniform(sp.specular_min, sp.specular_max);
  m.shininess = 3 * rng.uniform(sp.shininess_min, sp.shininess_max);
  m.bump = sp.bump_strength * rng.uniform(0.15, 0.5);
  m.bump_scale = rng.uniform(1.5, 4.0);
  return m;
}

Sheet organSheet(const SynthParams& sp, Rng& rng, double z0, double umax, double vmax, bool backdrop) {
  Sheet s;
  s.z0 = z0;
  s.zr = z0;
  const double slope = backdrop ? 0.5 : 0.35;
  s.a = rng.uniform(-slope, slope);
  s.b = rng.uniform(-slope, slope);
  s.c = rng.uniform(-0.4, 0.6);
  s.zlo = sp.depth_min_mm;
  s.zhi = sp.depth_max_mm;
  s.clamp_k = std::clamp(0.006 * (s.zhi - s.zlo), 0.3, 2.0);
  const int bumps = rng.integer(2, 6);
  for (int i = 0; i < bumps; ++i) {
    const double sd = rng.uniform(0.08, 0.3) * z0;
    s.bumps.push_back({rng.uniform(-1.2, 1.2) * umax * z0, rng.uniform(-1.2, 1.2) * vmax * z0,
                       1.0 / (sd * sd), rng.uniform(-0.15, 0.1) * z0 * sd / (0.3 * z0)});
  }
  for (int i = 0; i < 2; ++i) {
    const double th = rng.uniform(0, 2 * kPi), k = rng.uniform(4, 14) / z0;
    s.waves.push_back(
        {k * std::cos(th), k * std::sin(th), rng.uniform(0, 2 * kPi), rng.uniform(0.002, 0.012) * z0});
  }
  if (!backdrop) {
    s.outline = true;
    s.ox = rng.uniform(-1.0, 1.0) * umax * z0;
    s.oy = rng.uniform(-1.0, 1.0) * vmax * z0;
    const double th = rng.uniform(0, kPi);
    s.cth = std::cos(th);
    s.sth = std::sin(th);
    s.rx = rng.uniform(0.5, 1.4) * umax * z0;
    s.ry = rng.uniform(0.3, 0.8) * s.rx;
    s.curl = rng.uniform(0.03, 0.08);
    s.onoise = rng.uniform(0.15, 0.4) * s.rx;
    s.oseed = static_cast<std::uint32_t>(rng.next());
  }
  return s;
}

// An instrument: a shaft entering from the image border towards a tip, a metal collar and two jaws.
void addInstrument(Scene& sc, const SynthParams& sp, const Camera& cam, Rng& rng) {
  const double umax = 0.5 * cam.width / cam.fx, vmax = 0.5 * cam.height / cam.fy;
  const double zmin = sp.depth_min_mm;
  const double r = rng.uniform(2.5, 5.0);  // 5 mm and 10 mm instruments
  const double zt = rng.uniform(zmin + 2 * r, std::min(zmin + 0.5 * (sp.depth_max_mm - zmin), 130.0));
  const V3 T(rng.uniform(-0.6, 0.6) * umax * zt, rng.uniform(-0.6, 0.6) * vmax * zt, zt);
  const double phi = rng.uniform(0, 2 * kPi);
  const V3 a = unit(V3(std::cos(phi), std::sin(phi), rng.uniform(-0.5, 0.15)));  // tip -> out of view
  // The shaft ends where it leaves the view far out, or at 0.6 depth_min when it comes towards the camera.
  double len = 6 * zt;
  if (a[2] < 0) len = std::min(len, (zt - 0.6 * zmin) / -a[2]);
  Material shaft;
  shaft.tex = Tex::Metal;
  const bool black = rng.uniform() < 0.6;
  const double g = black ? rng.uniform(0.03, 0.07) : rng.uniform(0.35, 0.55);
  shaft.pal[0] = V3(g, g, g * rng.uniform(0.95, 1.05));
  shaft.ks = rng.uniform(1.0, 2.5);
  shaft.shininess = rng.uniform(30, 90);
  shaft.seed = static_cast<std::uint32_t>(rng.next());
  Material metal = shaft;
  const double gm = rng.uniform(0.45, 0.65);
  metal.pal[0] = V3(gm, gm * 0.98, gm * 0.95);
  metal.ks = rng.uniform(1.5, 3.0);
  metal.shininess = rng.uniform(20, 60);
  metal.bump = 0.05;
  metal.bump_scale = 0.3;
  const int ms = static_cast<int>(sc.mats.size());
  sc.mats.push_back(shaft);
  sc.mats.push_back(metal);
  auto cylinder = [&](const V3& from, const V3& to, double radius, int mat) {
    Prim p;
    p.shape = Shape::Cylinder;
    p.c = 0.5 * (from + to);
    const double h = 0.5 * cv::norm(to - from);
    p.R = frameAlong(unit(to - from));
    p.e = V3(radius, radius, h);
    p.bound = std::hypot(radius, h);
    p.mat = mat;
    p.instrument = true;
    sc.prims.push_back(std::move(p));
  };
  const double collar = rng.uniform(1.0, 2.5) * r;
  cylinder(T + a * collar, T + a * len, r, ms);
  cylinder(T, T + a * collar, r * 0.97, ms + 1);
  // Jaws: two boxes hinged at the tip, opened symmetrically about an axis w perpendicular to the shaft.
  const cv::Matx33d F = frameAlong(a);
  const double psi = rng.uniform(0, 2 * kPi);
  const V3 fx(F(0, 0), F(0, 1), F(0, 2)), fy(F(1, 0), F(1, 1), F(1, 2));
  const V3 w = fx * std::cos(psi) + fy * std::sin(psi), u = a.cross(w);
  const double open = rng.uniform(0.0, 0.6), jl = rng.uniform(2.5, 4.5) * r;
  for (double sgn : {-1.0, 1.0}) {
    const V3 j = unit(-a * std::cos(open) + u * (sgn * std::sin(open)));
    const V3 jy = j.cross(w);
    Prim p;
    p.shape = Shape::Box;
    p.c = T + j * (0.5 * jl) + jy * (0.25 * r * sgn);
    p.R = cv::Matx33d(w[0], w[1], w[2], jy[0], jy[1], jy[2], j[0], j[1], j[2]);
    p.e = V3(0.45 * r, 0.25 * r, 0.5 * jl);
    p.bound = cv::norm(p.e);
    p.mat = ms + 1;
    p.instrument = true;
    sc.prims.push_back(std::move(p));
  }
}

Scene laparoscopyScene(const SynthParams& sp, const Camera& cam, Rng& rng) {
  Scene sc;
  const double umax = 0.5 * cam.width / cam.fx, vmax = 0.5 * cam.height / cam.fy;
  const double zmin = sp.depth_min_mm, range = sp.depth_max_mm - zmin;
  auto addSheet = [&](double z0, bool backdrop) {
    Prim p;
    p.shape = Shape::Sheet;
    p.local_tex = false;
    p.sheet = organSheet(sp, rng, z0, umax, vmax, backdrop);
    p.mat = static_cast<int>(sc.mats.size());
    sc.mats.push_back(tissueMaterial(sp, rng));
    sc.prims.push_back(std::move(p));
  };
  addSheet(zmin + rng.uniform(0.2, 0.7) * range, true);
  const int sheets = rng.integer(2, 5);
  for (int i = 0; i < sheets; ++i) addSheet(zmin + rng.uniform(0.04, 0.45) * range, false);
  const int blobs = rng.integer(0, 2);
  for (int i = 0; i < blobs; ++i) {
    const double zc = zmin + rng.uniform(0.2, 0.6) * range;
    const double rad = std::min(rng.uniform(0.2, 0.45) * umax * zc, zc - zmin);
    Prim p;
    p.shape = Shape::Ellipsoid;
    p.R = randomRotation(rng);
    p.c = V3(rng.uniform(-1, 1) * umax * zc, rng.uniform(-1, 1) * vmax * zc, zc);
    p.e = V3(rad * rng.uniform(0.5, 1.0), rad * rng.uniform(0.4, 0.8), rad);
    p.bound = rad;
    p.mat = static_cast<int>(sc.mats.size());
    sc.mats.push_back(tissueMaterial(sp, rng));
    sc.prims.push_back(std::move(p));
  }
  const int instruments = sp.instruments_max <= 0 ? 0
                          : rng.uniform() < 0.3   ? 0
                                                  : rng.integer(1, sp.instruments_max);
  for (int i = 0; i < instruments; ++i) addInstrument(sc, sp, cam, rng);
  sc.instruments = instruments;
  sortNearFirst(sc);
  sc.light.point = true;
  sc.light.pos = V3(0.5 * cam.baseline_mm, rng.uniform(-2, 2), 0);
  sc.light.ambient = 0.03;
  if (!sp.ideal && rng.uniform() < 0.35) {
    sc.haze = rng.uniform(0.03, 0.15);
    sc.haze_length = rng.uniform(40, 150);
    const double g = rng.uniform(0.5, 0.8);
    sc.smoke = V3(g, g * 0.85, g * 0.85);
    sc.haze_seed = static_cast<std::uint32_t>(rng.next());
  }
  // Exposure: a surface facing the light at the 30 % depth quantile of the view gets 0.6-1.0 linear radiance
  // (nearer tissue saturates rarely, farther tissue falls off into the dark as in an endoscope).
  std::vector<double> zs;
  std::vector<double> cache(sc.prims.size(), -1);
  for (int i = 0; i < 64; ++i) {
    const V3 d = unit(V3(rng.uniform(-umax, umax), rng.uniform(-vmax, vmax), 1));
    const Hit h = cast(sc, V3(0, 0, 0), d, kInf, cache);
    zs.push_back(h.prim >= 0 ? h.t * d[2] : zmin + 0.5 * range);
  }
  std::nth_element(zs.begin(), zs.begin() + 19, zs.end());
  sc.light.exposure = rng.uniform(0.6, 1.0) * zs[19] * zs[19];
  return sc;
}

Camera laparoscopyRig(const SynthParams& sp, Rng& rng) {
  Camera c = sp.camera();
  if (sp.rig == "fixed") return c;
  const bool hamlyn = sp.rig == "hamlyn" || (sp.rig == "mixed" && rng.uniform() < 0.4);
  if (hamlyn) {
    c.fx = c.fy = kHamlynFocalShare * sp.width * rng.uniform(0.92, 1.08);
    c.baseline_mm = kHamlynBaseline * rng.uniform(0.95, 1.05);
  } else {
    c.fx = c.fy = kScaredFocal * sp.width / 1280.0 * rng.uniform(0.95, 1.05);
    c.baseline_mm = rng.uniform(4.2, 5.5);
  }
  c.cx = 0.5 * (sp.width - 1) + rng.uniform(-0.03, 0.03) * sp.width;
  c.cy = 0.5 * (sp.height - 1) + rng.uniform(-0.03, 0.03) * sp.height;
  return c;
}

// Camera effects on one view (linear radiance -> 8 bit): vignetting, per-view gain and gamma, blur, noise.
struct Degrade {
  double gain = 1, gamma = 1, vignette = 0, defocus = 0, noise = 0;
  cv::Mat motion;  // motion blur kernel (same for both views), empty = none
  int jpeg = 0;    // JPEG quality, 0 = none
};

void finishView(const View& v, const Camera& cam, const Degrade& dg, double threshold,
                std::uint64_t noise_seed, cv::Mat& img, cv::Mat& clean, cv::Mat& mask) {
  const int W = cam.width, H = cam.height;
  cv::Mat full(H, W, CV_32FC3), cl(H, W, CV_32FC3);
  mask = cv::Mat(H, W, CV_8U);
  const double rmax2 = 0.25 * (W * W + H * H), ex = 1.0 / (2.2 * dg.gamma);
  for (int y = 0; y < H; ++y) {
    for (int x = 0; x < W; ++x) {
      const double r2 = ((x - cam.cx) * (x - cam.cx) + (y - cam.cy) * (y - cam.cy)) / rmax2;
      const double vg = dg.vignette > 0 ? std::pow(1 - dg.vignette * r2, 2) : 1.0;
      const V3 d = v.diff.at<V3>(y, x) * (vg * dg.gain), s = v.spec.at<V3>(y, x) * (vg * dg.gain);
      double added = 0;
      for (int c = 0; c < 3; ++c) {
        const double c0 = 255.0 * std::pow(std::clamp(d[c], 0.0, 1.0), ex);
        const double c1 = 255.0 * std::pow(std::clamp(d[c] + s[c], 0.0, 1.0), ex);
        added = std::max(added, c1 - c0);
        cl.at<cv::Vec3f>(y, x)[c] = static_cast<float>(c0);
        full.at<cv::Vec3f>(y, x)[c] = static_cast<float>(c1);
      }
      mask.at<std::uint8_t>(y, x) = added >= threshold ? 255 : 0;
    }
  }
  cv::Mat noise;
  if (dg.noise > 0) {
    noise = cv::Mat(H, W, CV_32FC3);
    cv::RNG cvrng(noise_seed);
    cvrng.fill(noise, cv::RNG::NORMAL, 0.0, dg.noise);
  }
  for (cv::Mat* m : {&full, &cl}) {
    if (!dg.motion.empty()) cv::filter2D(*m, *m, -1, dg.motion, cv::Point(-1, -1), 0, cv::BORDER_REFLECT);
    if (dg.defocus > 0.05)
      cv::GaussianBlur(*m, *m, cv::Size(0, 0), dg.defocus, dg.defocus, cv::BORDER_REFLECT);
  }
  if (!dg.motion.empty() || dg.defocus > 0.05) {  // the mask follows the blurred highlights
    cv::Mat added;
    cv::subtract(full, cl, added);
    cv::Mat mx = added.reshape(1, H * W);
    cv::reduce(mx, mx, 1, cv::REDUCE_MAX);
    mask = mx.reshape(1, H) >= threshold;
  }
  if (!noise.empty()) {
    full += noise;
    cl += noise;
  }
  full.convertTo(img, CV_8UC3);
  cl.convertTo(clean, CV_8UC3);
  if (dg.jpeg > 0) {
    for (cv::Mat* m : {&img, &clean}) {
      cv::Mat bgr;
      cv::cvtColor(*m, bgr, cv::COLOR_RGB2BGR);
      std::vector<std::uint8_t> buf;
      cv::imencode(".jpg", bgr, buf, {cv::IMWRITE_JPEG_QUALITY, dg.jpeg});
      cv::cvtColor(cv::imdecode(buf, cv::IMREAD_COLOR), *m, cv::COLOR_BGR2RGB);
    }
  }
}

}  // namespace

SynthPair renderRaycastPair(const SynthParams& sp, Rng& rng) {
  const bool lap = sp.kind == SynthKind::Laparoscopy;
  if (!lap && sp.kind != SynthKind::Things)
    throw Error("synth: renderRaycastPair needs things or laparoscopy");
  const Camera cam = lap ? laparoscopyRig(sp, rng) : sp.camera();
  const Scene sc = lap ? laparoscopyScene(sp, cam, rng) : thingsScene(sp, cam, rng);
  const int W = cam.width, H = cam.height;
  const double B = cam.baseline_mm, fB = cam.fx * B;
  const View left = renderView(sc, cam, 0.0, sp.supersample);
  const View right = renderView(sc, cam, B, sp.supersample);

  SynthPair out;
  out.scene = lap ? "laparoscopy" : "things";
  out.camera = cam;
  out.instruments = sc.instruments;
  out.depth_mm = cv::Mat(H, W, CV_32F, cv::Scalar(0));
  out.disparity_px = cv::Mat(H, W, CV_32F, cv::Scalar(0));
  out.disparity_right_px = cv::Mat(H, W, CV_32F, cv::Scalar(0));
  out.occlusion = cv::Mat(H, W, CV_8U, cv::Scalar(0));
  out.valid = cv::Mat(H, W, CV_8U, cv::Scalar(0));
  out.instrument = cv::Mat(H, W, CV_8U, cv::Scalar(0));
  std::vector<double> cache(sc.prims.size(), -1);
  const V3 eye_r(B, 0, 0);
  for (int y = 0; y < H; ++y) {
    for (int x = 0; x < W; ++x) {
      const double zr = right.z.at<double>(y, x);
      if (zr > 0) out.disparity_right_px.at<float>(y, x) = static_cast<float>(fB / zr);
      const double z = left.z.at<double>(y, x);
      if (!(z > 0)) continue;
      out.depth_mm.at<float>(y, x) = static_cast<float>(z);
      out.disparity_px.at<float>(y, x) = static_cast<float>(fB / z);
      out.valid.at<std::uint8_t>(y, x) = 255;
      const int pid = left.id.at<int>(y, x);
      if (sc.prims[static_cast<std::size_t>(pid)].instrument) out.instrument.at<std::uint8_t>(y, x) = 255;
      // Occluded: outside the right image, or the right camera's ray to this point hits something nearer.
      const V3 P = left.P.at<V3>(y, x);
      const double xr = cam.fx * (P[0] - B) / P[2] + cam.cx;
      bool occ = xr < -0.5 || xr > W - 0.5;
      if (!occ) {
        const V3 toP = P - eye_r;
        const double dist = cv::norm(toP);
        const Hit h = cast(sc, eye_r, toP / dist, dist * (1 - 1e-6) - 1e-4, cache);
        occ = h.prim >= 0;
      }
      out.occlusion.at<std::uint8_t>(y, x) = occ ? 255 : 0;
    }
  }

  Degrade dg[2];
  if (!sp.ideal) {
    cv::Mat motion;
    if (lap && rng.uniform() < 0.3) {
      const int len = rng.integer(2, 6);
      const double ang = rng.uniform(0, kPi);
      motion = cv::Mat(2 * len + 1, 2 * len + 1, CV_32F, cv::Scalar(0));
      cv::line(motion,
               cv::Point(len, len) - cv::Point(cvRound(len * std::cos(ang)), cvRound(len * std::sin(ang))),
               cv::Point(len, len) + cv::Point(cvRound(len * std::cos(ang)), cvRound(len * std::sin(ang))),
               cv::Scalar(1.0), 1, cv::LINE_AA);
      motion /= cv::sum(motion)[0];
    }
    const int jpeg = lap && rng.uniform() < 0.7 ? rng.integer(70, 95) : 0;
    const double vignette = lap ? rng.uniform(0.05, 0.35) : 0.0;
    const double base_gain = lap ? 1.0 : rng.uniform(0.8, 1.2);
    for (Degrade& d : dg) {
      d.gain = base_gain * (lap ? rng.uniform(0.95, 1.05) : rng.uniform(0.85, 1.15));
      d.gamma = lap ? rng.uniform(0.95, 1.05) : rng.uniform(0.8, 1.25);
      d.vignette = vignette;
      d.defocus = rng.uniform(0.0, lap ? 0.7 : 1.0);
      d.noise = sp.noise_sigma * rng.uniform(0.5, 1.5);
      d.motion = motion;
      d.jpeg = jpeg;
    }
  }
  const std::uint64_t ns = rng.next();
  finishView(left, cam, dg[0], sp.highlight_threshold, splitmix64(ns), out.left, out.left_clean,
             out.highlight_left);
  finishView(right, cam, dg[1], sp.highlight_threshold, splitmix64(ns + 1), out.right, out.right_clean,
             out.highlight_right);
  return out;
}

}  // namespace endodepth::data::synth_detail
