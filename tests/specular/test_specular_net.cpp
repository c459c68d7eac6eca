// The two-stage specularity network (specular/net.h) and the reusable stage (specular/stage.h): structure,
// gradients reaching every parameter, the final blend, weight round trips, any-size inference, and a short fit
// on synthetic pairs (data/synth.h) that must beat the untouched input inside the highlight masks.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <set>

#include "data/synth.h"
#include "runtime/error.h"
#include "runtime/optim.h"
#include "specular/classical.h"
#include "specular/net.h"
#include "specular/stage.h"

namespace endodepth {
namespace {

namespace fs = std::filesystem;
using specular::SpecularNet;
using specular::SpecularNetConfig;

const SpecularNetConfig kSmall{.base_channels = 4, .max_channels = 8, .depth = 3};

TEST(SpecularNet, StructureAndNames) {
  const SpecularNet net(3, SpecularNetConfig{});
  const auto sd = net.stateDict();
  EXPECT_TRUE(sd.count("detector.down0.conv.weight"));
  EXPECT_TRUE(sd.count("detector.down0.conv.bias"));
  EXPECT_FALSE(sd.count("detector.down1.conv.bias"));  // BatchNorm follows
  EXPECT_TRUE(sd.count("detector.down1.bn.weight"));
  EXPECT_FALSE(sd.count("detector.down4.bn.weight"));  // innermost: no BatchNorm
  EXPECT_TRUE(sd.count("remover.up0.conv.bias"));
  EXPECT_EQ(sd.at("detector.down0.conv.weight").shape(), (Shape{16, 3, 4, 4}));
  EXPECT_EQ(sd.at("remover.down0.conv.weight").shape(), (Shape{16, 4, 4, 4}));  // image + mask
  EXPECT_EQ(sd.at("remover.up0.conv.weight").shape(), (Shape{32, 3, 4, 4}));
  EXPECT_EQ(sd.at("detector.up0.conv.weight").shape(), (Shape{32, 1, 4, 4}));
  EXPECT_EQ(sd.at("detector.up4.conv.weight").shape(), (Shape{64, 64, 4, 4}));
  EXPECT_EQ(net.multiple(), 32);
  std::printf("[specular] default network: %lld parameters\n", static_cast<long long>(net.parameterCount()));
}

TEST(SpecularNet, ForwardBlendAndGradients) {
  const SpecularNet net(5, kSmall);
  const int H = 16, W = 24;
  std::vector<float> xv(2 * 3 * H * W), cv(2 * 3 * H * W), mv(2 * H * W);
  for (std::size_t i = 0; i < xv.size(); ++i) {
    xv[i] = std::sin(0.37f * static_cast<float>(i));
    cv[i] = 0.8f * std::cos(0.11f * static_cast<float>(i));
  }
  for (std::size_t i = 0; i < mv.size(); ++i) mv[i] = i % 5 == 0 ? 1.0f : 0.0f;
  const Tensor x = Tensor::fromHost(xv, {2, 3, H, W});
  const auto out = net.forward(x);
  EXPECT_EQ(out.mask.shape(), (Shape{2, 1, H, W}));
  EXPECT_EQ(out.raw.shape(), (Shape{2, 3, H, W}));
  const auto m = out.mask.toHost(), r = out.raw.toHost(), y = out.restored.toHost();
  const std::size_t plane = static_cast<std::size_t>(H) * W;
  double worst = 0;
  for (std::size_t n = 0; n < 2; ++n)
    for (std::size_t c = 0; c < 3; ++c)
      for (std::size_t i = 0; i < plane; ++i) {
        const std::size_t k = (n * 3 + c) * plane + i;
        const double e = xv[k] + m[n * plane + i] * (r[k] - xv[k]);
        worst = std::max(worst, std::fabs(e - y[k]));
        ASSERT_GT(m[n * plane + i], 0.0f);
        ASSERT_LT(m[n * plane + i], 1.0f);
      }
  EXPECT_LT(worst, 1e-5);
  const auto loss =
      specular::specularLoss(out, Tensor::fromHost(mv, {2, 1, H, W}), Tensor::fromHost(cv, {2, 3, H, W}));
  loss.total.backward();
  EXPECT_TRUE(std::isfinite(loss.total.item()));
  EXPECT_NEAR(loss.total.item(), loss.bce.item() + 10.0f * loss.l1.item(), 1e-4);
  for (const auto& [name, p] : net.namedParameters()) {
    ASSERT_TRUE(p.grad().defined()) << name;
    double s = 0;
    for (float g : p.grad().toHost()) s += std::fabs(g);
    EXPECT_GT(s, 0.0) << name;
  }
  EXPECT_THROW(net.forward(Tensor::zeros({1, 3, 12, 16})), Error);  // not a multiple of 8
  EXPECT_THROW(net.forward(Tensor::zeros({1, 4, 16, 16})), Error);
  EXPECT_THROW(specular::specularLoss(out, Tensor::zeros({2, 1, H, H}), Tensor::fromHost(cv, {2, 3, H, W})),
               Error);
}

TEST(SpecularNet, WeightsRoundTripAndErrors) {
  const fs::path dir = fs::temp_directory_path() / "endodepth_specular_net_test";
  fs::create_directories(dir);
  const SpecularNet net(7, kSmall);
  nets::saveWeights(net, dir / "w.safetensors", net.metadata());
  const auto back = specular::loadSpecularNet(dir / "w.safetensors");
  EXPECT_EQ(back->config().depth, 3);
  EXPECT_EQ(back->config().base_channels, 4);
  const auto a = net.stateDict(), b = back->stateDict();
  for (const auto& [k, t] : a) EXPECT_EQ(t.toHost(), b.at(k).toHost()) << k;
  EXPECT_THROW(specular::loadSpecularNet(dir / "missing.safetensors"), Error);
  nets::saveWeights(net, dir / "other.safetensors", {{"model", "sttr"}});
  try {
    specular::loadSpecularNet(dir / "other.safetensors");
    ADD_FAILURE() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("other.safetensors"), std::string::npos) << e.what();
  }
  fs::remove_all(dir);
}

TEST(SpecularNet, StageHandlesAnySize) {
  const SpecularNet net(9, kSmall);
  cv::Mat img(37, 51, CV_8UC3, cv::Scalar(160, 80, 70));
  cv::Mat mask;
  const cv::Mat out = specular::despecular(img, specular::DespecularMethod::Net, &net, &mask);
  EXPECT_EQ(out.size(), img.size());
  EXPECT_EQ(out.type(), CV_8UC3);
  EXPECT_EQ(mask.size(), img.size());
  EXPECT_EQ(mask.type(), CV_8UC1);
  EXPECT_THROW(specular::despecular(img, specular::DespecularMethod::Net, nullptr), Error);
  const cv::Mat same = specular::despecular(img, specular::DespecularMethod::None, nullptr, &mask);
  EXPECT_EQ(cv::norm(same, img, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::countNonZero(mask), 0);
  EXPECT_EQ(specular::parseDespecularMethod("classical"), specular::DespecularMethod::Classical);
  EXPECT_THROW(specular::parseDespecularMethod("magic"), Error);
  // no weights: the shipped network, which ENDODEPTH_MODELS can point away from
  const std::filesystem::path empty =
      std::filesystem::temp_directory_path() / ("endodepth_no_models_" + std::to_string(::getpid()));
  std::filesystem::create_directories(empty);
  ::setenv("ENDODEPTH_MODELS", empty.c_str(), 1);
  EXPECT_THROW(specular::Despecularizer(specular::DespecularMethod::Net), Error);
  ::unsetenv("ENDODEPTH_MODELS");
  std::filesystem::remove_all(empty);
}

// A short fit on two synthetic views (64x64 crops): the restored image must beat the untouched input inside the
// true highlight masks by 1 dB and the detector must reach IoU 0.3 (the input's "detection" is empty: IoU 0).
TEST(SpecularNet, ShortFitBeatsInputInsideHighlights) {
  data::SynthParams sp;
  sp.kind = data::SynthKind::Endo;
  sp.width = 96;
  sp.height = 80;
  std::vector<cv::Mat> imgs, cleans, masks;
  for (std::size_t i = 0; imgs.size() < 2 && i < 20; ++i) {
    const data::SynthPair pr = data::renderSynthPair(sp, 21, i);
    const cv::Rect r(16, 8, 64, 64);
    if (cv::countNonZero(pr.highlight_left(r)) < 80) continue;  // want visible highlights
    imgs.push_back(pr.left(r).clone());
    cleans.push_back(pr.left_clean(r).clone());
    masks.push_back(pr.highlight_left(r).clone());
  }
  ASSERT_EQ(imgs.size(), 2u);
  const Tensor x = Tensor::fromHost(specular::rgbToNetInput(imgs), {2, 3, 64, 64});
  const Tensor clean = Tensor::fromHost(specular::rgbToNetInput(cleans), {2, 3, 64, 64});
  const Tensor gt = Tensor::fromHost(specular::masksToNet(masks), {2, 1, 64, 64});
  SpecularNet net(11, SpecularNetConfig{.base_channels = 8, .max_channels = 16, .depth = 3});
  AdamW opt(net.parameters(), AdamWOptions{.lr = 3e-3f, .beta1 = 0.5f, .weight_decay = 0.0f});
  float first = 0, last = 0;
  for (int step = 0; step < 80; ++step) {
    const auto out = net.forward(x);
    const auto loss = specular::specularLoss(out, gt, clean);
    opt.zeroGrad();
    loss.total.backward();
    opt.step();
    if (step == 0) first = loss.total.item();
    if (step == 79) last = loss.total.item();
  }
  const auto out = net.forward(x);
  const auto restored = out.restored.toHost(), prob = out.mask.toHost();
  double sse_in = 0, sse_out = 0, cnt = 0, inter = 0, uni = 0;
  for (int n = 0; n < 2; ++n) {
    const cv::Mat r = specular::netOutputToRgb(restored, n, 64, 64),
                  m = specular::netProbabilityToMask(prob, n, 64, 64);
    double s = 0, c = 0;
    specular::squaredErrorInMask(imgs[static_cast<std::size_t>(n)], cleans[static_cast<std::size_t>(n)],
                                 masks[static_cast<std::size_t>(n)], s, c);
    sse_in += s;
    cnt += c;
    specular::squaredErrorInMask(r, cleans[static_cast<std::size_t>(n)], masks[static_cast<std::size_t>(n)],
                                 s, c);
    sse_out += s;
    inter += cv::countNonZero(m & masks[static_cast<std::size_t>(n)]);
    uni += cv::countNonZero(m | masks[static_cast<std::size_t>(n)]);
  }
  const double psnr_in = 10 * std::log10(65025.0 * cnt / sse_in),
               psnr_out = 10 * std::log10(65025.0 * cnt / sse_out);
  std::printf("[specular] short fit: loss %.4f -> %.4f, IoU %.3f, PSNR in masks input %.2f dB -> %.2f dB\n",
              first, last, inter / uni, psnr_in, psnr_out);
  EXPECT_LT(last, 0.5f * first);
  EXPECT_GE(inter / uni, 0.3);
  EXPECT_GE(psnr_out, psnr_in + 1.0);
}

}  // namespace
}  // namespace endodepth
