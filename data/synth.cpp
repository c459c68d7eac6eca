#include "data/synth.h"

#include <fmt/format.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <exception>
#include <mutex>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <thread>
#include <vector>

#include "data/image_io.h"
#include "data/io_depth.h"
#include "data/synth_noise.h"
#include "data/synth_raycast.h"
#include "runtime/error.h"

namespace endodepth::data {

namespace {

using synth_detail::Rng;
using synth_detail::softplus;
using synth_detail::valueNoise3;

constexpr double kScaredFocal = 1035.033325;  // rectified SCARED dataset_1 focal length at 1280x1024

// Value and gradient of the depth field with respect to (u, v).
struct VG {
  double v = 0, gu = 0, gv = 0;
};

struct Bump {
  double u, v, s2inv, a;  // a * exp(-|p - c|^2 * s2inv / 2)
};
struct Fold {
  bool ring;                       // ring fold around the tube axis (t = rho - o) or a curved ridge
  double c, s, o, kappa, winv, a;  // t = c u + s v - o + kappa (-s u + c v)^2; a * exp(-(t winv)^2 / 2)
};
struct Wave {
  double ku, kv, phi, a;
};

inline double smoothstep(double a, double b, double x) {
  const double t = std::clamp((x - a) / (b - a), 0.0, 1.0);
  return t * t * (3.0 - 2.0 * t);
}

struct Scene {
  bool tube = false;
  // Wall: z0 (1 + a u + b v + c (u^2 + v^2)).
  double z0 = 80, a = 0, b = 0, c = 0;
  // Tube: R / rho, soft-min with zfar.
  double tu0 = 0, tv0 = 0, R = 30, zfar = 180;
  std::vector<Bump> bumps;
  std::vector<Fold> folds;
  std::vector<Wave> waves;
  double zmin = 30, zmax = 200, clamp_k = 2;
  // Appearance.
  std::uint32_t tex_seed = 1;
  double base_scale = 8, vessel_scale = 6, vessel_width = 0.08, cap_scale = 1.5, cap_width = 0.05,
         bump_scale = 0.6;
  double vessel_strength = 0.8, cap_strength = 0.35;
  cv::Vec3d tissue{0.78, 0.36, 0.30}, vessel{0.42, 0.07, 0.08};
  double ks = 0.8, shininess = 60, bump = 0.35, exposure = 1, ambient = 0.03;

  VG depth(double u, double v) const {
    VG r;
    if (tube) {
      const double du = u - tu0, dv = v - tv0;
      const double rho2 = du * du + dv * dv + 1e-4, rho = std::sqrt(rho2);
      const double zt = R / rho, dzt = -R / (rho2 * rho);  // d zt / d(du), times du
      // Soft minimum of zt and zfar: -k log(exp(-zt/k) + exp(-zfar/k)).
      const double k = 0.06 * zfar;
      const double m = std::min(zt, zfar);
      const double ea = std::exp(-(zt - m) / k), eb = std::exp(-(zfar - m) / k);
      const double wa = ea / (ea + eb);
      r.v = m - k * std::log(ea + eb);
      r.gu = wa * dzt * du;
      r.gv = wa * dzt * dv;
    } else {
      r.v = z0 * (1 + a * u + b * v + c * (u * u + v * v));
      r.gu = z0 * (a + 2 * c * u);
      r.gv = z0 * (b + 2 * c * v);
    }
    for (const Bump& bp : bumps) {
      const double du = u - bp.u, dv = v - bp.v;
      const double q2 = (du * du + dv * dv) * bp.s2inv;
      if (q2 > 60) continue;  // exp(-30): below float precision of the depth
      const double e = bp.a * std::exp(-0.5 * q2);
      r.v += e;
      r.gu -= e * du * bp.s2inv;
      r.gv -= e * dv * bp.s2inv;
    }
    for (const Fold& f : folds) {
      double t, tu, tv;
      if (f.ring) {
        const double du = u - tu0, dv = v - tv0, rho = std::sqrt(du * du + dv * dv + 1e-6);
        t = rho - f.o;
        tu = du / rho;
        tv = dv / rho;
      } else {
        const double q = -f.s * u + f.c * v;
        t = f.c * u + f.s * v - f.o + f.kappa * q * q;
        tu = f.c - 2 * f.kappa * q * f.s;
        tv = f.s + 2 * f.kappa * q * f.c;
      }
      const double tw = t * f.winv;
      if (tw * tw > 60) continue;
      const double e = f.a * std::exp(-0.5 * tw * tw);
      r.v += e;
      r.gu -= e * tw * f.winv * tu;
      r.gv -= e * tw * f.winv * tv;
    }
    for (const Wave& w : waves) {
      const double ph = w.ku * u + w.kv * v + w.phi;
      r.v += w.a * std::sin(ph);
      const double cd = w.a * std::cos(ph);
      r.gu += cd * w.ku;
      r.gv += cd * w.kv;
    }
    // Soft clamp into (zmin, zmax): upper first, then lower, so the result is > zmin.
    double d1 = 0, d2 = 0;
    const double up = zmax - softplus(zmax - r.v, clamp_k, &d1);
    const double lo = zmin + softplus(up - zmin, clamp_k, &d2);
    const double chain = d1 * d2;
    r.v = lo;
    r.gu *= chain;
    r.gv *= chain;
    return r;
  }

