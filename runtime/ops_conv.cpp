// conv2d, conv-transpose2d and weight norm: kernels/conv.cl + gemm() (runtime/gemm.h).
//
// conv2d, per image n, with col[n] = im2col(x[n]) [K = Cin kh kw, P = Ho Wo] and Wm = w as [Cout, K]:
//   y[n] = Wm col[n] (+ bias);  dcol[n] = Wm^T G[n], dx = col2im(dcol);  dW = sum_n G[n] col[n]^T.
// conv-transpose2d, with Wm = w as [Cin, K' = Cout kh kw] and the output plane as the "image" of im2col:
//   col[n] = Wm^T x[n], y = col2im(col) (+ bias);  dx[n] = Wm im2col(G)[n];  dW = sum_n x[n] im2col(G)[n]^T.
// The column matrices of the backward are recomputed rather than kept from the forward (memory over time). When
// the GEMM reads packed panels (runtime/gemm_packed.h), the forward's im2col writes col directly in the panel
// layout, so its column matrix is written once and never packed. (The weight gradient's col^T as panels was
// slower on PoCL than im2col + the transposed packing fast path: 160-210 vs 130-150 ms under load.)
// Every gradient is written in one rounding (beta 0 overwrite / 1 accumulate), so accumulation is exact.
//
// Direct path (CPUs, runtime/gemm_tuning.h convConfigFor "direct"): stride-1 convolutions with kw == 3 and
// padding <= k - 1 (STTR-light's 3x3 s1 p1, the benchmarked shape) skip im2col altogether (kernels/conv_direct.cl):
//   forward:  y = conv_direct_fwd(pad(x, p), pack(w))                (bias and the fused ReLU in the store)
//   dx:       dx = conv_direct_fwd(pad(G, k - 1 - p), pack(flip(w)^T))  (beta fused into the store)
//   dW:       per block of output rows a partial dW from G and a padded channel-last copy of x (conv_pad_cl),
//             then a fixed-order sum over the blocks.
// The padded copies cost one pass over the input / output gradient each (and keep the rows of different
// channels off each other's cache sets, see conv_direct_fwd); nothing of size C kh kw Ho Wo is written.
#include "runtime/ops_conv.h"

#include <algorithm>

#include "runtime/autograd.h"
#include "runtime/gemm.h"
#include "runtime/gemm_packed.h"
#include "runtime/gemm_tuning.h"
#include "runtime/ops_cnn_common.h"

