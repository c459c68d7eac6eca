// STTR's relative-position multi-head attention (module/attention.py MultiheadAttentionRelative of the
// official code, branch sttr-light) and its sine relative position encoding (module/pos_encoder.py), with
// backward. Kernels: kernels/attention.cl; every product goes through gemm (runtime/gemm.h).
//
// Layout: a sequence is an epipolar row; query and key_value are [B, W, C] (B sequences of W tokens, C
// channels, row-major), where the official code has [W, B, C]. Per head (C = E * D, scale s = D^-1/2):
//   q, k, v = query Wq^T + bq, key_value Wk^T + bk, key_value Wv^T + bv       (in_proj_weight rows 0|C|2C)
//   q_r, k_r = pos Wq^T + bq, pos Wk^T + bk   for the 2W - 1 encodings (projected once, with biases)
//   logits[b,e,i,j] = s (q_i.k_j + q_i.k_r[i-j] + k_j.q_r[i-j]) (+ -inf where causal and j > i)
//   attn = softmax_j(logits), out = (attn v) Wo^T + bo,  raw[b,i,j] = sum_e logits[b,e,i,j]
// where k_r[i-j] is the encoding of offset i - j (PositionEncodingSine1DRelative row W - 1 - i + j), or of
// offset j - i with flip_pos (the official torch.flip(pos, [0]) for right-as-query). This "gather trick"
// equals the official projection of the W x W gathered encodings exactly (tests/reference/gen_attention.py
// implements the official form). Scaling s (q and q_r in the official code) multiplies the summed dot
// products.
#pragma once

#include "runtime/tensor.h"

namespace endodepth {

// PositionEncodingSine1DRelative(num_feats, temperature, normalize=False) for a feature width W: [2W - 1, F],
// row p is the offset W - 1 - p; feature k = sin (k even) / cos (k odd) of offset / temperature^(2 floor(k/2)
// / F). No gradient (a constant, as the official torch.no_grad forward).
Tensor relativePositionEncoding(int W, int num_feats = 128, float temperature = 10000.0f);

// The parameters of one nn.MultiheadAttention (official state_dict names): in_proj_weight [3C, C],
// in_proj_bias [3C], out_proj.weight [C, C], out_proj.bias [C].
struct RelAttentionWeights {
  Tensor in_proj_weight;
  Tensor in_proj_bias;
  Tensor out_proj_weight;
  Tensor out_proj_bias;
};

struct RelAttentionOptions {
  int num_heads = 4;
  bool flip_pos = false;  // right-as-query in the cross layers: the flipped encoding (offset j - i)
  bool causal = false;    // the last layer's mask: -inf where key index j > query index i
  bool want_raw = false;  // also return the raw pre-softmax logits summed over heads
};

struct RelAttentionResult {
  Tensor out;  // [B, W, C]
  Tensor raw;  // [B, W, W] (with -inf where masked) when want_raw, else undefined
};

// Self-attention when query and key_value are the same tensor (one [3C] projection, as the official
// torch.equal(query, key) branch), cross-attention otherwise. pos [2W - 1, C] or undefined (no relative
// terms; never differentiated). Differentiable in query, key_value and all four weights.
RelAttentionResult multiheadAttentionRelative(const Tensor& query, const Tensor& key_value, const Tensor& pos,
                                              const RelAttentionWeights& weights,
                                              const RelAttentionOptions& options);

// What the backward pass of multiheadAttentionRelative works from: it recomputes the probabilities softmax(logits)
// from the kept q|k|v and encodings (the default: the tape then holds no [B, 4, W, W] tensor, 0.40 GB of a 256x512
// training step), or keeps them from the forward (about 10% less time per training step on PoCL). Both give the
// same bits. Until setAttentionRecompute is called, ENDODEPTH_ATTN_RECOMPUTE=0 selects keeping.
void setAttentionRecompute(bool on);
bool attentionRecompute();

}  // namespace endodepth