  cv::Vec3d albedo(const cv::Vec3d& P) const {
    const double bn = valueNoise3(P[0] / base_scale, P[1] / base_scale, P[2] / base_scale, tex_seed);
    const double bn2 = valueNoise3(P[0] / (0.4 * base_scale), P[1] / (0.4 * base_scale),
                                   P[2] / (0.4 * base_scale), tex_seed + 7);
    cv::Vec3d col(tissue[0] * (1 + 0.12 * bn + 0.05 * bn2), tissue[1] * (1 + 0.22 * bn - 0.06 * bn2),
                  tissue[2] * (1 + 0.18 * bn + 0.04 * bn2));
    const double vs = 1.0 / vessel_scale;
    const double vn = valueNoise3(P[0] * vs, P[1] * vs, P[2] * vs, tex_seed + 1) +
                      0.5 * valueNoise3(2.1 * P[0] * vs, 2.1 * P[1] * vs, 2.1 * P[2] * vs, tex_seed + 2);
    const double vessel_w = vessel_strength * (1.0 - smoothstep(0.0, vessel_width, std::abs(vn)));
    const double cs = 1.0 / cap_scale;
    const double cn = valueNoise3(P[0] * cs, P[1] * cs, P[2] * cs, tex_seed + 3);
    const double cap_w = cap_strength * (1.0 - smoothstep(0.0, cap_width, std::abs(cn)));
    const double w = std::max(vessel_w, cap_w);
    return col * (1 - w) + vessel * w;
  }

