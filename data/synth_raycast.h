// The ray-cast kinds of the synthetic generator (`things`, `laparoscopy`; data/synth.h): scenes of analytic
// primitives, one ray per pixel (more at depth edges) per view, exact z-buffer in both views.
#pragma once

#include "data/synth.h"
#include "data/synth_noise.h"

namespace endodepth::data::synth_detail {

// Renders one pair of kind `p.kind` (Things or Laparoscopy) from the pair's own generator.
SynthPair renderRaycastPair(const SynthParams& p, Rng& rng);

}  // namespace endodepth::data::synth_detail
