// Relative-position multi-head attention: gemm (runtime/gemm.h) + kernels/attention.cl.
//
// The relative terms with the gather trick. Let T = pos W[0:2C]^T + b[0:2C] ([2W - 1, 2C]: q_r | k_r) and R =
// T with its rows reversed. Offset i - j lives in row W - 1 - i + j of T, i.e. row W - 1 + i - j of R; with
// flip_pos the offset j - i lives in row W - 1 + i - j of T. So both terms read one table (Xq for q.k_r, Xk
// for k.q_r; Xq = R, Xk = T, swapped with flip_pos) at row W - 1 + i - j:
//   q.k_r: for a fixed i, rows i + n with n = W - 1 - j:  QKR[b,e,i,n] = q[b,i] . Xq_kr[i + n]
//   k.q_r: for a fixed j, rows j + n with n = W - 1 - i:  KQR[b,e,j,n] = k[b,j] . Xk_qr[j + n]
// Each is one gemm per head batched over i (or j), M = B sequences, N = W, K = D, with every operand a
// strided view (no copies), costing exactly the q.k product; the combine reads them reversed (the general path).
// One kernel (attn_logits_softmax) forms the three products, the combine and the softmax per row tile without
// writing the products, for any W: it reads the keys transposed and one transposed table in which both terms sit
// at column W - 1 - i + j. The backward of the banded products runs the same gemms on
// reversed / transposed copies of the logit gradient (for W % 16 == 0 written by the softmax backward itself,
// attn_softmax_bwd_block), and the table gradient is formed per i as a gemm over the sequences followed by a band
// reduction (attn_band_reduce), all without atomics.
#include "runtime/ops_attention.h"

#include <fmt/format.h>

#include <atomic>
#include <cmath>
#include <cstdlib>
#include <string>

#include "runtime/autograd.h"
#include "runtime/context.h"
#include "runtime/error.h"
#include "runtime/gemm.h"
#include "runtime/ops.h"
#include "runtime/ops_linear.h"

