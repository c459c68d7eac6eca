// The synthetic stereo generator (`endodepth synth`), five kinds of scene (SynthKind):
//  * `laparoscopy` (data/synth_raycast.cpp): several overlapping organ sheets and blobs, 0-2 instruments, wet
//    highlights, haze, vignetting, motion blur, noise and compression; a SCARED- or Hamlyn-like rig per pair.
//  * `things` (data/synth_raycast.cpp): 10-30 random solids with procedural textures in front of a textured
//    backdrop, disparities up to a third of the width, per-view gain, gamma, blur and noise.
//  Both are ray cast per pixel against analytic primitives (exact z-buffer, both views, occlusion by casting
//  the right camera's ray to the left view's 3-D point).
//  * `endo`, `wall`, `tube`: the smooth-surface generator below (`endo` mixes walls and tubes).
//
// For `endo`, `wall` and `tube`, each pair is a random smooth tissue surface seen by a rectified stereo rig (left
// camera at the origin, right camera at (baseline, 0, 0), both with the same K). The surface is a depth field Z =
// g(u, v) over the left camera's normalised image coordinates (u, v) = ((x - cx)/fx, (y - cy)/fy): a tilted, curved
// wall or a tubular lumen (Z = R / rho, capped far away), plus Gaussian bumps, curved folds (ridges; ring folds in
// tubes) and smooth undulations, softly clamped to [depth_min, depth_max]. Albedo is a function of the 3-D
// surface point (3-D value noise: tissue colour variation, a vessel network from the zero set of a noise
// field, fainter capillaries), so both views see the same texture. One point light at the rig centre gives
// Lambertian shading with 1/r^2 falloff and a Blinn-Phong specular term with bump-mapped normals (small wet
// highlights). Each view is rendered with and without the specular term (clean/highlight pairs for
// specularity removal); the highlight mask marks pixels where the specular term adds at least
// `highlight_threshold` grey levels.
//
// Exactness: along each (sub-pixel) row the right view is found by exact inverse warping of the
// piecewise-linear disparity profile sampled at every rendering column (the visible point is the last
// crossing of x - d(x) = x_r), so the ground truth depth = g(u, v) and disparity = fx * baseline / depth
// agree with the images to ~1e-4 px. Occlusion (left pixels hidden from, or outside of, the right view) is
// computed exactly from the same profile.
#pragma once

#include <cstdint>
#include <functional>
#include <opencv2/core.hpp>
#include <string>

#include "data/calib.h"
#include "data/fs.h"

namespace endodepth::data {

enum class SynthKind { Endo, Wall, Tube, Things, Laparoscopy };
std::string synthKindName(SynthKind kind);
SynthKind parseSynthKind(const std::string& name);  // throws endodepth::Error on an unknown name

struct SynthParams {
  SynthKind kind = SynthKind::Laparoscopy;
  int width = 320, height = 256;  // output size
  // Rig. 0 = SCARED-like defaults scaled to the output size: f = 1035.03 * width / 1280 (square pixels),
  // cx = (width - 1) / 2, cy = (height - 1) / 2, baseline 4.1435 mm.
  double focal_px = 0, cx = -1, cy = -1;
  double baseline_mm = 4.143459;
  double depth_min_mm = 30, depth_max_mm = 200;  // the surface is softly clamped to this range
  // Scene mix: probability of a tubular lumen (else an open wall); folds and bumps appear in both.
  double tube_probability = 0.35;
  // Photometry.
  double specular_min = 0.4, specular_max = 1.2;   // specular strength range (per pair)
  double shininess_min = 20, shininess_max = 120;  // Blinn-Phong exponent range (per pair)
  double bump_strength = 0.15;     // normal perturbation by fine noise (wet, granular highlights)
  double noise_sigma = 2.0;        // Gaussian sensor noise, grey levels (same in clean and highlight images)
  double highlight_threshold = 8;  // grey levels the specular term must add for the highlight mask
  int supersample = 2;             // rendering samples per pixel along each axis (box filter)
  // Ground truth.
  double gt_density = 1.0;  // fraction of pixels with GT; < 1 drops smooth blobs (SCARED-like holes)
  // `things` and `laparoscopy`: no sensor noise, no per-view photometric differences, no blur, haze,
  // vignetting or compression (the images are then exact functions of the geometry: for tests).
  bool ideal = false;
  // `things`: largest disparity as a share of the width (the nearest object of a pair is drawn up to it).
  double things_disparity_max = 1.0 / 3.0;
  // `laparoscopy`: the rig of each pair: "mixed" (SCARED-like or Hamlyn-like, drawn per pair), "scared",
  // "hamlyn", or "fixed" (focal_px / cx / cy / baseline_mm as for the other kinds); and the most instruments.
  std::string rig = "mixed";
  int instruments_max = 2;

  void validate() const;    // throws endodepth::Error on a bad value
  bool perPairRig() const;  // laparoscopy with a drawn rig: each pair has its own camera (calib/STEM.json)
  Camera camera() const;    // the nominal rectified rig at the output size (doffs = 0); calib.json
};

struct SynthPair {
  std::string scene;                        // "wall", "tube", "things" or "laparoscopy"
  Camera camera;                            // this pair's rig (laparoscopy: drawn per pair)
  cv::Mat left, right;                      // CV_8UC3 RGB with specular highlights and noise
  cv::Mat left_clean, right_clean;          // same, without the specular term
  cv::Mat highlight_left, highlight_right;  // CV_8UC1, 255 = highlight
  cv::Mat depth_mm, disparity_px;           // CV_32FC1 left view; 0 where GT was dropped (gt_density < 1)
  cv::Mat valid;                            // CV_8UC1, 255 = GT present
  cv::Mat occlusion;                        // CV_8UC1, 255 = left pixel not visible in the right view
  cv::Mat disparity_right_px;  // CV_32FC1 right view's disparity (things, laparoscopy; else empty)
  cv::Mat instrument;          // CV_8UC1 left view, 255 = instrument (laparoscopy; else empty)
  int instruments = 0;         // instruments in the scene (laparoscopy)
};

// Renders pair `index` of the dataset with seed `seed`; depends on nothing else (thread-safe, deterministic).
SynthPair renderSynthPair(const SynthParams& params, std::uint64_t seed, std::size_t index);

// Writes `count` pairs into `out` (layout in docs/data.md): left/ right/ left_clean/ right_clean/ (PNG),
// highlight_left/ highlight_right/ occlusion/ (PNG masks), depth/ (EXR, mm), disparity/ (PFM, px), calib.json
// and synth.json (kind, parameters and seed); with a per-pair rig also calib/STEM.json, and for the ray-cast
// kinds disparity_right/ (PFM). Pairs are rendered on `threads` threads (0 = hardware concurrency);
// the output does not depend on the thread count. `progress(done, count)` is called from the calling thread.
void writeSynthDataset(const fs::path& out, const SynthParams& params, std::size_t count, std::uint64_t seed,
                       int threads = 0, const std::function<void(std::size_t, std::size_t)>& progress = {});

// File stem of pair `index` ("000042").
std::string synthStem(std::size_t index);

}  // namespace endodepth::data
