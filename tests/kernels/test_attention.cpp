// Relative-position multi-head attention (STTR's MultiheadAttentionRelative with the gather trick) and the
// sine relative position encoding. The double-precision host reference below and the PyTorch script
// (tests/reference/gen_attention.py) both use the official W x W formulation (gather the encodings per (i,
// j), then project), so agreement proves the gather trick identical. Tolerances: forward 2e-5 relative + 2e-5
// absolute against double; gradients 1e-3 relative (gradcheck.h); PyTorch (double references): outputs and
// raw logits 2e-5 relative + 2e-5 absolute, gradients 1e-4 relative + 2e-5 absolute; the sine encoding 1e-5
// absolute against PyTorch's float32 values.
#include <gtest/gtest.h>

#include <fmt/format.h>

#include <chrono>
#include <cmath>
#include <limits>
#include <string>
#include <tuple>
#include <utility>

#include "runtime/autograd.h"
#include "runtime/context.h"
#include "runtime/ops.h"
#include "runtime/ops_attention.h"
#include "tests/kernels/attn_fixture.h"
#include "tests/support/compare.h"
#include "tests/support/gradcheck.h"
#include "tests/support/scoped_env.h"

namespace endodepth {
namespace {

using attn_test::closeReport;
using attn_test::fixture;
using attn_test::fixtureTensor;
using testing::GradInput;
using testing::randomValues;

using Vec = std::vector<double>;

struct Dims {
  int B, W, C, E;
};

// The official formulation in double: q, k, v projections; for every (i, j) the encoding of offset i - j (row
// W - 1 - i + j, or of the flipped table: row W - 1 + i - j) projected with the q/k weights and biases;
// logits s (q.k + q.k_r + k.q_r); mask; softmax; values; output projection. Returns out [B, W, C] or raw [B,
// W, W].
Vec refAttention(const Vec& q, const Vec& kv, const Vec& pos, const Vec& Win, const Vec& bin, const Vec& Wo,
                 const Vec& bo, Dims d, bool has_pos, bool flip, bool causal, bool want_raw) {
  const int B = d.B, W = d.W, C = d.C, E = d.E, D = C / E;
  const double s = 1.0 / std::sqrt(static_cast<double>(D));
  auto proj = [&](const Vec& x, int r, int row) {  // (x[r] . Win[row]) + bin[row]
    double acc = bin[row];
    for (int k = 0; k < C; ++k) acc += x[r * C + k] * Win[row * C + k];
    return acc;
  };
  Vec Q(B * W * C), K(B * W * C), V(B * W * C);
  for (int r = 0; r < B * W; ++r)
    for (int c = 0; c < C; ++c) {
      Q[r * C + c] = proj(q, r, c);
      K[r * C + c] = proj(kv, r, C + c);
      V[r * C + c] = proj(kv, r, 2 * C + c);
    }
  Vec QR(W * W * C, 0.0), KR(W * W * C, 0.0);  // per (i, j), like the official W x W projection
  if (has_pos) {
    for (int i = 0; i < W; ++i)
      for (int j = 0; j < W; ++j) {
        const int p = flip ? W - 1 + i - j : W - 1 - i + j;
        for (int c = 0; c < C; ++c) {
          QR[(i * W + j) * C + c] = proj(pos, p, c);
          KR[(i * W + j) * C + c] = proj(pos, p, C + c);
        }
      }
  }
  Vec out(B * W * C, 0.0), raw(B * W * W, 0.0), O(B * W * C, 0.0);
  for (int b = 0; b < B; ++b)
    for (int e = 0; e < E; ++e)
      for (int i = 0; i < W; ++i) {
        Vec l(W);
        double m = -INFINITY;
        for (int j = 0; j < W; ++j) {
          double t = 0;
          for (int c = e * D; c < (e + 1) * D; ++c) {
            const double qi = Q[(b * W + i) * C + c], kj = K[(b * W + j) * C + c];
            t += qi * kj;
            if (has_pos) t += qi * KR[(i * W + j) * C + c] + kj * QR[(i * W + j) * C + c];
          }
          l[j] = (causal && j > i) ? -INFINITY : s * t;
          raw[(b * W + i) * W + j] += l[j];
          m = std::max(m, l[j]);
        }
        double z = 0;
        for (int j = 0; j < W; ++j) z += std::exp(l[j] - m);
        for (int j = 0; j < W; ++j) {
          const double a = std::exp(l[j] - m) / z;
          for (int c = e * D; c < (e + 1) * D; ++c) O[(b * W + i) * C + c] += a * V[(b * W + j) * C + c];
        }
      }
  if (want_raw) return raw;
  for (int r = 0; r < B * W; ++r)
    for (int c = 0; c < C; ++c) {
      double acc = bo[c];
      for (int k = 0; k < C; ++k) acc += O[r * C + k] * Wo[c * C + k];
      out[r * C + c] = acc;
    }
  return out;
}

struct Case {
  const char* name;
  bool self, has_pos, flip, causal, want_raw;
};

// The gradient check of one configuration at dimensions d: inputs in [-1, 1), weights in [-0.6, 0.6), biases in
// [-0.5, 0.5), the encodings in [-1, 1) (not differentiated).
::testing::AssertionResult gradCase(const Case& c, Dims d, const testing::GradCheckOptions& options) {
  const int n = d.B * d.W * d.C, P = 2 * d.W - 1;
  RelAttentionOptions opt;
  opt.num_heads = d.E;
  opt.flip_pos = c.flip;
  opt.causal = c.causal;
  opt.want_raw = c.want_raw;
  auto device = [&](const std::vector<Tensor>& t) {
    const RelAttentionWeights w{t[2], t[3], t[4], t[5]};
    const auto r =
        multiheadAttentionRelative(t[0], c.self ? t[0] : t[1], c.has_pos ? t[6] : Tensor(), w, opt);
    return c.want_raw ? r.raw : r.out;
  };
  auto reference = [&](const std::vector<Vec>& v) {
    return refAttention(v[0], c.self ? v[0] : v[1], v[6], v[2], v[3], v[4], v[5], d, c.has_pos, c.flip,
                        c.causal, c.want_raw);
  };
  return testing::gradCheck(c.name, device, reference,
                            {GradInput{{d.B, d.W, d.C}, randomValues(n, -1, 1, 31)},
                             GradInput{{d.B, d.W, d.C}, randomValues(n, -1, 1, 32), !c.self},
                             GradInput{{3 * d.C, d.C}, randomValues(3 * d.C * d.C, -0.6, 0.6, 33)},
                             GradInput{{3 * d.C}, randomValues(3 * d.C, -0.5, 0.5, 34)},
                             GradInput{{d.C, d.C}, randomValues(d.C * d.C, -0.6, 0.6, 35), !c.want_raw},
                             GradInput{{d.C}, randomValues(d.C, -0.5, 0.5, 36), !c.want_raw},
                             GradInput{{P, d.C}, randomValues(P * d.C, -1, 1, 37), false}},
                            options);
}

class AttentionGrad : public ::testing::TestWithParam<Case> {};

TEST_P(AttentionGrad, ForwardAndGradients) {
  EXPECT_TRUE(
      gradCase(GetParam(), Dims{2, 5, 8, 2}, testing::GradCheckOptions{.fwd_rtol = 2e-5, .fwd_atol = 2e-5}));
}

INSTANTIATE_TEST_SUITE_P(Layers, AttentionGrad,
                         ::testing::Values(Case{"self", true, true, false, false, false},
                                           Case{"cross_flipped", false, true, true, false, false},
                                           Case{"cross_last_masked", false, true, false, true, false},
                                           Case{"cross_raw", false, true, false, false, true},
                                           Case{"self_raw_flipped", true, true, true, false, true},
                                           Case{"self_no_pos", true, false, false, false, false}),
                         [](const ::testing::TestParamInfo<Case>& p) { return std::string(p.param.name); });

// The 16-wide paths. W = 32 (a multiple of 16): attn_logits_softmax (the logits only, then attn_raw_sum +
// attn_softmax, with want_raw) and attn_softmax_bwd_block (with the banded products' reversed and transposed
// gradients); W = 40 (not a multiple of 16): attn_logits_softmax with a partial key block and row block, and the
// general backward kernels, whose softmax backward runs two 16-wide vectors and an 8-entry scalar tail per row
// (the raw logits with the mask cannot be finite-differenced: -inf; the kernels' masked combine is checked
// below). Tolerances (tighter than the
// W = 5 check's): forward 2e-6 relative + 1e-6 absolute against double, gradients the project's 1e-3 relative
// with a 1e-5 (not 1e-4) scale-aware floor.
class AttentionGradWide : public ::testing::TestWithParam<std::tuple<int, Case>> {};

TEST_P(AttentionGradWide, ForwardAndGradients) {
  const auto [W, c] = GetParam();
  EXPECT_TRUE(gradCase(c, Dims{2, W, 16, 2},
                       testing::GradCheckOptions{.atol_scale = 1e-5, .fwd_rtol = 2e-6, .fwd_atol = 1e-6}));
}

std::string wideName(const ::testing::TestParamInfo<std::tuple<int, Case>>& p) {
  return "W" + std::to_string(std::get<0>(p.param)) + "_" + std::get<1>(p.param).name;
}

INSTANTIATE_TEST_SUITE_P(
    Blocked, AttentionGradWide,
    ::testing::Combine(::testing::Values(32),
                       ::testing::Values(Case{"self", true, true, false, false, false},
                                         Case{"cross_flipped", false, true, true, false, false},
                                         Case{"cross_last_masked", false, true, false, true, false},
                                         Case{"cross_raw", false, true, false, false, true},
                                         Case{"self_raw_flipped", true, true, true, false, true},
                                         Case{"self_no_pos", true, false, false, false, false})),
    wideName);
INSTANTIATE_TEST_SUITE_P(
    General, AttentionGradWide,
    ::testing::Combine(::testing::Values(40),
                       ::testing::Values(Case{"self", true, true, false, false, false},
                                         Case{"cross_last_masked", false, true, false, true, false},
                                         Case{"cross_raw", false, true, false, false, true})),
    wideName);

// --- the logits / softmax kernels directly, on crafted inputs ---------------------------------------------------

constexpr const char* kFile = "attention.cl";

std::vector<float> randomFloats(std::size_t n, double lo, double hi, std::uint32_t seed) {
  const Vec v = randomValues(n, lo, hi, seed);
  return {v.begin(), v.end()};
}

// The general path's attn_logits_combine + attn_softmax on logits in [-4, 4) with one row entirely -inf (zeros
// after the softmax) and scattered -inf entries, every has_rel / causal combination: the combined logits within
// 1e-6 relative + 1e-6 absolute, the probabilities within 1e-6 relative + 1e-7 absolute of the double-precision
// softmax of the double-precision sum (W = 16, 40, 48: the 16-wide softmax with and without an 8-entry tail).
TEST(AttentionKernels, CombineSoftmaxMatchesDouble) {
  const float scale = 0.35355339f;
  const float ninf = -std::numeric_limits<float>::infinity();
  for (int W : {16, 40, 48}) {
    const int BE = 3;
    const std::size_t n = static_cast<std::size_t>(BE) * W * W;
    std::vector<float> qk = randomFloats(n, -4, 4, 41), qkr = randomFloats(n, -4, 4, 42),
                       kqr = randomFloats(n, -4, 4, 43);
    for (int j = 0; j < W; ++j) qk[(1 * W + 5) * W + j] = ninf;  // (be 1, i 5): a fully -inf row
    for (std::size_t t = 7; t < n; t += 97) qk[t] = ninf;
    for (const int has_rel : {0, 1}) {
      for (const int causal : {0, 1}) {
        const std::string what = fmt::format("W {} has_rel {} causal {}", W, has_rel, causal);
        Vec ref_logit(n), ref_prob(n);
        for (int be = 0; be < BE; ++be)
          for (int i = 0; i < W; ++i) {
            const std::size_t row = (static_cast<std::size_t>(be) * W + i) * W;
            double m = -INFINITY;
            for (int j = 0; j < W; ++j) {
              double t = qk[row + j];
              if (has_rel) {
                t += static_cast<double>(qkr[row + (W - 1 - j)]) +
                     kqr[(static_cast<std::size_t>(be) * W + j) * W + (W - 1 - i)];
              }
              ref_logit[row + j] = (causal && j > i) ? -INFINITY : scale * t;
              m = std::max(m, ref_logit[row + j]);
            }
            double z = 0;
            for (int j = 0; j < W; ++j) z += m == -INFINITY ? 0.0 : std::exp(ref_logit[row + j] - m);
            for (int j = 0; j < W; ++j)
              ref_prob[row + j] = m == -INFINITY ? 0.0 : std::exp(ref_logit[row + j] - m) / z;
          }
        const Shape sh{static_cast<std::int64_t>(n)};
        const Tensor QKR = Tensor::fromHost(qkr, sh), KQR = Tensor::fromHost(kqr, sh);
        // general path
        const Tensor Lg = Tensor::fromHost(qk, sh);
        launch1d({kFile, "attn_logits_combine"}, n, 64, Lg.buffer(), QKR.buffer(), KQR.buffer(), has_rel, BE,
                 W, scale, causal);
        EXPECT_TRUE(testing::allClose(Lg.toHost(), ref_logit, 1e-6, 1e-6, what + " general logits"));
        launch1d({kFile, "attn_softmax"}, static_cast<std::int64_t>(BE) * W, 64, Lg.buffer(), BE * W, W);
        EXPECT_TRUE(testing::allClose(Lg.toHost(), ref_prob, 1e-6, 1e-7, what + " general probabilities"));
      }
    }
  }
}

// The block kernels against the general path (ENDODEPTH_ATTN_BLOCKS=0) through multiheadAttentionRelative, bit
// for bit: attn_logits_softmax (the three products, the combine and the softmax in one kernel, any W) against the
// products as gemms + attn_logits_combine + attn_softmax, and attn_softmax_bwd_block (W % 16 == 0: the dA product,
// the softmax backward and the banded terms' reversed and transposed gradients in one kernel) against the dA gemms
// + attn_softmax_bwd + attn_reverse_last + attn_transpose_reverse. Compared: the output, the raw logits and the
// gradients of every input and weight, with the gradient from the output, from the raw logits, or from both.
// Every entry of each is formed in the same order by both paths. At W = 16, 32, 48 with head dims 5 (shorter
// than the gemms' k unroll of 4 plus a tail), 32, and 32 over three heads; W = 24 and 37 (a partial key block
// and a partial row block, 37 also an odd last row pair; the general backward); self and cross attention, with
// and without the encodings, flipped and masked.
TEST(AttentionKernels, BlockKernelsMatchTheGeneralPathBitForBit) {
  struct Size {
    int W, C, E;
  };
  enum class From { kOut, kRaw, kBoth };
  for (const Size z : {Size{16, 10, 2}, Size{48, 64, 2}, Size{32, 96, 3}, Size{24, 10, 2}, Size{37, 64, 2}}) {
    const int B = 3, C = z.C, P = 2 * z.W - 1;
    const auto input = [&](std::int64_t n, std::uint32_t seed, double range) {
      return randomFloats(static_cast<std::size_t>(n), -range, range, seed);
    };
    const std::vector<std::vector<float>> values{input(B * z.W * C, 61, 1), input(B * z.W * C, 62, 1),
                                                 input(3 * C * C, 63, 0.6), input(3 * C, 64, 0.5),
                                                 input(C * C, 65, 0.6),     input(C, 66, 0.5)};
    const std::vector<Shape> shapes{{B, z.W, C}, {B, z.W, C}, {3 * C, C}, {3 * C}, {C, C}, {C}};
    const Tensor pos = Tensor::fromHost(input(P * C, 67, 1), {P, C});
    const Tensor g_out = Tensor::fromHost(input(B * z.W * C, 68, 1), {B, z.W, C});
    const Tensor g_raw = Tensor::fromHost(input(B * z.W * z.W, 69, 1), {B, z.W, z.W});
    for (const Case& c : {Case{"self", true, true, false, false, false},
                          Case{"cross_flipped_raw", false, true, true, false, true},
                          Case{"cross_masked", false, true, false, true, false},
                          Case{"self_masked_raw_flipped", true, true, true, true, true},
                          Case{"self_no_pos", true, false, false, false, false},
                          Case{"cross_no_pos_masked_raw", false, false, false, true, true}}) {
      RelAttentionOptions opt;
      opt.num_heads = z.E;
      opt.flip_pos = c.flip;
      opt.causal = c.causal;
      opt.want_raw = c.want_raw;
      // the output, the raw logits (with want_raw) and the gradients of q, kv (cross), Win, bin, Wo, bo (none for
      // Wo, bo when only the raw logits have one)
      const auto run = [&](const char* blocks, From from) {
        const testing::ScopedEnv env("ENDODEPTH_ATTN_BLOCKS", blocks);
        std::vector<Tensor> t;
        for (std::size_t i = 0; i < values.size(); ++i)
          t.push_back(Tensor::fromHost(values[i], shapes[i], true));
        const RelAttentionWeights w{t[2], t[3], t[4], t[5]};
        const RelAttentionResult r =
            multiheadAttentionRelative(t[0], c.self ? t[0] : t[1], c.has_pos ? pos : Tensor(), w, opt);
        std::vector<std::vector<float>> got{r.out.toHost()};
        if (c.want_raw) got.push_back(r.raw.toHost());
        if (from == From::kRaw) {
          r.raw.backward(g_raw);
        } else {
          if (from == From::kBoth) {  // L = sum(g_out * out) + sum(g_raw * raw): seed raw, run from out
            r.raw.retainGrad();
            GradSlot s = gradSlot(r.raw);
            axpbyInto(1.0f, g_raw, 0.0f, s.grad);
          }
          r.out.backward(g_out);
        }
        for (std::size_t i = 0; i < t.size(); ++i) {
          if (i == 1 && c.self) continue;
          got.push_back(t[i].grad().defined() ? t[i].grad().toHost() : std::vector<float>{});
        }
        return got;
      };
      for (const From from : {From::kOut, From::kRaw, From::kBoth}) {
        if (from != From::kOut && !c.want_raw) continue;
        const std::string what = fmt::format("W {} C {} heads {} {} gradient from {}", z.W, C, z.E, c.name,
                                             from == From::kOut   ? "out"
                                             : from == From::kRaw ? "raw"
                                                                  : "both");
        const auto blocked = run("1", from), general = run("0", from);
        ASSERT_EQ(blocked.size(), general.size());
        for (std::size_t i = 0; i < blocked.size(); ++i)
          EXPECT_TRUE(testing::bitwiseEqual(blocked[i], general[i], what + fmt::format(" result {}", i)));
      }
    }
  }
}

TEST(AttentionReference, MatchesOfficialWxWFormulation) {
  const RelAttentionWeights w{fixtureTensor("attn.in_w", true), fixtureTensor("attn.in_b", true),
                              fixtureTensor("attn.out_w", true), fixtureTensor("attn.out_b", true)};
  const Tensor pos = fixtureTensor("attn.pos");
  for (const std::string c : {"self", "cross_flip", "cross_last"}) {
    const std::string p = "attn_" + c;
    for (const Tensor& t : {w.in_proj_weight, w.in_proj_bias, w.out_proj_weight, w.out_proj_bias})
      t.zeroGrad();
    const Tensor q = fixtureTensor(p + ".q", true);
    const Tensor kv = c == "self" ? q : fixtureTensor(p + ".kv", true);
    RelAttentionOptions opt;
    opt.num_heads = 4;
    opt.flip_pos = c == "cross_flip";
    opt.causal = c == "cross_last";
    opt.want_raw = true;
    const auto r = multiheadAttentionRelative(q, kv, pos, w, opt);
    EXPECT_TRUE(closeReport(r.out, fixture(p + ".out"), 2e-5, 2e-5, p + " out"));
    EXPECT_TRUE(closeReport(r.raw, fixture(p + ".raw"), 2e-5, 2e-5, p + " raw (with -inf where masked)"));
    // both outputs get an upstream gradient: backward from out with raw's gradient set by a joint root
    const Tensor g_out = fixtureTensor(p + ".g_out"), g_raw = fixtureTensor(p + ".g_raw");
    r.raw.retainGrad();
    {
      // L = sum(g_out * out) + sum(g_raw * raw) through the op's two outputs: seed raw's gradient, then run
      // the tape from out (the node sees both gradients).
      GradSlot s = gradSlot(r.raw);
      axpbyInto(1.0f, g_raw, 0.0f, s.grad);
    }
    r.out.backward(g_out);
    const double rt = 1e-4, at = 2e-5;
    EXPECT_TRUE(closeReport(q.grad(), fixture(p + ".grad_q"), rt, at, p + " grad query"));
    if (c != "self") {
      EXPECT_TRUE(closeReport(kv.grad(), fixture(p + ".grad_kv"), rt, at, p + " grad key_value"));
    }
    EXPECT_TRUE(
        closeReport(w.in_proj_weight.grad(), fixture(p + ".grad_in_w"), rt, at, p + " grad in_proj_weight"));
    EXPECT_TRUE(
        closeReport(w.in_proj_bias.grad(), fixture(p + ".grad_in_b"), rt, at, p + " grad in_proj_bias"));
    EXPECT_TRUE(closeReport(w.out_proj_weight.grad(), fixture(p + ".grad_out_w"), rt, at,
                            p + " grad out_proj.weight"));
    EXPECT_TRUE(
        closeReport(w.out_proj_bias.grad(), fixture(p + ".grad_out_b"), rt, at, p + " grad out_proj.bias"));
  }
}

TEST(Attention, RejectsBadShapes) {
  const RelAttentionWeights w{Tensor::zeros({24, 8}), Tensor::zeros({24}), Tensor::zeros({8, 8}),
                              Tensor::zeros({8})};
  const Tensor x = Tensor::zeros({2, 5, 8});
  RelAttentionOptions opt;
  opt.num_heads = 3;
  try {
    multiheadAttentionRelative(x, x, Tensor(), w, opt);
    FAIL() << "8 channels, 3 heads";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("multiheadAttentionRelative"), std::string::npos) << e.what();
  }
  opt.num_heads = 2;
  EXPECT_THROW(multiheadAttentionRelative(x, x, Tensor::zeros({10, 8}), w, opt),
               Error);  // needs 2W-1 = 9 rows
  EXPECT_THROW(multiheadAttentionRelative(x, Tensor::zeros({2, 6, 8}), Tensor(), w, opt), Error);
}

TEST(PositionEncoding, MatchesPyTorchAndDouble) {
  for (int w : {13, 64}) {
    const Tensor pe = relativePositionEncoding(w, 128);
    EXPECT_EQ(pe.shape(), (Shape{2 * w - 1, 128}));
    const std::string p = "posenc_w" + std::to_string(w);
    EXPECT_TRUE(closeReport(pe, fixture(p + ".out"), 0, 1e-5, p + " vs PyTorch float32"));
    Vec ref(static_cast<std::size_t>(2 * w - 1) * 128);
    for (int r = 0; r < 2 * w - 1; ++r)
      for (int k = 0; k < 128; ++k) {
        const double v = (w - 1 - r) / std::pow(10000.0, 2.0 * (k / 2) / 128.0);
        ref[r * 128 + k] = k % 2 == 0 ? std::sin(v) : std::cos(v);
      }
    EXPECT_TRUE(closeReport(pe.toHost(), ref, 0, 2e-5, p + " vs double"));
  }
}

}  // namespace
}  // namespace endodepth
