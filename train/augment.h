// STTR's training transform of one sample: a random crop, photometric and right-only geometric jitter, and the
// official occlusion rule.
#pragma once

#include "data/datasets.h"
#include "train/sampler.h"

namespace endodepth::train {

// The STTR training transform applied to one sample (exposed for tests): a random crop of at most
// crop_h x crop_w (the intrinsics' principal point moves with it), then, when `augment`, the photometric and
// right-only geometric jitter, then the official occlusion rule (disparity outside [0, width] dropped, left
// pixels with x - d < 0 marked occluded, occluded pixels lose their GT disparity and depth). Returns false
// (and leaves `out` unspecified) when the result has no valid GT pixel.
bool augmentTrainSample(const data::Sample& in, int crop_h, int crop_w, bool augment, TrainRng& rng,
                        data::Sample& out);

}  // namespace endodepth::train