namespace endodepth {
namespace {

constexpr const char* kFile = "attention.cl";
constexpr std::size_t kLocal = 64;
constexpr std::size_t kTile = 16;  // TR_TILE in attention.cl

// Whether the block kernels run: attn_logits_softmax for any width, attn_softmax_bwd_block (useBlocks) for
// W % 16 == 0, unless ENDODEPTH_ATTN_BLOCKS=0 forces the general kernels (read on every call, so a test can
// compare the two paths through a whole network).
bool blocksAllowed() {
  const char* env = std::getenv("ENDODEPTH_ATTN_BLOCKS");
  return env == nullptr || std::string(env) != "0";
}

bool useBlocks(int W) {
  return W % 16 == 0 && blocksAllowed();
}

// setAttentionRecompute's choice: -1 until it is called (then the environment decides, read on every call so
// that a test can compare both paths), else 0 or 1.
std::atomic<int> g_recompute{-1};

// The block kernels (attn_logits_softmax, attn_softmax_bwd_block): a work-item does 16 whole rows, so the
// groups are small; one fixed size, so that PoCL compiles each kernel once (1 to 64 measured within noise of
// each other on PoCL's CPU device at B E = 512, W = 128, i.e. 4096 work-items).
constexpr std::size_t kFusedLocal = 8;
constexpr int kLogitRows = 16;  // ATTN_BLOCK in attention.cl: rows per work-item of attn_logits_softmax

GemmOperand view(const Tensor& t, int offset, int batch_stride, int row_stride, int col_stride) {
  return GemmOperand{&t.buffer(), offset, batch_stride, row_stride, col_stride};
}

GemmOutput outView(const Tensor& t, int offset, int batch_stride, int ldc) {
  return GemmOutput{&t.buffer(), offset, batch_stride, ldc};
}

void requireShape(const Tensor& t, const Shape& s, const char* what) {
  if (!t.defined()) throw Error(fmt::format("multiheadAttentionRelative: {} is undefined", what));
  if (t.shape() != s) {
    throw Error(
        fmt::format("multiheadAttentionRelative: {} must be {}, got {}", what, shapeString(s), t.shapeStr()));
  }
}

}  // namespace

void setAttentionRecompute(bool on) {
  g_recompute.store(on ? 1 : 0);
}

bool attentionRecompute() {
  const int v = g_recompute.load();
  if (v >= 0) return v == 1;
  const char* env = std::getenv("ENDODEPTH_ATTN_RECOMPUTE");
  return env == nullptr || std::string(env) != "0";
}

Tensor relativePositionEncoding(int W, int num_feats, float temperature) {
  if (W < 1 || num_feats < 1) {
    throw Error(fmt::format("relativePositionEncoding: width {} and feature count {} must be positive", W,
                            num_feats));
  }
  const int rows = 2 * W - 1;
  Tensor out = Tensor::empty({rows, num_feats});
  // Correctly rounded division, so offset / dim_t rounds as PyTorch's does.
  launch1d({kFile, "pos_enc_sine", "-cl-fp32-correctly-rounded-divide-sqrt"},
           static_cast<std::int64_t>(rows) * num_feats, kLocal, out.buffer(), W, num_feats, temperature);
  return out;
}

RelAttentionResult multiheadAttentionRelative(const Tensor& query, const Tensor& key_value, const Tensor& pos,
                                              const RelAttentionWeights& w, const RelAttentionOptions& o) {
  const char* op = "multiheadAttentionRelative";
  if (!query.defined() || !key_value.defined())
    throw Error("multiheadAttentionRelative: query or key_value is undefined");
  if (query.ndim() != 3)
    throw Error(fmt::format("{}: query must be [B, W, C], got {}", op, query.shapeStr()));
  if (key_value.shape() != query.shape()) {
    throw Error(fmt::format("{}: key_value {} must have the shape of query {}", op, key_value.shapeStr(),
                            query.shapeStr()));
  }
  const int B = detail::toInt(query.size(0), op), W = detail::toInt(query.size(1), op);
  const int C = detail::toInt(query.size(2), op), E = o.num_heads;
  if (E <= 0 || C % E != 0 || C == 0) {
    throw Error(fmt::format("{}: {} channels cannot be split into {} heads", op, C, E));
  }
  requireShape(w.in_proj_weight, {3 * C, C}, "in_proj_weight");
  requireShape(w.in_proj_bias, {3 * C}, "in_proj_bias");
  requireShape(w.out_proj_weight, {C, C}, "out_proj.weight");
  requireShape(w.out_proj_bias, {C}, "out_proj.bias");
  const bool has_pos = pos.defined();
  const int P = 2 * W - 1;
  if (has_pos) requireShape(pos, {P, C}, "pos (the 2W-1 relative encodings)");
  const int D = C / E, R = B * W, WW = W * W, C3 = 3 * C, C2 = 2 * C;
  detail::toInt(static_cast<std::int64_t>(B) * E * WW, op);
  // float(head_dim) ** -0.5 applied to a float32 tensor: the scalar is rounded to float.
  const float scale = static_cast<float>(std::pow(static_cast<double>(D), -0.5));
  const bool self = query.impl() == key_value.impl();
  const Tensor Win = w.in_proj_weight, bin = w.in_proj_bias, Wo = w.out_proj_weight, bo = w.out_proj_bias;

  // q | k | v (unscaled, with biases)
  Tensor QKV = Tensor::empty({R, C3});
  if (self) {
    gemmBias(1, R, C3, C, 1.0f, GemmOperand::rowMajor(query.buffer(), R, C),
             GemmOperand::rowMajor(Win.buffer(), C3, C, true), bin.buffer(), 0, outView(QKV, 0, 0, C3));
  } else {
    gemmBias(1, R, C, C, 1.0f, GemmOperand::rowMajor(query.buffer(), R, C),
             GemmOperand::rowMajor(Win.buffer(), C, C, true), bin.buffer(), 0, outView(QKV, 0, 0, C3));
    gemmBias(1, R, C2, C, 1.0f, GemmOperand::rowMajor(key_value.buffer(), R, C),
             GemmOperand::rowMajor(Win.buffer(), C2, C, true, false, C * C), bin.buffer(), C,
             outView(QKV, C, 0, C3));
  }
  // the projected encodings T and their reversal R
  Tensor PT, PR;
  if (has_pos) {
    PT = Tensor::empty({P, C2});
    gemmBias(1, P, C2, C, 1.0f, GemmOperand::rowMajor(pos.buffer(), P, C),
             GemmOperand::rowMajor(Win.buffer(), C2, C, true), bin.buffer(), 0, outView(PT, 0, 0, C2));
    PR = Tensor::empty({P, C2});
    launch1d({kFile, "reverse_rows"}, static_cast<std::int64_t>(P) * C2, kLocal, PT.buffer(), PR.buffer(), P,
             C2);
  }
  const Tensor Xq = o.flip_pos ? PT : PR;  // read for q . k_r
  const Tensor Xk = o.flip_pos ? PR : PT;  // read for k . q_r

  // Keys (part 1) or values (part 2) transposed per sequence, [B, C, Wp] with the rows padded to a multiple of
  // 16 (zeros; attn_qkv_transposed).
  const int Wp = (W + 15) / 16 * 16;
  auto qkvTransposed = [=](int part) {
    Tensor XT = Tensor::empty({B, C, Wp});
    launch1d({kFile, "attn_qkv_transposed"}, static_cast<std::int64_t>(B) * (Wp / 16) * ((C + 15) / 16),
             kFusedLocal, QKV.buffer(), XT.buffer(), B, W, Wp, C, part);
    return XT;
  };
  // The logits of the general path (any W) into A: q.k^T and the two banded products as gemms, combined by
  // attn_logits_combine.
  auto logitsByProducts = [=](const Tensor& A) {
    for (int e = 0; e < E; ++e) {
      gemm(B, W, W, D, 1.0f, view(QKV, e * D, W * C3, C3, 1), view(QKV, C + e * D, W * C3, 1, C3), 0.0f,
           outView(A, e * WW, E * WW, W));
    }
    Tensor QKR, KQR;
    if (has_pos) {
      QKR = Tensor::empty({B, E, W, W});
      KQR = Tensor::empty({B, E, W, W});
      // The tables transposed ([2C, P], XqT[c][p] = Xq[p][c]): the banded operand of entry i is then a row-major
      // view starting at column i, which the GEMM reads in place (consecutive entries overlap) instead of
      // packing 2W - 1 rows per entry.
      const Tensor XqT = Tensor::empty({C2, P}), XkT = Tensor::empty({C2, P});
      launch1d({kFile, "transpose_rows"}, static_cast<std::int64_t>(P) * C2, kLocal, PT.buffer(),
               XqT.buffer(), P, C2, o.flip_pos ? 0 : 1, P);
      launch1d({kFile, "transpose_rows"}, static_cast<std::int64_t>(P) * C2, kLocal, PT.buffer(),
               XkT.buffer(), P, C2, o.flip_pos ? 1 : 0, P);
      for (int e = 0; e < E; ++e) {
        gemm(W, B, W, D, 1.0f, view(QKV, e * D, C3, W * C3, 1), view(XqT, (C + e * D) * P, 1, P, 1), 0.0f,
             outView(QKR, e * WW, W, E * WW));
        gemm(W, B, W, D, 1.0f, view(QKV, C + e * D, C3, W * C3, 1), view(XkT, e * D * P, 1, P, 1), 0.0f,
             outView(KQR, e * WW, W, E * WW));
      }
    }
    launch1d({kFile, "attn_logits_combine"}, static_cast<std::int64_t>(B) * E * WW, kLocal, A.buffer(),
             has_pos ? QKR.buffer() : A.buffer(), has_pos ? KQR.buffer() : A.buffer(), has_pos ? 1 : 0, B * E,
             W, scale, o.causal ? 1 : 0);
  };
  // The attention probabilities softmax_j(logits) [B, E, W, W], and with `raw` defined also the summed raw logits.
  // The backward pass calls this again instead of keeping the probabilities of every call alive on the tape:
  // the same launches in the same order give the same bits, and only attn_raw_sum is left out.
  auto probabilities = [=](const Tensor& raw) {
    Tensor A = Tensor::empty({B, E, W, W});
    const bool fused = blocksAllowed();
    if (fused) {  // attn_logits_softmax: the products, the combine and the softmax in one pass
      const Tensor KT = qkvTransposed(1);
      // TT[c][p] = Xq[P-1-p][c] (c >= C, the k_r half) = Xk[p][c] (c < C, the q_r half): with the reversal
      // removed from Xq's transpose both banded terms read column W - 1 - i + j, up to W + Wp - 2 in a last
      // partial key block (zeros from P on).
      const int Pt = W + Wp - 1;
      Tensor TT;
      if (has_pos) {
        TT = Tensor::empty({C2, Pt});
        launch1d({kFile, "transpose_rows"}, static_cast<std::int64_t>(Pt) * C2, kLocal, PT.buffer(),
                 TT.buffer(), P, C2, o.flip_pos ? 1 : 0, Pt);
      }
      launch1d({kFile, "attn_logits_softmax"},
               static_cast<std::int64_t>(B) * E * ((W + kLogitRows - 1) / kLogitRows), kFusedLocal,
               A.buffer(), QKV.buffer(), KT.buffer(), has_pos ? TT.buffer() : KT.buffer(), has_pos ? 1 : 0, B,
               E, W, Wp, Pt, D, scale, o.causal ? 1 : 0, o.want_raw ? 0 : 1);
    } else {
      logitsByProducts(A);
    }
    if (raw.defined())
      launch1d({kFile, "attn_raw_sum"}, static_cast<std::int64_t>(B) * WW, kLocal, A.buffer(), raw.buffer(),
               B, E, W);
    if (!fused || o.want_raw)  // in place
      launch1d({kFile, "attn_softmax"}, static_cast<std::int64_t>(B) * E * W, kLocal, A.buffer(), B * E * W,
               W);
    return A;
  };
  Tensor raw = o.want_raw ? Tensor::empty({B, W, W}) : Tensor();
  const Tensor A0 = probabilities(raw);

  // attention-weighted values and the output projection
  Tensor O = Tensor::empty({R, C});
  for (int e = 0; e < E; ++e) {
    gemm(B, W, D, W, 1.0f, view(A0, e * WW, E * WW, W, 1), view(QKV, C2 + e * D, W * C3, C3, 1), 0.0f,
         outView(O, e * D, W * C, C));
  }
  Tensor out = Tensor::empty({B, W, C});
  gemmBias(1, R, C, C, 1.0f, GemmOperand::rowMajor(O.buffer(), R, C),
           GemmOperand::rowMajor(Wo.buffer(), C, C, true), bo.buffer(), 0, outView(out, 0, 0, C));

  if (needsGrad({query, key_value, Win, bin, Wo, bo})) {
    const Tensor kept = attentionRecompute() ? Tensor() : A0;
    std::vector<Tensor> outputs{out};
    if (o.want_raw) outputs.push_back(raw);
    record(op, {query, key_value, Win, bin, Wo, bo}, outputs, [=](const std::vector<Tensor>& g) {
      const Tensor gOut = g[0];
      const Tensor gRaw = o.want_raw ? g[1] : Tensor();
      const bool has_go = gOut.defined(), has_gr = gRaw.defined();
      const bool need_in =
          query.requiresGrad() || key_value.requiresGrad() || Win.requiresGrad() || bin.requiresGrad();
      Tensor dO;
      if (has_go) {
        if (Wo.requiresGrad()) {  // dWo = gOut^T O
          GradSlot s = gradSlot(Wo);
          gemm(1, C, C, R, 1.0f, GemmOperand::rowMajor(gOut.buffer(), R, C, true),
               GemmOperand::rowMajor(O.buffer(), R, C), s.beta, outView(s.grad, 0, 0, C));
        }
        if (bo.requiresGrad()) {
          GradSlot s = gradSlot(bo);
          detail::columnSumInto(gOut.buffer(), 0, R, C, C, s.beta, s.grad.buffer(), 0);
        }
        if (need_in) {  // dO = gOut Wo
          dO = Tensor::empty({R, C});
          gemm(1, R, C, C, 1.0f, GemmOperand::rowMajor(gOut.buffer(), R, C),
               GemmOperand::rowMajor(Wo.buffer(), C, C), 0.0f, outView(dO, 0, 0, C));
        }
      }
      if (!need_in || (!has_go && !has_gr)) return;
      const Tensor A = kept.defined() ? kept : probabilities(Tensor());

      Tensor dQKV = Tensor::empty({R, C3});
      Tensor G = Tensor::empty({B, E, W, W});
      // The banded products' gradients: RG = G reversed along j, GT[j, n] = G[W-1-n, j]. With W % 16 == 0 they
      // come out of attn_softmax_bwd_block, which also forms dA = dO v^T itself, else from the dA gemms,
      // attn_softmax_bwd, attn_reverse_last and attn_transpose_reverse.
      const bool blocked = useBlocks(W);
      Tensor RG, GT;
      {
        Tensor dA;
        if (has_go) {
          if (!blocked) dA = Tensor::empty({B, E, W, W});
          for (int e = 0; e < E; ++e) {
            // dA = dO_e v_e^T, dv_e = A_e^T dO_e
            if (!blocked) {
              gemm(B, W, W, D, 1.0f, view(dO, e * D, W * C, C, 1), view(QKV, C2 + e * D, W * C3, 1, C3), 0.0f,
                   outView(dA, e * WW, E * WW, W));
            }
            gemm(B, W, D, W, 1.0f, view(A, e * WW, E * WW, 1, W), view(dO, e * D, W * C, C, 1), 0.0f,
                 outView(dQKV, C2 + e * D, W * C3, C3));
          }
        } else {
          launch1d({kFile, "fill_block"}, static_cast<std::int64_t>(R) * C, kLocal, dQKV.buffer(), R, C, C3,
                   C2, 0.0f);
        }
        const cl::Buffer& grb = has_gr ? gRaw.buffer() : A.buffer();
        if (blocked) {
          if (has_pos) {
            RG = Tensor::empty({B, E, W, W});
            GT = Tensor::empty({B, E, W, W});
          }
          const Tensor VT = has_go ? qkvTransposed(2) : Tensor();
          launch1d({kFile, "attn_softmax_bwd_block"}, static_cast<std::int64_t>(B) * E * (W / 16),
                   kFusedLocal, A.buffer(), has_go ? dO.buffer() : A.buffer(),
                   has_go ? VT.buffer() : A.buffer(), has_go ? 1 : 0, grb, has_gr ? 1 : 0, G.buffer(),
                   has_pos ? RG.buffer() : G.buffer(), has_pos ? GT.buffer() : G.buffer(), has_pos ? 1 : 0,
                   B * E, E, W, D, scale);
        } else {
          launch1d({kFile, "attn_softmax_bwd"}, static_cast<std::int64_t>(B) * E * W, kLocal, A.buffer(),
                   has_go ? dA.buffer() : A.buffer(), has_go ? 1 : 0, grb, has_gr ? 1 : 0, G.buffer(),
                   B * E * W, E, W, scale);
        }
      }
      for (int e = 0; e < E; ++e) {  // dq = G k, dk = G^T q
        gemm(B, W, D, W, 1.0f, view(G, e * WW, E * WW, W, 1), view(QKV, C + e * D, W * C3, C3, 1), 0.0f,
             outView(dQKV, e * D, W * C3, C3));
        gemm(B, W, D, W, 1.0f, view(G, e * WW, E * WW, 1, W), view(QKV, e * D, W * C3, C3, 1), 0.0f,
             outView(dQKV, C + e * D, W * C3, C3));
      }
      Tensor dPT;
      if (has_pos) {
        if (!blocked) {
          RG = Tensor::empty({B, E, W, W});
          GT = Tensor::empty({B, E, W, W});
          launch1d({kFile, "attn_reverse_last"}, static_cast<std::int64_t>(B) * E * WW, kLocal, G.buffer(),
                   RG.buffer(), B * E, W);
          auto& ctx = Context::global();
          ctx.run({kFile, "attn_transpose_reverse"},
                  cl::NDRange(roundUp(W, kTile), roundUp(W, kTile), static_cast<std::size_t>(B) * E),
                  cl::NDRange(kTile, kTile, 1), G.buffer(), GT.buffer(), W);
        }
        for (int e = 0; e < E; ++e) {  // the banded products' gradients to q and k
          gemm(W, B, D, W, 1.0f, view(RG, e * WW, W, E * WW, 1), view(Xq, C + e * D, C2, C2, 1), 1.0f,
               outView(dQKV, e * D, C3, W * C3));
          gemm(W, B, D, W, 1.0f, view(GT, e * WW, W, E * WW, 1), view(Xk, e * D, C2, C2, 1), 1.0f,
               outView(dQKV, C + e * D, C3, W * C3));
        }
        if (Win.requiresGrad() || bin.requiresGrad()) {  // ... and to the tables, then to T
          dPT = Tensor::empty({P, C2});
          const Tensor band = Tensor::empty({W, W, D});
          for (int e = 0; e < E; ++e) {
            gemm(W, W, D, B, 1.0f, view(RG, e * WW, W, 1, E * WW), view(QKV, e * D, C3, W * C3, 1), 0.0f,
                 outView(band, 0, W * D, D));
            launch1d({kFile, "attn_band_reduce"}, static_cast<std::int64_t>(P) * D, kLocal, band.buffer(),
                     dPT.buffer(), W, D, C2, C + e * D, o.flip_pos ? 0 : 1);
            gemm(W, W, D, B, 1.0f, view(GT, e * WW, W, 1, E * WW), view(QKV, C + e * D, C3, W * C3, 1), 0.0f,
                 outView(band, 0, W * D, D));
            launch1d({kFile, "attn_band_reduce"}, static_cast<std::int64_t>(P) * D, kLocal, band.buffer(),
                     dPT.buffer(), W, D, C2, e * D, o.flip_pos ? 1 : 0);
          }
        }
      }
      RG = Tensor();
      GT = Tensor();
      // through the input projections
      if (self) {
        if (query.requiresGrad()) {
          GradSlot s = gradSlot(query);
          gemm(1, R, C, C3, 1.0f, GemmOperand::rowMajor(dQKV.buffer(), R, C3),
               GemmOperand::rowMajor(Win.buffer(), C3, C), s.beta, outView(s.grad, 0, 0, C));
        }
      } else {
        if (query.requiresGrad()) {
          GradSlot s = gradSlot(query);
          gemm(1, R, C, C, 1.0f, view(dQKV, 0, 0, C3, 1), GemmOperand::rowMajor(Win.buffer(), C, C), s.beta,
               outView(s.grad, 0, 0, C));
        }
        if (key_value.requiresGrad()) {
          GradSlot s = gradSlot(key_value);
          gemm(1, R, C, C2, 1.0f, view(dQKV, C, 0, C3, 1),
               GemmOperand::rowMajor(Win.buffer(), C2, C, false, false, C * C), s.beta,
               outView(s.grad, 0, 0, C));
        }
      }
      // The weight and bias receive two contributions (the tokens, the encodings); when accumulating into an
      // existing gradient they are summed first and added in one rounding, so that two identical backward
      // passes give exactly twice the gradient.
      if (Win.requiresGrad()) {
        GradSlot s = gradSlot(Win);
        const bool staged = has_pos && s.beta != 0.0f;
        const Tensor dW = staged ? Tensor::empty(Win.shape()) : s.grad;
        const float b0 = staged ? 0.0f : s.beta;
        if (self) {
          gemm(1, C3, C, R, 1.0f, view(dQKV, 0, 0, 1, C3), GemmOperand::rowMajor(query.buffer(), R, C), b0,
               outView(dW, 0, 0, C));
        } else {
          gemm(1, C, C, R, 1.0f, view(dQKV, 0, 0, 1, C3), GemmOperand::rowMajor(query.buffer(), R, C), b0,
               outView(dW, 0, 0, C));
          gemm(1, C2, C, R, 1.0f, view(dQKV, C, 0, 1, C3), GemmOperand::rowMajor(key_value.buffer(), R, C),
               b0, outView(dW, C * C, 0, C));
        }
        if (has_pos) {
          gemm(1, C2, C, P, 1.0f, view(dPT, 0, 0, 1, C2), GemmOperand::rowMajor(pos.buffer(), P, C), 1.0f,
               outView(dW, 0, 0, C));
        }
        if (staged) axpbyInto(1.0f, dW, 1.0f, s.grad);
      }
      if (bin.requiresGrad()) {
        GradSlot s = gradSlot(bin);
        const bool staged = has_pos && s.beta != 0.0f;
        const Tensor db = staged ? Tensor::empty(bin.shape()) : s.grad;
        detail::columnSumInto(dQKV.buffer(), 0, R, C3, C3, staged ? 0.0f : s.beta, db.buffer(), 0);
        if (has_pos) detail::columnSumInto(dPT.buffer(), 0, P, C2, C2, 1.0f, db.buffer(), 0);
        if (staged) axpbyInto(1.0f, db, 1.0f, s.grad);
      }
    });
  }
  return {out, raw};
}

}  // namespace endodepth