namespace endodepth {
namespace {

constexpr const char* kFile = "conv.cl";

struct Geo {
  int N, C, H, W;  // the image plane im2col reads (conv: input; transpose: output)
  int kh, kw, sh, sw, ph, pw;
  int Ho, Wo;  // the grid of columns (conv: output; transpose: input)
  int K() const { return C * kh * kw; }
  int P() const { return Ho * Wo; }
  bool identity() const { return kh == 1 && kw == 1 && sh == 1 && sw == 1 && ph == 0 && pw == 0; }
};

Tensor im2col(const Tensor& x, const Geo& g) {
  Tensor col = Tensor::empty({g.N, g.K(), g.P()});
  cnn::launchRows(kFile, "im2col", std::int64_t{g.N} * g.K() * g.Ho, g.Wo, x.buffer(), g.C, g.H, g.W, g.kh,
                  g.kw, g.sh, g.sw, g.ph, g.pw, g.Ho, g.Wo, col.buffer());
  return col;
}

// The column matrix written directly as the GEMM's B panels ([K, P] per image), when the GEMM variant reads
// panels (runtime/gemm_packed.h).
PackedB im2colPanels(const Tensor& x, const Geo& g) {
  PackedB pb = allocPackedB(g.N, g.P(), g.K());
  cnn::toInt(std::int64_t{g.N} * pb.Nt * pb.Kp * pb.nr, "im2col_panel");
  if (pb.Kp != g.K() || g.P() % pb.nr != 0) fillInto(pb.panels, 0.0f);  // padding rows / pixels
  const std::int64_t items = std::int64_t{g.N} * g.Ho * ((g.Wo + cnn::kSeg - 1) / cnn::kSeg) * g.K();
  launch1d({kFile, "im2col_panel"}, items, cnn::kLocal, x.buffer(), g.C, g.H, g.W, g.kh, g.kw, g.sh, g.sw,
           g.ph, g.pw, g.Ho, g.Wo, pb.Kp, pb.Nt, pb.nr, pb.panels.buffer(),
           cnn::toInt(items, "im2col_panel"));
  return pb;
}

void col2im(const Tensor& col, const Geo& g, float beta, const Tensor& dst, const Tensor& bias) {
  const bool has_bias = bias.defined();
  cnn::launchRows(kFile, "col2im", std::int64_t{g.N} * g.C * g.H, g.W, col.buffer(), g.C, g.H, g.W, g.kh,
                  g.kw, g.sh, g.sw, g.ph, g.pw, g.Ho, g.Wo, beta, dst.buffer(),
                  has_bias ? bias.buffer() : col.buffer(), has_bias ? 1 : 0);
}

constexpr int kChannelChunk = 2048;  // CHSUM_CHUNK in conv.cl

void channelSum(const Tensor& g, int N, int C, int HW, float beta, const Tensor& db) {
  const int chunks = std::max((HW + kChannelChunk - 1) / kChannelChunk, 1);
  const std::int64_t items = std::int64_t{N} * C * chunks;
  const Tensor partials = Tensor::empty({C, std::max(N * chunks, 1)});
  if (items > 0) {
    launch1d({kFile, "channel_sum_partial"}, items, cnn::kLocal, g.buffer(), N, C, HW, chunks,
             partials.buffer());
  }
  launch1d({kFile, "channel_sum_final"}, C, cnn::kLocal, partials.buffer(), C, N * chunks, beta, db.buffer());
}

// --- direct path (kernels/conv_direct.cl) ---------------------------------------------------------------------
constexpr const char* kDirectFile = "conv_direct.cl";

ConvConfig convConfig() {
  return convConfigFor(Context::global().device());
}

// The direct kernels handle stride 1, kernel width 3 and padding <= k - 1 (so the input gradient's padding
// k - 1 - p is >= 0 too).
bool useDirect(const ConvConfig& cc, const Geo& g) {
  return cc.variant == "direct" && !g.identity() && g.kw == 3 && g.sh == 1 && g.sw == 1 && g.ph <= g.kh - 1 &&
         g.pw <= g.kw - 1;
}

// A zero-padded copy of t [N, C, H, W]: [N, C, Hp, Wp] with t at row py, column px.
struct Plane {
  Tensor t;
  int Hp = 0, Wp = 0;
};

// Row length of a padded plane read by conv_direct_fwd (output width Wo): whole CONV_PX tiles plus the kw - 1 = 2
// extra taps plus one vector of slack, and at least the padded image.
int paddedWidth(const ConvConfig& cc, int Wo, int W_padded) {
  return std::max((Wo + cc.px - 1) / cc.px * cc.px + 2 + 16, W_padded);
}

Plane padPlane(const ConvConfig& cc, const Tensor& t, int N, int C, int H, int W, int py, int px, int Hp,
               int Wp) {
  Plane p{Tensor::empty({N, C, Hp, Wp}), Hp, Wp};
  const std::int64_t items = std::int64_t{N} * C * Hp;
  cnn::toInt(items * Wp, "conv2d (padded copy)");
  launch1d({kDirectFile, "conv_pad", cc.buildOptions()}, items, cnn::kLocal, t.buffer(), H, W, py, px, Hp, Wp,
           p.t.buffer(), cnn::toInt(items, "conv2d"));
  return p;
}

// The kernel packed per cc.co output channels (conv_pack_w): of w [Co, Ci, kh, kw], or (flip) of the forward
// kernel w [Ci, Co, kh, kw] whose input gradient this convolution computes.
Tensor packWeights(const ConvConfig& cc, const Tensor& w, int Co, int Ci, int kh, int kw, bool flip) {
  const int Cot = (Co + cc.co - 1) / cc.co;
  const int items = Cot * Ci * kh * kw * cc.co;
  Tensor wp = Tensor::empty({items});
  launch1d({kDirectFile, "conv_pack_w", cc.buildOptions()}, items, cnn::kLocal, w.buffer(), Co, Ci, kh, kw,
           flip ? 1 : 0, wp.buffer(), items);
  return wp;
}

// out [N, Co, Ho, Wo] = beta out + conv(xp, wp) (+ bias), then max(out, 0) with relu, stride 1, kernel kh x 3
// (conv_direct_fwd).
void directForward(const ConvConfig& cc, const Plane& xp, int N, int C, const Tensor& wp, int Co, int kh,
                   const cl::Buffer& out, int Ho, int Wo, float beta, const Tensor& bias, bool relu = false) {
  auto& ctx = Context::global();
  const bool has_bias = bias.defined();
  ctx.run({kDirectFile, "conv_direct_fwd", cc.buildOptions()},
          cl::NDRange(cnn::sz((Wo + cc.px - 1) / cc.px), cnn::sz(Ho), cnn::sz(N)), cl::NDRange(1, 1, 1),
          xp.t.buffer(), C, xp.Hp, xp.Wp, wp.buffer(), Co, kh, out, Ho, Wo, beta,
          has_bias ? bias.buffer() : wp.buffer(), has_bias ? 1 : 0, relu ? 1 : 0);
}

// dw [Co, Ci, kh, 3] = beta dw + sum_n sum_p G(o, p) x(i, p + tap): the input padded channel-last
// (conv_pad_cl), partials per block of cc.dw_rows output rows (conv_direct_dw), summed over the blocks in order
// (conv_dw_reduce).
void directWeightGrad(const ConvConfig& cc, const Tensor& x, const Tensor& G, const Geo& g, int Co,
                      float beta, const Tensor& dw) {
  auto& ctx = Context::global();
  const std::string opts = cc.buildOptions();
  const int Hp = g.H + 2 * g.ph, Wq = g.W + 2 * g.pw, Cp = (g.C + 15) / 16 * 16;
  cnn::toInt(std::int64_t{g.N} * Hp * Wq * Cp, "conv2d (channel-last copy)");
  const Tensor xt = Tensor::empty({g.N, Hp, Wq, Cp});
  ctx.run({kDirectFile, "conv_pad_cl", opts},
          cl::NDRange(cnn::sz((Wq + 15) / 16), cnn::sz(Cp / 16), cnn::sz(g.N * Hp)), cl::NDRange(1, 1, 1),
          x.buffer(), g.C, g.H, g.W, g.ph, g.pw, Hp, Wq, Cp, xt.buffer());
  const int RB = (g.Ho + cc.dw_rows - 1) / cc.dw_rows;
  const int Cot = (Co + cc.dwCo() - 1) / cc.dwCo();
  const int count = Co * g.C * g.kh * g.kw;
  const Tensor part = Tensor::empty({g.N * RB, count});
  ctx.run({kDirectFile, "conv_direct_dw", opts},
          cl::NDRange(cnn::sz(Cp / 16 * g.kh), cnn::sz(Cot), cnn::sz(g.N * RB)), cl::NDRange(1, 1, 1),
          xt.buffer(), g.C, Cp, Hp, Wq, G.buffer(), Co, g.Ho, g.Wo, g.kh, RB, part.buffer());
  launch1d({kDirectFile, "conv_dw_reduce", opts}, count, cnn::kLocal, part.buffer(), g.N * RB, count, beta,
           dw.buffer());
}

// The fused ReLU of conv2dRelu: y = max(y, 0) in place (y is the op's own fresh output).
void reluInPlace(const Tensor& y) {
  const int n = cnn::toInt(y.numel(), "conv2dRelu");
  launch1d({"elementwise.cl", "relu_fwd"}, n, cnn::kLocal, y.buffer(), y.buffer(), n);
}

// The gradient reaching the convolution: G itself, or with the fused ReLU (y_saved defined: the ReLU's output) the
// ReLU's backward of it, as relu() would pass it on (the same bits).
Tensor reluMaskedGrad(const Tensor& G, const Tensor& y_saved) {
  if (!y_saved.defined()) return G;
  const Tensor masked = Tensor::empty(G.shape());
  const int n = cnn::toInt(G.numel(), "conv2dRelu");
  launch1d({"elementwise.cl", "relu_bwd"}, n, cnn::kLocal, G.buffer(), y_saved.buffer(), 0.0f,
           masked.buffer(), n);
  return masked;
}

// The direct path of conv2d: forward now, the backward recorded on the tape.
Tensor conv2dDirect(const ConvConfig& cc, const Tensor& x, const Tensor& w, const Tensor& bias, const Geo& g,
                    int Cout, bool relu) {
  Tensor y = Tensor::empty({g.N, Cout, g.Ho, g.Wo});
  const int Hp = g.H + 2 * g.ph, Wp = paddedWidth(cc, g.Wo, g.W + 2 * g.pw);
  {
    const Plane xp = padPlane(cc, x, g.N, g.C, g.H, g.W, g.ph, g.pw, Hp, Wp);
    directForward(cc, xp, g.N, g.C, packWeights(cc, w, Cout, g.C, g.kh, g.kw, false), Cout, g.kh, y.buffer(),
                  g.Ho, g.Wo, 0.0f, bias, relu);
  }
  std::vector<Tensor> inputs{x, w};
  if (bias.defined()) inputs.push_back(bias);
  if (!needsGrad(inputs)) return y;
  const Tensor y_saved = relu ? y.detach() : Tensor();
  record(relu ? "conv2dRelu" : "conv2d", inputs, {y},
         [cc, x, w, bias, g, Cout, y_saved](const std::vector<Tensor>& grads) {
           const Tensor G = reluMaskedGrad(grads[0], y_saved);
           if (x.requiresGrad()) {
             // The input gradient: the forward kernel on G padded by k - 1 - p, with the flipped, transposed kernel.
             const int gy = g.kh - 1 - g.ph, gx = g.kw - 1 - g.pw;
             const Plane gp = padPlane(cc, G, g.N, Cout, g.Ho, g.Wo, gy, gx, g.Ho + 2 * gy,
                                       paddedWidth(cc, g.W, g.Wo + 2 * gx));
             GradSlot s = gradSlot(x);
             directForward(cc, gp, g.N, Cout, packWeights(cc, w, g.C, Cout, g.kh, g.kw, true), g.C, g.kh,
                           s.grad.buffer(), g.H, g.W, s.beta, Tensor());
           }
           if (w.requiresGrad()) {
             GradSlot s = gradSlot(w);
             directWeightGrad(cc, x, G, g, Cout, s.beta, s.grad);
           }
           if (bias.defined() && bias.requiresGrad()) {
             GradSlot s = gradSlot(bias);
             channelSum(G, g.N, Cout, g.P(), s.beta, s.grad);
           }
         });
  return y;
}

void checkBias(const char* op, const Tensor& bias, std::int64_t cout) {
  if (!bias.defined()) return;
  if (bias.ndim() != 1 || bias.size(0) != cout) {
    throw Error(fmt::format("{}: bias must be [{}], got {}", op, cout, bias.shapeStr()));
  }
}

void checkGeometry(const char* op, const Conv2dGeometry& g) {
  if (g.stride_h < 1 || g.stride_w < 1 || g.pad_h < 0 || g.pad_w < 0) {
    throw Error(fmt::format("{}: invalid stride {}x{} / padding {}x{}", op, g.stride_h, g.stride_w, g.pad_h,
                            g.pad_w));
  }
}

}  // namespace

namespace {

Tensor conv2dImpl(const Tensor& x, const Tensor& w, const Tensor& bias, const Conv2dGeometry& cg, bool relu) {
  constexpr const char* op = "conv2d";
  cnn::require4d(op, x, "input");
  cnn::require4d(op, w, "weight");
  checkGeometry(op, cg);
  if (w.size(1) != x.size(1)) {
    throw Error(fmt::format("conv2d: weight {} expects {} input channels, input {} has {}", w.shapeStr(),
                            w.size(1), x.shapeStr(), x.size(1)));
  }
  checkBias(op, bias, w.size(0));
  Geo g{};
  g.N = cnn::toInt(x.size(0), op);
  g.C = cnn::toInt(x.size(1), op);
  g.H = cnn::toInt(x.size(2), op);
  g.W = cnn::toInt(x.size(3), op);
  g.kh = cnn::toInt(w.size(2), op);
  g.kw = cnn::toInt(w.size(3), op);
  g.sh = cg.stride_h;
  g.sw = cg.stride_w;
  g.ph = cg.pad_h;
  g.pw = cg.pad_w;
  const int eh = g.H + 2 * g.ph - g.kh, ew = g.W + 2 * g.pw - g.kw;
  if (eh < 0 || ew < 0) {
    throw Error(fmt::format("conv2d: kernel {}x{} larger than the padded input {}x{} (input {})", g.kh, g.kw,
                            g.H + 2 * g.ph, g.W + 2 * g.pw, x.shapeStr()));
  }
  g.Ho = eh / g.sh + 1;
  g.Wo = ew / g.sw + 1;
  const int Cout = cnn::toInt(w.size(0), op);
  if (const ConvConfig cc = convConfig(); useDirect(cc, g))
    return conv2dDirect(cc, x, w, bias, g, Cout, relu);
  const int K = g.K(), P = g.P(), HW = g.H * g.W;
  cnn::toInt(static_cast<std::int64_t>(g.N) * K * P, op);
  Tensor y = Tensor::empty({g.N, Cout, g.Ho, g.Wo});
  const GemmOperand wm = GemmOperand::rowMajor(w.buffer(), Cout, K);
  const GemmOutput yo{&y.buffer(), 0, Cout * P, P};
  if (g.identity()) {
    gemm(g.N, Cout, P, K, 1.0f, wm, GemmOperand::rowMajor(x.buffer(), K, P, false, true), 0.0f, yo);
  } else if (gemmUsesPackedB()) {  // im2col writes the GEMM's panels: no column matrix, no packing pass
    gemmPackedB(g.N, Cout, 1.0f, wm, im2colPanels(x, g), 0.0f, yo);
  } else {
    const Tensor col = im2col(x, g);
    gemm(g.N, Cout, P, K, 1.0f, wm, GemmOperand::rowMajor(col.buffer(), K, P, false, true), 0.0f, yo);
  }
  if (bias.defined()) {
    cnn::launchRows(kFile, "bias_add", std::int64_t{g.N} * Cout, P, y.buffer(), bias.buffer(), Cout, P);
  }
  if (relu) reluInPlace(y);
  std::vector<Tensor> inputs{x, w};
  if (bias.defined()) inputs.push_back(bias);
  if (needsGrad(inputs)) {
    const Tensor y_saved = relu ? y.detach() : Tensor();
    record(
        relu ? "conv2dRelu" : op, inputs, {y},
        [x, w, bias, g, Cout, K, P, HW, y_saved](const std::vector<Tensor>& grads) {
          const Tensor G = reluMaskedGrad(grads[0], y_saved);
          const GemmOperand gm = GemmOperand::rowMajor(G.buffer(), Cout, P, false, true);  // G[n]: [Cout, P]
          const GemmOperand wt = GemmOperand::rowMajor(w.buffer(), Cout, K);
          if (x.requiresGrad()) {
            GradSlot s = gradSlot(x);
            if (g.identity()) {
              gemm(g.N, K, P, Cout, 1.0f, wt.transposed(), gm, s.beta,
                   GemmOutput{&s.grad.buffer(), 0, K * HW, HW});
            } else if (gemmUsesPackedB() && g.sh == 1 && g.sw == 1 && g.ph <= g.kh - 1 && g.pw <= g.kw - 1) {
              // Stride 1: dx is the correlation of G (padded by k - 1 - p) with the flipped, transposed kernel, so
              // it runs as a forward convolution (im2col of G into panels, one product straight into dx): no
              // [K, P] dcol written and read back by col2im.
              const Tensor wf = Tensor::empty({g.C, Cout, g.kh, g.kw});
              const int nw = Cout * K;
              launch1d({kFile, "conv_weight_flip"}, nw, cnn::kLocal, w.buffer(), Cout, g.C, g.kh, g.kw,
                       wf.buffer(), nw);
              Geo gg = g;
              gg.C = Cout;
              gg.H = g.Ho;
              gg.W = g.Wo;
              gg.ph = g.kh - 1 - g.ph;
              gg.pw = g.kw - 1 - g.pw;
              gg.Ho = g.H;
              gg.Wo = g.W;
              gemmPackedB(g.N, g.C, 1.0f, GemmOperand::rowMajor(wf.buffer(), g.C, Cout * g.kh * g.kw),
                          im2colPanels(G, gg), s.beta, GemmOutput{&s.grad.buffer(), 0, g.C * HW, HW});
            } else {
              const Tensor dcol = Tensor::empty({g.N, K, P});
              gemm(g.N, K, P, Cout, 1.0f, wt.transposed(), gm, 0.0f, GemmOutput{&dcol.buffer(), 0, K * P, P});
              col2im(dcol, g, s.beta, s.grad, Tensor());
            }
          }
          if (w.requiresGrad()) {
            GradSlot s = gradSlot(w);
            const GemmOutput out{&s.grad.buffer(), 0, 0, K};  // summed over the batch
            if (g.identity()) {
              gemm(g.N, Cout, K, P, 1.0f, gm, GemmOperand::rowMajor(x.buffer(), K, P, true, true), s.beta,
                   out);
            } else {
              const Tensor col = im2col(x, g);
              gemm(g.N, Cout, K, P, 1.0f, gm, GemmOperand::rowMajor(col.buffer(), K, P, true, true), s.beta,
                   out);
            }
          }
          if (bias.defined() && bias.requiresGrad()) {
            GradSlot s = gradSlot(bias);
            channelSum(G, g.N, Cout, P, s.beta, s.grad);
          }
        });
  }
  return y;
}

}  // namespace

Tensor conv2d(const Tensor& x, const Tensor& w, const Tensor& bias, const Conv2dGeometry& cg) {
  return conv2dImpl(x, w, bias, cg, false);
}

Tensor conv2d(const Tensor& x, const Tensor& w, const Tensor& bias, int stride, int padding) {
  return conv2d(x, w, bias, Conv2dGeometry::square(stride, padding));
}

Tensor conv2dRelu(const Tensor& x, const Tensor& w, const Tensor& bias, int stride, int padding) {
  return conv2dImpl(x, w, bias, Conv2dGeometry::square(stride, padding), true);
}

Tensor convTranspose2d(const Tensor& x, const Tensor& w, const Tensor& bias, const Conv2dGeometry& cg) {
  constexpr const char* op = "convTranspose2d";
  cnn::require4d(op, x, "input");
  cnn::require4d(op, w, "weight");
  checkGeometry(op, cg);
  if (w.size(0) != x.size(1)) {
    throw Error(
        fmt::format("convTranspose2d: weight {} expects {} input channels (dimension 0), input {} has {}",
                    w.shapeStr(), w.size(0), x.shapeStr(), x.size(1)));
  }
  checkBias(op, bias, w.size(1));
  const int N = cnn::toInt(x.size(0), op), Cin = cnn::toInt(x.size(1), op);
  const int H = cnn::toInt(x.size(2), op), W = cnn::toInt(x.size(3), op);
  const int Cout = cnn::toInt(w.size(1), op);
  Geo g{};
  g.N = N;
  g.C = Cout;
  g.kh = cnn::toInt(w.size(2), op);
  g.kw = cnn::toInt(w.size(3), op);
  g.sh = cg.stride_h;
  g.sw = cg.stride_w;
  g.ph = cg.pad_h;
  g.pw = cg.pad_w;
  g.H = (H - 1) * g.sh - 2 * g.ph + g.kh;
  g.W = (W - 1) * g.sw - 2 * g.pw + g.kw;
  if (g.H <= 0 || g.W <= 0) {
    throw Error(fmt::format("convTranspose2d: padding {}x{} too large for kernel {}x{} and input {}", g.ph,
                            g.pw, g.kh, g.kw, x.shapeStr()));
  }
  g.Ho = H;
  g.Wo = W;
  const int K = g.K(), P = H * W, HWo = g.H * g.W;
  cnn::toInt(static_cast<std::int64_t>(N) * K * P, op);
  const GemmOperand wm = GemmOperand::rowMajor(w.buffer(), Cin, K);  // [Cin, Cout kh kw]
  Tensor y = Tensor::empty({N, Cout, g.H, g.W});
  {
    const Tensor col = Tensor::empty({N, K, P});
    gemm(N, K, P, Cin, 1.0f, wm.transposed(), GemmOperand::rowMajor(x.buffer(), Cin, P, false, true), 0.0f,
         GemmOutput{&col.buffer(), 0, K * P, P});
    col2im(col, g, 0.0f, y, bias);
  }
  std::vector<Tensor> inputs{x, w};
  if (bias.defined()) inputs.push_back(bias);
  if (needsGrad(inputs)) {
    record(op, inputs, {y}, [x, w, bias, g, Cin, Cout, K, P, HWo](const std::vector<Tensor>& grads) {
      const Tensor& G = grads[0];
      const GemmOperand wt = GemmOperand::rowMajor(w.buffer(), Cin, K);
      if (x.requiresGrad() || w.requiresGrad()) {
        const Tensor gcol = im2col(G, g);  // [N, K, P]
        if (x.requiresGrad()) {
          GradSlot s = gradSlot(x);
          gemm(g.N, Cin, P, K, 1.0f, wt, GemmOperand::rowMajor(gcol.buffer(), K, P, false, true), s.beta,
               GemmOutput{&s.grad.buffer(), 0, Cin * P, P});
        }
        if (w.requiresGrad()) {
          GradSlot s = gradSlot(w);
          gemm(g.N, Cin, K, P, 1.0f, GemmOperand::rowMajor(x.buffer(), Cin, P, false, true),
               GemmOperand::rowMajor(gcol.buffer(), K, P, true, true), s.beta,
               GemmOutput{&s.grad.buffer(), 0, 0, K});
        }
      }
      if (bias.defined() && bias.requiresGrad()) {
        GradSlot s = gradSlot(bias);
        channelSum(G, g.N, Cout, HWo, s.beta, s.grad);
      }
    });
  }
  return y;
}

Tensor convTranspose2d(const Tensor& x, const Tensor& w, const Tensor& bias, int stride, int padding) {
  return convTranspose2d(x, w, bias, Conv2dGeometry::square(stride, padding));
}

Tensor weightNorm(const Tensor& v, const Tensor& g) {
  constexpr const char* op = "weightNorm";
  cnn::requireDefined(op, v, "v");
  cnn::requireDefined(op, g, "g");
  if (v.ndim() < 1 || v.size(0) == 0)
    throw Error(fmt::format("weightNorm: v must have dimension 0, got {}", v.shapeStr()));
  const int O = cnn::toInt(v.size(0), op);
  if (g.numel() != O) {
    throw Error(fmt::format("weightNorm: g {} must have one element per output channel ({} for v {})",
                            g.shapeStr(), O, v.shapeStr()));
  }
  const int K = cnn::toInt(v.numel() / O, op);
  Tensor w = Tensor::empty(v.shape());
  Tensor norms = Tensor::empty({O});
  cnn::launchPerChannel(kFile, "weight_norm_fwd", O, v.buffer(), g.buffer(), K, w.buffer(), norms.buffer());
  if (needsGrad({v, g})) {
    record(op, {v, g}, {w}, [v, g, norms, O, K](const std::vector<Tensor>& grads) {
      const bool want_v = v.requiresGrad(), want_g = g.requiresGrad();
      GradSlot sv, sg;
      if (want_v) sv = gradSlot(v);
      if (want_g) sg = gradSlot(g);
      const cl::Buffer& dummy = norms.buffer();
      cnn::launchPerChannel(kFile, "weight_norm_bwd", O, v.buffer(), g.buffer(), norms.buffer(),
                            grads[0].buffer(), K, want_v ? 1 : 0, sv.beta, want_v ? sv.grad.buffer() : dummy,
                            want_g ? 1 : 0, sg.beta, want_g ? sg.grad.buffer() : dummy);
    });
  }
  return w;
}

}  // namespace endodepth
