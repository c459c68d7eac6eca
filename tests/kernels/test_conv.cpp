// conv2d, conv-transpose2d (+ centre crop) and weight norm: forward against a double host reference,
// finite-difference gradient checks (gradcheck.h) and PyTorch references (gen_cnn.py).
// Tolerances: forward 1e-5 relative + 1e-5 absolute against double (sums of up to ~100 fp32 products);
// gradients 1e-3 relative per element (+ 1e-4 of the largest, gradcheck.h); PyTorch (float64): 1e-4 relative
// + 1e-5 of the largest magnitude.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "runtime/ops.h"
#include "runtime/ops_conv.h"
#include "runtime/ops_tensor.h"
#include "tests/kernels/cnn_fixture.h"
#include "tests/support/gradcheck.h"
#include "tests/support/scoped_env.h"

namespace endodepth {
namespace {

using testing::GradInput;
using testing::randomValues;

struct ConvCase {
  int N, Cin, H, W, Cout, kh, kw, sh, sw, ph, pw;
  bool bias;
};

int outSize(int in, int k, int s, int p) {
  return (in + 2 * p - k) / s + 1;
}

// Direct convolution in double.
std::vector<double> refConv(const ConvCase& c, const std::vector<double>& x, const std::vector<double>& w,
                            const std::vector<double>* b) {
  const int Ho = outSize(c.H, c.kh, c.sh, c.ph), Wo = outSize(c.W, c.kw, c.sw, c.pw);
  std::vector<double> y(static_cast<std::size_t>(c.N) * c.Cout * Ho * Wo);
  for (int n = 0; n < c.N; ++n)
    for (int o = 0; o < c.Cout; ++o)
      for (int oy = 0; oy < Ho; ++oy)
        for (int ox = 0; ox < Wo; ++ox) {
          double acc = b ? (*b)[static_cast<std::size_t>(o)] : 0.0;
          for (int ci = 0; ci < c.Cin; ++ci)
            for (int ky = 0; ky < c.kh; ++ky)
              for (int kx = 0; kx < c.kw; ++kx) {
                const int iy = oy * c.sh - c.ph + ky, ix = ox * c.sw - c.pw + kx;
                if (iy < 0 || iy >= c.H || ix < 0 || ix >= c.W) continue;
                acc += x[static_cast<std::size_t>(((n * c.Cin + ci) * c.H + iy) * c.W + ix)] *
                       w[static_cast<std::size_t>(((o * c.Cin + ci) * c.kh + ky) * c.kw + kx)];
              }
          y[static_cast<std::size_t>(((n * c.Cout + o) * Ho + oy) * Wo + ox)] = acc;
        }
  return y;
}

// Direct transposed convolution (scatter) in double; w is [Cin, Cout, kh, kw].
std::vector<double> refConvT(const ConvCase& c, const std::vector<double>& x, const std::vector<double>& w,
                             const std::vector<double>* b) {
  const int Ho = (c.H - 1) * c.sh - 2 * c.ph + c.kh, Wo = (c.W - 1) * c.sw - 2 * c.pw + c.kw;
  std::vector<double> y(static_cast<std::size_t>(c.N) * c.Cout * Ho * Wo, 0.0);
  for (int n = 0; n < c.N; ++n) {
    for (int o = 0; o < c.Cout; ++o)
      for (int i = 0; i < Ho * Wo; ++i)
        y[static_cast<std::size_t>((n * c.Cout + o) * Ho * Wo + i)] =
            b ? (*b)[static_cast<std::size_t>(o)] : 0.0;
    for (int ci = 0; ci < c.Cin; ++ci)
      for (int iy = 0; iy < c.H; ++iy)
        for (int ix = 0; ix < c.W; ++ix) {
          const double xv = x[static_cast<std::size_t>(((n * c.Cin + ci) * c.H + iy) * c.W + ix)];
          for (int o = 0; o < c.Cout; ++o)
            for (int ky = 0; ky < c.kh; ++ky)
              for (int kx = 0; kx < c.kw; ++kx) {
                const int oy = iy * c.sh - c.ph + ky, ox = ix * c.sw - c.pw + kx;
                if (oy < 0 || oy >= Ho || ox < 0 || ox >= Wo) continue;
                y[static_cast<std::size_t>(((n * c.Cout + o) * Ho + oy) * Wo + ox)] +=
                    xv * w[static_cast<std::size_t>(((ci * c.Cout + o) * c.kh + ky) * c.kw + kx)];
              }
        }
  }
  return y;
}

std::string caseName(const ::testing::TestParamInfo<ConvCase>& p) {
  const ConvCase& c = p.param;
  return "n" + std::to_string(c.N) + "c" + std::to_string(c.Cin) + "_" + std::to_string(c.H) + "x" +
         std::to_string(c.W) + "_k" + std::to_string(c.kh) + "x" + std::to_string(c.kw) + "s" +
         std::to_string(c.sh) + std::to_string(c.sw) + "p" + std::to_string(c.ph) + std::to_string(c.pw) +
         (c.bias ? "_bias" : "");
}

std::vector<GradInput> convInputs(const ConvCase& c, bool transpose, std::uint32_t seed) {
  const Shape xs{c.N, c.Cin, c.H, c.W};
  const Shape ws = transpose ? Shape{c.Cin, c.Cout, c.kh, c.kw} : Shape{c.Cout, c.Cin, c.kh, c.kw};
  std::vector<GradInput> in{
      GradInput{xs, randomValues(static_cast<std::size_t>(shapeNumel(xs)), -1, 1, seed)},
      GradInput{ws, randomValues(static_cast<std::size_t>(shapeNumel(ws)), -1, 1, seed + 1)}};
  if (c.bias)
    in.push_back(GradInput{{c.Cout}, randomValues(static_cast<std::size_t>(c.Cout), -1, 1, seed + 2)});
  return in;
}

const testing::GradCheckOptions kConvOpts{.fwd_rtol = 1e-5, .fwd_atol = 1e-5};
// With two different contributions a, b to one gradient, the second backward adds (a + b) + a + b, which is
// not bit-for-bit 2 (a + b): the exact-doubling check only applies to single-contribution graphs.
const testing::GradCheckOptions kNoExactTwice{.fwd_rtol = 1e-5, .fwd_atol = 1e-5, .check_accumulate = false};

class Conv2dGrad : public ::testing::TestWithParam<ConvCase> {};

TEST_P(Conv2dGrad, ForwardAndGradients) {
  const ConvCase c = GetParam();
  const Conv2dGeometry geo{c.sh, c.sw, c.ph, c.pw};
  EXPECT_TRUE(testing::gradCheck(
      "conv2d",
      [&](const std::vector<Tensor>& t) { return conv2d(t[0], t[1], c.bias ? t[2] : Tensor(), geo); },
      [&](const auto& in) { return refConv(c, in[0], in[1], c.bias ? &in[2] : nullptr); },
      convInputs(c, false, 31), kConvOpts));
}

INSTANTIATE_TEST_SUITE_P(Shapes, Conv2dGrad,
                         ::testing::Values(ConvCase{2, 3, 9, 11, 4, 3, 3, 1, 1, 1, 1, true},   // 3x3 same
                                           ConvCase{2, 3, 9, 11, 4, 3, 3, 2, 2, 1, 1, false},  // 3x3 stride 2
                                           ConvCase{2, 2, 10, 7, 3, 4, 4, 2, 2, 1, 1, true},   // U-Net 4x4 s2
                                           ConvCase{2, 5, 7, 9, 3, 1, 1, 2, 2, 0, 0, false},   // 1x1 stride 2
                                           ConvCase{2, 5, 7, 6, 3, 1, 1, 1, 1, 0, 0,
                                                    true},  // 1x1 (no im2col)
                                           ConvCase{1, 2, 6, 8, 3, 3, 2, 1, 2, 0, 1, true}),  // non-square
                         caseName);

// The stride-1, kernel-width-3 convolutions under both conv paths (runtime/gemm_tuning.h, ENDODEPTH_CONV):
// "direct" (kernels/conv_direct.cl: the CPU default) and "gemm" (im2col + GEMM: the GPU default), whatever the
// device's default. Shapes at the edges of the direct kernels' tiles (8 output channels x 32 pixels, 4-row
// weight-gradient blocks): channels not multiples of 8, widths 1 past a tile, odd heights, batch 1 and 3,
// padding 0 / 1 / 2, kernel heights 1 and 5, non-square padding.
class Conv2dPathGrad : public ::testing::TestWithParam<ConvCase> {};

TEST_P(Conv2dPathGrad, ForwardAndGradients) {
  const ConvCase c = GetParam();
  const Conv2dGeometry geo{c.sh, c.sw, c.ph, c.pw};
  for (const char* variant : {"direct", "gemm"}) {
    SCOPED_TRACE(variant);
    const testing::ScopedEnv scoped("ENDODEPTH_CONV", variant);
    EXPECT_TRUE(testing::gradCheck(
        std::string("conv2d ") + variant,
        [&](const std::vector<Tensor>& t) { return conv2d(t[0], t[1], c.bias ? t[2] : Tensor(), geo); },
        [&](const auto& in) { return refConv(c, in[0], in[1], c.bias ? &in[2] : nullptr); },
        convInputs(c, false, 33), kConvOpts));
  }
}

INSTANTIATE_TEST_SUITE_P(DirectShapes, Conv2dPathGrad,
                         ::testing::Values(ConvCase{3, 9, 3, 37, 10, 3, 3, 1, 1, 1, 1, true},
                                           ConvCase{1, 8, 5, 33, 9, 3, 3, 1, 1, 1, 1, false},
                                           ConvCase{2, 3, 5, 19, 4, 3, 3, 1, 1, 2, 2, true},
                                           ConvCase{3, 2, 9, 13, 3, 3, 3, 1, 1, 0, 0, true},
                                           ConvCase{1, 3, 6, 11, 9, 5, 3, 1, 1, 2, 1, true},
                                           ConvCase{2, 4, 3, 35, 5, 1, 3, 1, 1, 0, 1, false},
                                           ConvCase{1, 1, 1, 1, 1, 3, 3, 1, 1, 1, 1, true},
                                           ConvCase{2, 2, 3, 64, 8, 3, 3, 1, 1, 1, 0, true}),
                         caseName);

// Rows of whole tiles: one 32-pixel tile, two, padding 2 and 0 (whole tiles in the forward only), kernel height 5.
INSTANTIATE_TEST_SUITE_P(WholeTileShapes, Conv2dPathGrad,
                         ::testing::Values(ConvCase{2, 3, 4, 32, 5, 3, 3, 1, 1, 1, 1, true},
                                           ConvCase{1, 2, 3, 64, 3, 3, 3, 1, 1, 1, 1, false},
                                           ConvCase{1, 3, 5, 62, 4, 3, 3, 1, 1, 2, 2, true},
                                           ConvCase{1, 2, 4, 66, 3, 3, 3, 1, 1, 0, 0, true},
                                           ConvCase{1, 2, 7, 32, 3, 5, 3, 1, 1, 2, 1, true}),
                         caseName);

// The two paths agree on a larger shape (fp32 sums of up to 2 x 17 x 70 products in different orders): forward
// and every gradient within 2e-6 of the largest magnitude (measured: forward and dx identical, dW 9.5e-7).
TEST(Conv2d, DirectMatchesGemmPath) {
  const ConvCase c{2, 20, 17, 70, 13, 3, 3, 1, 1, 1, 1, true};
  const auto in = convInputs(c, false, 97);
  std::vector<std::vector<float>> res[2];
  for (int v = 0; v < 2; ++v) {
    const testing::ScopedEnv scoped("ENDODEPTH_CONV", v == 0 ? "direct" : "gemm");
    std::vector<Tensor> t;
    for (const auto& i : in) t.push_back(Tensor::fromHost({i.values.begin(), i.values.end()}, i.shape, true));
    const Tensor y = conv2d(t[0], t[1], t[2], 1, 1);
    const auto gv = randomValues(static_cast<std::size_t>(y.numel()), -1, 1, 98);
    y.backward(Tensor::fromHost({gv.begin(), gv.end()}, y.shape()));
    res[v] = {y.toHost(), t[0].grad().toHost(), t[1].grad().toHost(), t[2].grad().toHost()};
  }
  bool any_diff = false;
  for (std::size_t k = 0; k < res[0].size(); ++k) {
    double mx = 0.0, err = 0.0;
    for (std::size_t i = 0; i < res[0][k].size(); ++i) {
      mx = std::max(mx, static_cast<double>(std::fabs(res[1][k][i])));
      err = std::max(err, static_cast<double>(std::fabs(res[0][k][i] - res[1][k][i])));
    }
    std::printf("[paths] conv2d output/grad %zu: max |direct - gemm| / max |gemm| = %.2e\n", k, err / mx);
    any_diff = any_diff || err > 0.0;
    EXPECT_LE(err, 2e-6 * mx) << "output " << k << ": max |direct - gemm| " << err << ", max |gemm| " << mx;
  }
  // The forward and the input gradient sum the same products in the same (c, ky, kx) order on both paths (the
  // same bits on PoCL); the weight gradient sums in another order, so identical results everywhere would mean
  // the path did not switch.
  EXPECT_TRUE(any_diff) << "the two paths gave the same bits everywhere: was ENDODEPTH_CONV read?";
}

// The weight gradient's tile width (CONV_DW_CO, the 4th field of ENDODEPTH_CONV) changes only how many output
// channels a work-item holds, not the order of any sum: the same bits for 1, 3 (Co = 13 is not a multiple) and
// 8 output channels per tile, forward and input gradient included.
TEST(Conv2d, WeightGradientTileWidthKeepsTheBits) {
  const ConvCase c{2, 20, 13, 70, 9, 3, 3, 1, 1, 1, 1, true};
  const auto in = convInputs(c, false, 61);
  std::vector<std::vector<float>> res[3];
  const char* variants[3] = {"direct:4x16x8x1", "direct:4x16x8x3", "direct:4x16x8x8"};
  for (int v = 0; v < 3; ++v) {
    const testing::ScopedEnv scoped("ENDODEPTH_CONV", variants[v]);
    std::vector<Tensor> t;
    for (const auto& i : in) t.push_back(Tensor::fromHost({i.values.begin(), i.values.end()}, i.shape, true));
    const Tensor y = conv2d(t[0], t[1], t[2], 1, 1);
    const auto gv = randomValues(static_cast<std::size_t>(y.numel()), -1, 1, 62);
    y.backward(Tensor::fromHost({gv.begin(), gv.end()}, y.shape()));
    res[v] = {y.toHost(), t[0].grad().toHost(), t[1].grad().toHost(), t[2].grad().toHost()};
  }
  for (int v = 1; v < 3; ++v) {
    for (std::size_t k = 0; k < res[0].size(); ++k) {
      EXPECT_EQ(res[v][k], res[0][k]) << variants[v] << " against " << variants[0] << ", output/grad " << k;
    }
  }
}

class ConvTranspose2dGrad : public ::testing::TestWithParam<ConvCase> {};

TEST_P(ConvTranspose2dGrad, ForwardAndGradients) {
  const ConvCase c = GetParam();
  const Conv2dGeometry geo{c.sh, c.sw, c.ph, c.pw};
  EXPECT_TRUE(testing::gradCheck(
      "convTranspose2d",
      [&](const std::vector<Tensor>& t) {
        return convTranspose2d(t[0], t[1], c.bias ? t[2] : Tensor(), geo);
      },
      [&](const auto& in) { return refConvT(c, in[0], in[1], c.bias ? &in[2] : nullptr); },
      convInputs(c, true, 41), kConvOpts));
}

INSTANTIATE_TEST_SUITE_P(Shapes, ConvTranspose2dGrad,
                         ::testing::Values(ConvCase{2, 3, 4, 5, 2, 3, 3, 2, 2, 0, 0, true},  // k3 s2 p0: 2n+1
                                           ConvCase{2, 3, 5, 4, 2, 4, 4, 2, 2, 1, 1, true},  // k4 s2 p1: 2n
                                           ConvCase{1, 2, 3, 5, 3, 3, 3, 1, 1, 1, 1, false}),  // k3 s1 p1
                         caseName);

// Rows longer than one 64-element work-item segment (kernels/cnn_common.h), so segment boundaries are
// crossed.
INSTANTIATE_TEST_SUITE_P(WideRows, Conv2dGrad,
                         ::testing::Values(ConvCase{1, 2, 3, 131, 2, 3, 3, 1, 1, 1, 1, true},
                                           ConvCase{2, 1, 4, 133, 2, 4, 4, 2, 2, 1, 1, false},
                                           ConvCase{1, 2, 5, 140, 2, 3, 3, 2, 2, 1, 1, true}),
                         caseName);
INSTANTIATE_TEST_SUITE_P(WideRows, ConvTranspose2dGrad,
                         ::testing::Values(ConvCase{1, 2, 2, 67, 2, 3, 3, 2, 2, 0, 0, true},
                                           ConvCase{2, 1, 2, 70, 2, 4, 4, 2, 2, 1, 1, false}),
                         caseName);

TEST(Conv2d, RepeatedRunsAreBitwiseIdentical) {
  const ConvCase c{2, 3, 7, 71, 4, 3, 3, 2, 2, 1, 1, true};
  const auto in = convInputs(c, false, 91);
  std::vector<std::vector<float>> first;
  for (int run = 0; run < 2; ++run) {
    std::vector<Tensor> t;
    for (const auto& i : in) t.push_back(Tensor::fromHost({i.values.begin(), i.values.end()}, i.shape, true));
    const Tensor y = convTranspose2d(conv2d(t[0], t[1], t[2], 2, 1), t[1].detach(), {}, 2, 0);
    y.backward(Tensor::full(y.shape(), 0.5f));
    std::vector<std::vector<float>> now{y.toHost(), t[0].grad().toHost(), t[1].grad().toHost(),
                                        t[2].grad().toHost()};
    if (run == 0) {
      first = now;
    } else {
      for (std::size_t k = 0; k < now.size(); ++k)
        EXPECT_TRUE(testing::bitwiseEqual(now[k], first[k], "run 2"));
    }
  }
}

// conv2dRelu is relu(conv2d) bit for bit, forward and the three gradients (accumulated twice), on both paths (the
// direct 3x3 stride-1 kernels and im2col + GEMM) and for a strided convolution (always the GEMM path).
TEST(Conv2dRelu, EqualsConvThenReluBitForBit) {
  const ConvCase c{2, 3, 9, 37, 5, 3, 3, 1, 1, 1, 1, true};
  const auto in = convInputs(c, false, 93);
  for (const char* variant : {"direct", "gemm"}) {
    const testing::ScopedEnv scoped("ENDODEPTH_CONV", variant);
    for (const int stride : {1, 2}) {
      std::vector<std::vector<float>> res[2];
      for (int fused = 0; fused < 2; ++fused) {
        std::vector<Tensor> t;
        for (const auto& i : in)
          t.push_back(Tensor::fromHost({i.values.begin(), i.values.end()}, i.shape, true));
        const Tensor y =
            fused ? conv2dRelu(t[0], t[1], t[2], stride, 1) : relu(conv2d(t[0], t[1], t[2], stride, 1));
        const auto gv = testing::randomValues(static_cast<std::size_t>(y.numel()), -1, 1, 94);
        const Tensor G = Tensor::fromHost({gv.begin(), gv.end()}, y.shape());
        y.backward(G);
        y.backward(G);
        res[fused] = {y.toHost(), t[0].grad().toHost(), t[1].grad().toHost(), t[2].grad().toHost()};
      }
      for (std::size_t k = 0; k < res[0].size(); ++k) {
        EXPECT_TRUE(testing::bitwiseEqual(res[1][k], res[0][k], "conv2dRelu"))
            << variant << " stride " << stride << " tensor " << k;
      }
    }
  }
}

TEST(ConvTranspose2d, CenterCropGradient) {
  // The tokenizer's up-step: 2n+1 outputs cropped to the skip's size (offset (size - target) // 2).
  const ConvCase c{2, 3, 4, 5, 2, 3, 3, 2, 2, 0, 0, true};
  const int th = 7, tw = 10;  // from 9 x 11
  EXPECT_TRUE(testing::gradCheck(
      "convTranspose2d + centerCrop2d",
      [&](const std::vector<Tensor>& t) {
        return centerCrop2d(convTranspose2d(t[0], t[1], t[2], 2, 0), th, tw);
      },
      [&](const auto& in) {
        const auto full = refConvT(c, in[0], in[1], &in[2]);
        const int Ho = 9, Wo = 11, oy = (Ho - th) / 2, ox = (Wo - tw) / 2;
        std::vector<double> y;
        for (int nc = 0; nc < c.N * c.Cout; ++nc)
          for (int yy = 0; yy < th; ++yy)
            for (int xx = 0; xx < tw; ++xx)
              y.push_back(full[static_cast<std::size_t>((nc * Ho + oy + yy) * Wo + ox + xx)]);
        return y;
      },
      convInputs(c, true, 51), kConvOpts));
}

TEST(Conv2d, SharedWeightInTwoConvolutionsAccumulates) {
  const ConvCase c{2, 3, 6, 5, 3, 3, 3, 1, 1, 1, 1, false};
  const ConvCase c2{2, 3, 6, 5, 3, 3, 3, 2, 2, 1, 1, false};
  EXPECT_TRUE(testing::gradCheck(
      "conv2d(x, w) ++ conv2d(x, w, stride 2)",
      [&](const std::vector<Tensor>& t) {
        return concat({narrow(conv2d(t[0], t[1], {}, 1, 1), 2, 0, 3), conv2d(t[0], t[1], {}, 2, 1)}, 3);
      },
      [&](const auto& in) {
        // [2, 3, 3, 5] (rows 0..2 of the stride-1 output) next to [2, 3, 3, 3] along the width.
        const auto a = refConv(c, in[0], in[1], nullptr), b = refConv(c2, in[0], in[1], nullptr);
        std::vector<double> y;
        for (int nc = 0; nc < 6; ++nc)
          for (int r = 0; r < 3; ++r) {
            for (int x = 0; x < 5; ++x) y.push_back(a[static_cast<std::size_t>((nc * 6 + r) * 5 + x)]);
            for (int x = 0; x < 3; ++x) y.push_back(b[static_cast<std::size_t>((nc * 3 + r) * 3 + x)]);
          }
        return y;
      },
      convInputs(c, false, 61), kNoExactTwice));
}

TEST(Conv2d, ShapeErrorsNameTheOp) {
  const Tensor x = Tensor::zeros({2, 3, 8, 8});
  try {
    conv2d(x, Tensor::zeros({4, 2, 3, 3}));
    FAIL() << "no error for mismatched channels";
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("conv2d"), std::string::npos) << e.what();
  }
  EXPECT_THROW(conv2d(x, Tensor::zeros({4, 3, 3, 3}), Tensor::zeros({5})), std::exception);
  EXPECT_THROW(conv2d(x, Tensor::zeros({4, 3, 9, 9})), std::exception);
  EXPECT_THROW(conv2d(Tensor::zeros({3, 8, 8}), Tensor::zeros({4, 3, 3, 3})), std::exception);
  EXPECT_THROW(convTranspose2d(x, Tensor::zeros({4, 3, 3, 3})), std::exception);
  EXPECT_THROW(weightNorm(Tensor::zeros({4, 3, 3, 3}), Tensor::zeros({3, 1, 1, 1})), std::exception);
}

// Weight norm, dim 0: w[o] = g[o] v[o] / |v[o]|.
std::vector<double> refWeightNorm(const std::vector<double>& v, const std::vector<double>& g) {
  const std::size_t O = g.size(), K = v.size() / O;
  std::vector<double> w(v.size());
  for (std::size_t o = 0; o < O; ++o) {
    double ss = 0.0;
    for (std::size_t i = 0; i < K; ++i) ss += v[o * K + i] * v[o * K + i];
    for (std::size_t i = 0; i < K; ++i) w[o * K + i] = g[o] * v[o * K + i] / std::sqrt(ss);
  }
  return w;
}

TEST(WeightNorm, GradCheck) {
  const Shape vs{5, 3, 3, 3}, gs{5, 1, 1, 1};
  EXPECT_TRUE(testing::gradCheck(
      "weightNorm", [](const std::vector<Tensor>& t) { return weightNorm(t[0], t[1]); },
      [](const auto& in) { return refWeightNorm(in[0], in[1]); },
      {GradInput{vs, randomValues(135, -1, 1, 71)}, GradInput{gs, randomValues(5, 0.5, 2, 72)}}));
  // K larger than the work-group (17 x 3 x 3 = 153 > 64), only v differentiable.
  const Shape vb{3, 17, 3, 3}, gb{3, 1, 1, 1};
  EXPECT_TRUE(testing::gradCheck(
      "weightNorm (g constant)", [](const std::vector<Tensor>& t) { return weightNorm(t[0], t[1]); },
      [](const auto& in) { return refWeightNorm(in[0], in[1]); },
      {GradInput{vb, randomValues(459, -1, 1, 73)}, GradInput{gb, randomValues(3, 0.5, 2, 74), false}}));
}

TEST(WeightNorm, FoldedIntoConvolution) {
  // The CAL's weight-normalised convolution: conv2d(x, weightNorm(v, g), b).
  const ConvCase c{2, 3, 5, 7, 4, 3, 3, 1, 1, 1, 1, true};
  EXPECT_TRUE(testing::gradCheck(
      "conv2d(x, weightNorm(v, g), b)",
      [&](const std::vector<Tensor>& t) { return conv2d(t[0], weightNorm(t[1], t[2]), t[3], 1, 1); },
      [&](const auto& in) {
        const auto w = refWeightNorm(in[1], in[2]);
        return refConv(c, in[0], w, &in[3]);
      },
      {GradInput{{2, 3, 5, 7}, randomValues(210, -1, 1, 81)},
       GradInput{{4, 3, 3, 3}, randomValues(108, -1, 1, 82)},
       GradInput{{4, 1, 1, 1}, randomValues(4, 0.5, 2, 83)}, GradInput{{4}, randomValues(4, -1, 1, 84)}},
      kConvOpts));
}

// --- PyTorch references
// ----------------------------------------------------------------------------------------------
constexpr double kTorchRtol = 1e-4, kTorchAtol = 1e-5;

// conv2d on fixture `p` (x, w, optional b, geometry [stride, pad]) against PyTorch; returns the worst relative error.
double convAgainstPyTorch(const std::string& p) {
  const auto geom = testing::fixtureValues(testing::kCnnFixture, p + ".geom");
  const int s = static_cast<int>(geom[0]), pad = static_cast<int>(geom[1]);
  const bool bias = testing::cnnHas(p + ".b");
  std::vector<std::string> names{"x", "w"};
  if (bias) names.push_back("b");
  return testing::checkAgainstPyTorch(
      p, names, [&](const auto& t) { return conv2d(t[0], t[1], bias ? t[2] : Tensor(), s, pad); }, kTorchRtol,
      kTorchAtol);
}

TEST(ConvReference, Conv2dMatchesPyTorch) {
  for (const char* name :
       {"conv_k3s1p1", "conv_k3s2p1", "conv_k4s2p1", "conv_k1s2p0", "conv_k1s1p0", "conv_k3s1p0"}) {
    RecordProperty(std::string(name) + "_max_rel_err", std::to_string(convAgainstPyTorch(name)));
  }
}

// The stride-1 3x3 fixtures (gen_cnn.py, the direct kernels' tile edges) under both conv paths.
TEST(ConvReference, Conv2dStride1BothPathsMatchPyTorch) {
  for (const char* variant : {"direct", "gemm"}) {
    const testing::ScopedEnv scoped("ENDODEPTH_CONV", variant);
    for (const char* name : {"conv_k3s1p1", "conv_k3s1p0", "conv_direct_odd", "conv_direct_n1",
                             "conv_direct_p2", "conv_direct_p0"}) {
      SCOPED_TRACE(std::string(variant) + " " + name);
      RecordProperty(std::string(variant) + "_" + name + "_max_rel_err",
                     std::to_string(convAgainstPyTorch(name)));
    }
  }
}

TEST(ConvReference, ConvTranspose2dMatchesPyTorch) {
  auto run = [](const std::string& p, int s, int pad, bool bias) {
    std::vector<std::string> names{"x", "w"};
    if (bias) names.push_back("b");
    return testing::checkAgainstPyTorch(
        p, names, [&](const auto& t) { return convTranspose2d(t[0], t[1], bias ? t[2] : Tensor(), s, pad); },
        kTorchRtol, kTorchAtol);
  };
  run("convt_k3s2p0", 2, 0, true);
  run("convt_k4s2p1", 2, 1, true);
  run("convt_k4s2p1_nobias", 2, 1, false);
  testing::checkAgainstPyTorch(
      "convt_k3s2p0_crop", {"x", "w", "b"},
      [](const auto& t) { return centerCrop2d(convTranspose2d(t[0], t[1], t[2], 2, 0), 10, 13); }, kTorchRtol,
      kTorchAtol);
}

TEST(ConvReference, WeightNormMatchesPyTorch) {
  testing::checkAgainstPyTorch(
      "weight_norm", {"v", "gain"}, [](const auto& t) { return weightNorm(t[0], t[1]); }, kTorchRtol,
      kTorchAtol);
}

}  // namespace
}  // namespace endodepth