  // Diffuse and specular radiance (linear RGB) of surface point P with geometric normal n, seen from `eye`.
  void shade(const cv::Vec3d& P, const cv::Vec3d& n, const cv::Vec3d& eye, const cv::Vec3d& light,
             cv::Vec3d& diff, cv::Vec3d& spec) const {
    double g[3];
    const double bs = 1.0 / bump_scale;
    valueNoise3(P[0] * bs, P[1] * bs, P[2] * bs, tex_seed + 4, g);
    cv::Vec3d gv(g[0], g[1], g[2]);
    gv -= n * gv.dot(n);
    cv::Vec3d nb = n - bump * gv;
    nb /= cv::norm(nb);
    cv::Vec3d L = light - P;
    const double r2 = L.dot(L);
    L /= std::sqrt(r2);
    const double ndl = std::max(0.0, nb.dot(L));
    const cv::Vec3d alb = albedo(P);
    const double irr = exposure / r2;
    diff = alb * (ndl * irr + ambient);
    spec = cv::Vec3d(0, 0, 0);
    if (ndl > 0) {
      cv::Vec3d V = eye - P;
      V /= cv::norm(V);
      cv::Vec3d H = L + V;
      H /= cv::norm(H);
      const double nh = std::max(0.0, nb.dot(H));
      const double s = ks * std::pow(nh, shininess) * irr;
      spec = cv::Vec3d(s, s * 0.97, s * 0.95);
    }
  }
};

// Unit normal (towards the camera) of the surface S(u, v) = g(u, v) (u, v, 1).
inline cv::Vec3d surfaceNormal(double u, double v, const VG& g) {
  const cv::Vec3d Su(g.gu * u + g.v, g.gu * v, g.gu), Sv(g.gv * u, g.gv * v + g.v, g.gv);
  // The surface is a graph over viewing rays, so Sv x Su always points towards the camera side (it is (0, 0,
  // -g^2) for a fronto-parallel patch); walls parallel to the optical axis have n_z = 0 and must not be
  // flipped.
  const cv::Vec3d n = Sv.cross(Su);
  const double len = cv::norm(n);
  return len > 0 ? n / len : cv::Vec3d(0, 0, -1);
}

Scene randomScene(const SynthParams& p, Rng& rng) {
  Scene s;
  s.zmin = p.depth_min_mm;
  s.zmax = p.depth_max_mm;
  const double range = s.zmax - s.zmin;
  s.clamp_k = std::clamp(0.006 * range, 0.3, 2.0);
  s.tube = rng.uniform() < p.tube_probability;  // drawn for every kind: `endo` pairs stay as they were
  if (p.kind == SynthKind::Wall) s.tube = false;
  if (p.kind == SynthKind::Tube) s.tube = true;
  const double umax = 0.5 * p.width / p.camera().fx, vmax = 0.5 * p.height / p.camera().fy;
  if (s.tube) {
    s.tu0 = rng.uniform(-0.4, 0.4) * umax;
    s.tv0 = rng.uniform(-0.4, 0.4) * vmax;
    const double z_edge = s.zmin + rng.uniform(0.05, 0.3) * range;
    s.R = z_edge * std::hypot(umax, vmax) * rng.uniform(0.7, 1.0);
    s.zfar = s.zmin + rng.uniform(0.6, 0.95) * range;
    const int rings = rng.integer(1, 4);
    for (int i = 0; i < rings; ++i) {
      Fold f{};
      f.ring = true;
      f.o = rng.uniform(0.15, 0.9) * std::hypot(umax, vmax);
      f.winv = 1.0 / (rng.uniform(0.01, 0.04));
      f.a = -rng.uniform(0.05, 0.2) * (s.R / f.o);
      s.folds.push_back(f);
    }
  } else {
    s.z0 = s.zmin + rng.uniform(0.1, 0.55) * range;
    s.a = rng.uniform(-0.6, 0.6);
    s.b = rng.uniform(-0.6, 0.6);
    s.c = rng.uniform(-0.8, 0.8);
    const int folds = rng.integer(0, 3);
    for (int i = 0; i < folds; ++i) {
      Fold f{};
      const double th = rng.uniform(0, 2 * CV_PI);
      f.c = std::cos(th);
      f.s = std::sin(th);
      f.o = rng.uniform(-0.8, 0.8) * umax;
      f.kappa = rng.uniform(-2.0, 2.0);
      f.winv = 1.0 / rng.uniform(0.02, 0.08);
      f.a = -rng.uniform(0.04, 0.18) * s.z0;
      s.folds.push_back(f);
    }
  }
  const double zref = s.tube ? s.R / (0.6 * std::hypot(umax, vmax)) : s.z0;
  const int bumps = rng.integer(2, 8);
  for (int i = 0; i < bumps; ++i) {
    const double sd = rng.uniform(0.03, 0.2);
    s.bumps.push_back({rng.uniform(-1.1, 1.1) * umax, rng.uniform(-1.1, 1.1) * vmax, 1.0 / (sd * sd),
                       rng.uniform(-0.12, 0.08) * zref});
  }
  const int waves = rng.integer(1, 3);
  for (int i = 0; i < waves; ++i) {
    const double th = rng.uniform(0, 2 * CV_PI), k = rng.uniform(4, 18);
    s.waves.push_back(
        {k * std::cos(th), k * std::sin(th), rng.uniform(0, 2 * CV_PI), rng.uniform(0.005, 0.03) * zref});
  }
  // Appearance.
  s.tex_seed = static_cast<std::uint32_t>(rng.next());
  s.base_scale = rng.uniform(5, 15);
  s.vessel_scale = rng.uniform(3, 9);
  s.vessel_width = rng.uniform(0.08, 0.2);
  s.vessel_strength = rng.uniform(0.5, 0.9);
  s.cap_scale = rng.uniform(0.8, 2.5);
  s.cap_width = rng.uniform(0.04, 0.1);
  s.cap_strength = rng.uniform(0.15, 0.45);
  s.bump_scale = rng.uniform(0.8, 2.5);
  const double hue = rng.uniform(-1, 1), pale = rng.uniform(0, 1);
  s.tissue = cv::Vec3d(0.80 + 0.08 * pale, 0.33 + 0.08 * pale + 0.04 * hue, 0.28 + 0.08 * pale - 0.03 * hue);
  s.vessel = cv::Vec3d(rng.uniform(0.35, 0.55), rng.uniform(0.04, 0.12), rng.uniform(0.05, 0.12));
  s.ks = rng.uniform(p.specular_min, p.specular_max);
  s.shininess = rng.uniform(p.shininess_min, p.shininess_max);
  s.bump = p.bump_strength * rng.uniform(0.5, 1.5);
  // Exposure: a surface facing the light at the median scene depth gets ~0.55 linear radiance.
  std::vector<double> zs;
  for (int i = 0; i < 64; ++i) zs.push_back(s.depth(rng.uniform(-umax, umax), rng.uniform(-vmax, vmax)).v);
  std::nth_element(zs.begin(), zs.begin() + 32, zs.end());
  s.exposure = rng.uniform(0.4, 0.7) * zs[32] * zs[32];
  return s;
}

inline double tone(double x) {
  return 255.0 * std::pow(std::clamp(x, 0.0, 1.0), 1.0 / 2.2);
}

}  // namespace

// ------------------------------------------------------------------------------------------------ parameters
namespace {
constexpr std::pair<SynthKind, const char*> kKindNames[] = {{SynthKind::Endo, "endo"},
                                                            {SynthKind::Wall, "wall"},
                                                            {SynthKind::Tube, "tube"},
                                                            {SynthKind::Things, "things"},
                                                            {SynthKind::Laparoscopy, "laparoscopy"}};
}  // namespace

std::string synthKindName(SynthKind kind) {
  for (const auto& [k, n] : kKindNames) {
    if (k == kind) return n;
  }
  throw Error("synth: unknown kind");
}

SynthKind parseSynthKind(const std::string& name) {
  for (const auto& [k, n] : kKindNames) {
    if (name == n) return k;
  }
  throw Error(
      fmt::format("synth: unknown kind '{}' (expected laparoscopy, things, endo, wall or tube)", name));
}

void SynthParams::validate() const {
  auto bad = [](const std::string& m) { throw Error("synth: " + m); };
  synthKindName(kind);
  if (width < 32 || height < 32 || width > 8192 || height > 8192)
    bad(fmt::format("size {}x{} out of range", width, height));
  if (focal_px < 0 || !std::isfinite(focal_px)) bad("focal length must be >= 0 (0 = default)");
  if (!(baseline_mm > 0) || !std::isfinite(baseline_mm)) bad("baseline must be positive");
  if (!(depth_min_mm > 0) || !(depth_max_mm > depth_min_mm * 1.5) || !std::isfinite(depth_max_mm)) {
    bad("depth range must satisfy 0 < depth_min and depth_max > 1.5 * depth_min");
  }
  if (!(tube_probability >= 0 && tube_probability <= 1)) bad("tube probability must be in [0, 1]");
  if (!(specular_min >= 0 && specular_max >= specular_min))
    bad("specular range must satisfy 0 <= min <= max");
  if (!(shininess_min >= 1 && shininess_max >= shininess_min))
    bad("shininess range must satisfy 1 <= min <= max");
  if (!(bump_strength >= 0 && bump_strength <= 2)) bad("bump strength must be in [0, 2]");
  if (!(noise_sigma >= 0 && noise_sigma <= 50)) bad("noise sigma must be in [0, 50] grey levels");
  if (!(highlight_threshold > 0)) bad("highlight threshold must be positive");
  if (supersample < 1 || supersample > 8) bad("supersample must be in [1, 8]");
  if (!(gt_density > 0 && gt_density <= 1)) bad("GT density must be in (0, 1]");
  if (!(things_disparity_max >= 0.02 && things_disparity_max <= 0.5))
    bad("things disparity maximum must be in [0.02, 0.5] of the width");
  if (rig != "mixed" && rig != "scared" && rig != "hamlyn" && rig != "fixed")
    bad(fmt::format("rig '{}': expected mixed, scared, hamlyn or fixed", rig));
  if (instruments_max < 0 || instruments_max > 4) bad("instruments must be in [0, 4]");
}

bool SynthParams::perPairRig() const {
  return kind == SynthKind::Laparoscopy && rig != "fixed";
}

Camera SynthParams::camera() const {
  Camera c;
  c.fx = c.fy = focal_px > 0 ? focal_px : kScaredFocal * width / 1280.0;
  c.cx = cx >= 0 ? cx : 0.5 * (width - 1);
  c.cy = cy >= 0 ? cy : 0.5 * (height - 1);
  c.baseline_mm = baseline_mm;
  c.width = width;
  c.height = height;
  return c;
}

std::string synthStem(std::size_t index) {
  return fmt::format("{:06d}", index);
}

// ------------------------------------------------------------------------------------------------ rendering
namespace {

// The smooth-surface kinds (endo, wall, tube).
SynthPair renderSurfacePair(const SynthParams& p, Rng& rng) {
  const Scene scene = randomScene(p, rng);
  const Camera cam = p.camera();
  const int W = p.width, H = p.height, s = p.supersample;
  const double fB = cam.fx * cam.baseline_mm;
  const cv::Vec3d light(0.5 * cam.baseline_mm, 0, 0), eye_l(0, 0, 0), eye_r(cam.baseline_mm, 0, 0);

  // Linear radiance accumulators at output resolution: diffuse and specular, per view.
  cv::Mat acc_d[2] = {cv::Mat::zeros(H, W, CV_64FC3), cv::Mat::zeros(H, W, CV_64FC3)};
  cv::Mat acc_s[2] = {cv::Mat::zeros(H, W, CV_64FC3), cv::Mat::zeros(H, W, CV_64FC3)};

  // Rendering grid: s x s samples per output pixel; sub-pixel rows are epipolar lines too.
  const double fs_ = cam.fx * s, cxs = s * (cam.cx + 0.5) - 0.5, cys = s * (cam.cy + 0.5) - 0.5;
  const int Ws = W * s;
  const double dmax = fs_ * cam.baseline_mm / p.depth_min_mm;
  const int pad_l = 2;
  const int n = Ws + pad_l + static_cast<int>(std::ceil(dmax)) + 4;  // samples x = i - pad_l
  std::vector<double> d(n), m(n);
  std::vector<cv::Vec3d> nrm(n);
  std::vector<int> seg(Ws);
  std::vector<double> segt(Ws);
  const double inv_ss = 1.0 / (s * s);
  for (int ys = 0; ys < H * s; ++ys) {
    const double v = (ys - cys) / fs_;
    for (int i = 0; i < n; ++i) {
      const double x = i - pad_l, u = (x - cxs) / fs_;
      const VG g = scene.depth(u, v);
      d[i] = fs_ * cam.baseline_mm / g.v;
      m[i] = x - d[i];
      nrm[i] = surfaceNormal(u, v, g);
    }
    // Right view: the visible point of right column xr is the last (largest x) crossing of m(x) = xr on the
    // piecewise-linear profile.
    std::fill(seg.begin(), seg.end(), -1);
    int left_to_assign = Ws;
    for (int i = n - 2; i >= 0 && left_to_assign > 0; --i) {
      const double m0 = m[i], m1 = m[i + 1];
      const int lo = std::max(0, static_cast<int>(std::ceil(std::min(m0, m1))));
      const int hi = std::min(Ws - 1, static_cast<int>(std::floor(std::max(m0, m1))));
      for (int xr = lo; xr <= hi; ++xr) {
        if (seg[xr] >= 0) continue;
        seg[xr] = i;
        segt[xr] = m1 != m0 ? std::clamp((xr - m0) / (m1 - m0), 0.0, 1.0) : 0.0;
        --left_to_assign;
      }
    }
    const int y = ys / s;
    auto* dl = acc_d[0].ptr<cv::Vec3d>(y);
    auto* sl = acc_s[0].ptr<cv::Vec3d>(y);
    auto* dr = acc_d[1].ptr<cv::Vec3d>(y);
    auto* sr = acc_s[1].ptr<cv::Vec3d>(y);
    cv::Vec3d cd, cs;
    for (int xs = 0; xs < Ws; ++xs) {
      // Left view: exactly on sample i = xs + pad_l.
      {
        const int i = xs + pad_l;
        const double Z = fs_ * cam.baseline_mm / d[i], u = (xs - cxs) / fs_;
        scene.shade(cv::Vec3d(Z * u, Z * v, Z), nrm[i], eye_l, light, cd, cs);
        dl[xs / s] += cd * inv_ss;
        sl[xs / s] += cs * inv_ss;
      }
      // Right view.
      {
        const int i = seg[xs];
        const double t = segt[xs];
        const double di = d[i] + t * (d[i + 1] - d[i]);
        const double xl = (i - pad_l) + t, Z = fs_ * cam.baseline_mm / di, u = (xl - cxs) / fs_;
        cv::Vec3d nn = nrm[i] * (1 - t) + nrm[i + 1] * t;
        nn /= cv::norm(nn);
        scene.shade(cv::Vec3d(Z * u, Z * v, Z), nn, eye_r, light, cd, cs);
        dr[xs / s] += cd * inv_ss;
        sr[xs / s] += cs * inv_ss;
      }
    }
  }

  SynthPair out;
  out.scene = scene.tube ? "tube" : "wall";
  out.camera = cam;
  // Tone mapping, highlight masks, sensor noise.
  cv::Mat* imgs[2] = {&out.left, &out.right};
  cv::Mat* cleans[2] = {&out.left_clean, &out.right_clean};
  cv::Mat* masks[2] = {&out.highlight_left, &out.highlight_right};
  for (int view = 0; view < 2; ++view) {
    cv::Mat noise(H, W, CV_32FC3, cv::Scalar::all(0));
    if (p.noise_sigma > 0) {
      cv::RNG cvrng(synth_detail::splitmix64(rng.next() + static_cast<std::uint64_t>(view)));
      cvrng.fill(noise, cv::RNG::NORMAL, 0.0, p.noise_sigma);
    }
    *imgs[view] = cv::Mat(H, W, CV_8UC3);
    *cleans[view] = cv::Mat(H, W, CV_8UC3);
    *masks[view] = cv::Mat(H, W, CV_8UC1);
    for (int y = 0; y < H; ++y) {
      const auto* ad = acc_d[view].ptr<cv::Vec3d>(y);
      const auto* as = acc_s[view].ptr<cv::Vec3d>(y);
      const auto* nz = noise.ptr<cv::Vec3f>(y);
      auto* oi = imgs[view]->ptr<cv::Vec3b>(y);
      auto* oc = cleans[view]->ptr<cv::Vec3b>(y);
      auto* om = masks[view]->ptr<std::uint8_t>(y);
      for (int x = 0; x < W; ++x) {
        double added = 0;
        for (int ch = 0; ch < 3; ++ch) {
          const double c0 = tone(ad[x][ch]), c1 = tone(ad[x][ch] + as[x][ch]);
          added = std::max(added, c1 - c0);
          oc[x][ch] = cv::saturate_cast<std::uint8_t>(c0 + nz[x][ch]);
          oi[x][ch] = cv::saturate_cast<std::uint8_t>(c1 + nz[x][ch]);
        }
        om[x] = added >= p.highlight_threshold ? 255 : 0;
      }
    }
  }

  // Ground truth at output pixel centres, and occlusion from the exact profile of each output row.
  out.depth_mm = cv::Mat(H, W, CV_32F);
  out.disparity_px = cv::Mat(H, W, CV_32F);
  out.occlusion = cv::Mat(H, W, CV_8U);
  const int q = 2;  // profile samples per pixel for the occlusion test
  const double dmax1 = fB / p.depth_min_mm;
  const int nq = (W + 3 + static_cast<int>(std::ceil(dmax1))) * q;
  std::vector<double> mq(nq), suffix_min(nq);
  for (int y = 0; y < H; ++y) {
    const double v = (y - cam.cy) / cam.fy;
    for (int j = 0; j < nq; ++j) {
      const double x = static_cast<double>(j) / q;
      mq[j] = x - fB / scene.depth((x - cam.cx) / cam.fx, v).v;
    }
    suffix_min[nq - 1] = std::numeric_limits<double>::infinity();
    for (int j = nq - 2; j >= 0; --j) suffix_min[j] = std::min(suffix_min[j + 1], mq[j + 1]);
    auto* pd = out.depth_mm.ptr<float>(y);
    auto* pdisp = out.disparity_px.ptr<float>(y);
    auto* po = out.occlusion.ptr<std::uint8_t>(y);
    for (int x = 0; x < W; ++x) {
      const double Z = scene.depth((x - cam.cx) / cam.fx, v).v;
      pd[x] = static_cast<float>(Z);
      pdisp[x] = static_cast<float>(fB / Z);
      const int j = x * q;
      const bool hidden = suffix_min[j] < mq[j] - 1e-9;
      const bool outside = mq[j] < -0.5;
      po[x] = (hidden || outside) ? 255 : 0;
    }
  }
  out.valid = cv::Mat(H, W, CV_8U, cv::Scalar(255));
  return out;
}

}  // namespace

SynthPair renderSynthPair(const SynthParams& p, std::uint64_t seed, std::size_t index) {
  p.validate();
  Rng rng(synth_detail::splitmix64(seed * 0x100000001B3ULL + index * 0x9E3779B97F4A7C15ULL + 0x5EED));
  SynthPair out = (p.kind == SynthKind::Things || p.kind == SynthKind::Laparoscopy)
                      ? synth_detail::renderRaycastPair(p, rng)
                      : renderSurfacePair(p, rng);
  const int W = p.width, H = p.height;
  // Sparse GT: drop smooth blobs until `gt_density` of the pixels remain.
  if (p.gt_density < 1.0) {
    cv::Mat coarse(std::max(2, H / 16), std::max(2, W / 16), CV_32F);
    for (int y = 0; y < coarse.rows; ++y) {
      for (int x = 0; x < coarse.cols; ++x) coarse.at<float>(y, x) = static_cast<float>(rng.uniform());
    }
    cv::Mat field;
    cv::resize(coarse, field, cv::Size(W, H), 0, 0, cv::INTER_CUBIC);
    std::vector<float> vals(field.begin<float>(), field.end<float>());
    const auto k =
        static_cast<std::size_t>(std::clamp((1.0 - p.gt_density) * vals.size(), 0.0, vals.size() - 1.0));
    std::nth_element(vals.begin(), vals.begin() + static_cast<std::ptrdiff_t>(k), vals.end());
    const float thr = vals[k];
    for (int y = 0; y < H; ++y) {
      for (int x = 0; x < W; ++x) {
        if (field.at<float>(y, x) < thr) {
          out.valid.at<std::uint8_t>(y, x) = 0;
          out.depth_mm.at<float>(y, x) = 0;
          out.disparity_px.at<float>(y, x) = 0;
        }
      }
    }
  }
  return out;
}

// ------------------------------------------------------------------------------------------------ dataset
namespace {

// The calibration of an ideal rectified rig with camera c.
RectifiedCalib idealCalib(const Camera& c) {
  RectifiedCalib calib;
  calib.camera = c;
  calib.R1 = cv::Mat::eye(3, 3, CV_64F);
  calib.R2 = cv::Mat::eye(3, 3, CV_64F);
  calib.P1 = (cv::Mat_<double>(3, 4) << c.fx, 0, c.cx, 0, 0, c.fy, c.cy, 0, 0, 0, 1, 0);
  calib.P2 = (cv::Mat_<double>(3, 4) << c.fx, 0, c.cx, -c.fx * c.baseline_mm, 0, c.fy, c.cy, 0, 0, 0, 1, 0);
  calib.Q =
      (cv::Mat_<double>(4, 4) << 1, 0, 0, -c.cx, 0, 1, 0, -c.cy, 0, 0, 0, c.fx, 0, 0, 1.0 / c.baseline_mm, 0);
  calib.note =
      "endodepth synth: ideal rectified rig (no distortion), depth_mm = fx * baseline_mm / disparity_px";
  return calib;
}

}  // namespace

void writeSynthDataset(const fs::path& out, const SynthParams& params, std::size_t count, std::uint64_t seed,
                       int threads, const std::function<void(std::size_t, std::size_t)>& progress) {
  params.validate();
  if (count == 0) throw Error("synth: --count must be at least 1");
  static const char* kDirs[] = {"left",        "right",          "left_clean",
                                "right_clean", "highlight_left", "highlight_right",
                                "occlusion",   "depth",          "disparity"};
  for (const char* dname : kDirs) makeDirs(out / dname);
  const bool raycast = params.kind == SynthKind::Things || params.kind == SynthKind::Laparoscopy;
  if (raycast) makeDirs(out / "disparity_right");
  if (params.perPairRig()) makeDirs(out / "calib");
  const Camera c = params.camera();
  writeCalibJson(out / "calib.json", idealCalib(c));

  const int nthreads =
      std::max(1, threads > 0 ? threads : static_cast<int>(std::thread::hardware_concurrency()));
  std::atomic<std::size_t> next{0}, done{0};
  std::atomic<bool> failed{false};
  std::exception_ptr error;
  std::mutex error_mutex;
  std::vector<std::string> scenes(count);
  std::vector<int> instruments(count, 0);
  auto worker = [&] {
    while (!failed) {
      const std::size_t i = next.fetch_add(1);
      if (i >= count) break;
      try {
        const SynthPair pr = renderSynthPair(params, seed, i);
        const std::string stem = synthStem(i);
        writeImage8(out / "left" / (stem + ".png"), pr.left);
        writeImage8(out / "right" / (stem + ".png"), pr.right);
        writeImage8(out / "left_clean" / (stem + ".png"), pr.left_clean);
        writeImage8(out / "right_clean" / (stem + ".png"), pr.right_clean);
        writeImage8(out / "highlight_left" / (stem + ".png"), pr.highlight_left);
        writeImage8(out / "highlight_right" / (stem + ".png"), pr.highlight_right);
        writeImage8(out / "occlusion" / (stem + ".png"), pr.occlusion);
        writeExr(out / "depth" / (stem + ".exr"), pr.depth_mm);
        writePfm(out / "disparity" / (stem + ".pfm"), pr.disparity_px);
        if (!pr.disparity_right_px.empty())
          writePfm(out / "disparity_right" / (stem + ".pfm"), pr.disparity_right_px);
        if (params.perPairRig()) writeCalibJson(out / "calib" / (stem + ".json"), idealCalib(pr.camera));
        scenes[i] = pr.scene;
        instruments[i] = pr.instruments;
        ++done;
      } catch (...) {
        std::lock_guard<std::mutex> lock(error_mutex);
        if (!error) error = std::current_exception();
        failed = true;
      }
    }
  };
  std::vector<std::thread> pool;
  for (int t = 0; t < nthreads; ++t) pool.emplace_back(worker);
  if (progress) {
    std::size_t reported = 0;
    while (done < count && !failed) {
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
      if (done != reported) {
        reported = done;
        progress(reported, count);
      }
    }
  }
  for (auto& t : pool) t.join();
  if (error) std::rethrow_exception(error);
  if (progress) progress(count, count);

  nlohmann::json j;
  j["generator"] = "endodepth synth";
  j["kind"] = synthKindName(params.kind);
  j["count"] = count;
  j["seed"] = seed;
  j["width"] = params.width;
  j["height"] = params.height;
  j["fx"] = c.fx;
  j["fy"] = c.fy;
  j["cx"] = c.cx;
  j["cy"] = c.cy;
  j["baseline_mm"] = c.baseline_mm;
  j["depth_min_mm"] = params.depth_min_mm;
  j["depth_max_mm"] = params.depth_max_mm;
  j["tube_probability"] = params.tube_probability;
  j["specular"] = {params.specular_min, params.specular_max};
  j["shininess"] = {params.shininess_min, params.shininess_max};
  j["bump_strength"] = params.bump_strength;
  j["noise_sigma"] = params.noise_sigma;
  j["highlight_threshold"] = params.highlight_threshold;
  j["supersample"] = params.supersample;
  j["gt_density"] = params.gt_density;
  j["ideal"] = params.ideal;
  j["things_disparity_max"] = params.things_disparity_max;
  j["rig"] = params.rig;
  j["per_pair_rig"] = params.perPairRig();
  j["instruments_max"] = params.instruments_max;
  j["scenes"] = scenes;
  if (params.kind == SynthKind::Laparoscopy) j["instruments"] = instruments;
  writeFileAtomic(out / "synth.json", j.dump(2) + "\n");
}

}  // namespace endodepth::data
