// STTR-light (nets/sttr.h) and its scalar-affine op against tests/reference/gen_sttr.py, our own PyTorch
// re-implementation of the official model (checked against the official code in float64, docs/sttr.md):
// parameter names, shapes and count, the seeded initialisation (bit-identical), weight-file loading rules,
// the eval()-mode outputs and the train()-mode losses and gradients for a procedural 128 x 136 stereo pair,
// and the commands.
//
// Tolerances: eval disparity within 0.01 px of the float64 model on >= 99% of pixels; each loss
// term 1e-4 relative; each parameter's gradient (norm of the difference over the norm, on the fixture's
// fixed subset of at most 1024 elements, and the norms of the whole tensors) 1e-3 relative, or 3x the
// float32 model's own error where that is larger (its largest over three float32 runs of the reference, on
// the inputs and on inputs perturbed at float32 rounding level: the feature extractor's BatchNorms over the
// 1x1 / 2x2 pyramid-pooling maps amplify rounding noise to ~1e-3..1e-2 everywhere upstream, and one run
// samples that noise once); gradients that are zero in exact arithmetic (the conv-transpose biases before
// BatchNorm, the unused final LayerNorm) stay below 1e-6 of the global gradient norm.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "data/image_io.h"
#include "data/io_depth.h"
#include "loss/sttr_loss.h"
#include "nets/checkpoint.h"
#include "nets/sttr.h"
#include "runtime/autograd.h"
#include "runtime/error.h"
#include "runtime/ops_scalar_affine.h"
#include "runtime/optim.h"
#include "runtime/safetensors.h"
#include "tests/support/cli_run.h"
#include "tests/support/fixtures.h"
#include "tests/support/gradcheck.h"

#ifndef ENDODEPTH_BINARY
#define ENDODEPTH_BINARY "endodepth"
#endif

namespace endodepth {
namespace {

constexpr const char* kFix = "sttr.safetensors";
constexpr std::uint64_t kSeed = 7;

const HostTensor& fix(const std::string& name) {
  return testing::fixture(kFix).at(name);
}
std::vector<float> fixValues(const std::string& name) {
  return fix(name).toFloat();
}
double fixScalar(const std::string& name) {
  return fix(name).toDouble().at(0);
}

struct Pair {
  Tensor left, right, gt, occ, occ_right;
  int H = 0, W = 0;
};

Pair fixturePair() {
  Pair p;
  const HostTensor& l = fix("left");
  p.H = static_cast<int>(l.shape[0]);
  p.W = static_cast<int>(l.shape[1]);
  p.left = nets::sttrNormalizeImages({l.data}, p.H, p.W);
  p.right = nets::sttrNormalizeImages({fix("right").data}, p.H, p.W);
  p.gt = Tensor::fromHost(fixValues("gt_disp"), {1, p.H, p.W});
  p.occ = Tensor::fromHost(fixValues("occ"), {1, p.H, p.W});
  p.occ_right = Tensor::fromHost(fixValues("occ_right"), {1, p.H, p.W});
  return p;
}

std::unique_ptr<nets::SttrLight> seededModel() {
  nets::Initializer init(kSeed);
  auto m = std::make_unique<nets::SttrLight>(init);
  nets::initSttrWeights(*m, kSeed);
  return m;
}

double norm(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x * x;
  return std::sqrt(s);
}

// The context adjustment layer's normalisation op (runtime/ops_scalar_affine.h): forward and gradient checks
// in x and both scalars (the project's 1e-3 tolerance; NaN-poisoned gradient buffers, accumulation).
TEST(ScalarAffine, GradientChecks) {
  using testing::GradInput;
  const Shape xs{2, 1, 5, 67};
  const std::size_t n = 2 * 5 * 67;
  for (int mode = 0; mode < 2; ++mode) {
    std::vector<GradInput> in{{xs, testing::randomValues(n, -3, 5, 11)}, {{}, {0.7}}, {{}, {1.9}}};
    EXPECT_TRUE(testing::gradCheck(
        mode == 0 ? "scalarNormalize" : "scalarDenormalize",
        [mode](const std::vector<Tensor>& t) {
          return mode == 0 ? scalarNormalize(t[0], t[1], t[2]) : scalarDenormalize(t[0], t[1], t[2]);
        },
        [mode](const std::vector<std::vector<double>>& v) {
          std::vector<double> y(v[0].size());
          for (std::size_t i = 0; i < y.size(); ++i) {
            y[i] = mode == 0 ? (v[0][i] - v[1][0]) / v[2][0] : v[0][i] * v[2][0] + v[1][0];
          }
          return y;
        },
        in));
  }
  EXPECT_THROW(scalarNormalize(Tensor::zeros({3}), Tensor::zeros({2}), Tensor::zeros({})), Error);
}

TEST(SttrModel, OfficialNamesShapesAndCount) {
  nets::Initializer init(1);
  nets::SttrLight m(init);
  EXPECT_EQ(m.parameterCount(), nets::kSttrParameterCount);
  EXPECT_EQ(m.namedParameters().size(), 292u);
  EXPECT_EQ(m.batchNormNames().size(), 45u);
  const auto sd = m.stateDict();
  // A few names and shapes that reimplementations get wrong.
  EXPECT_EQ(sd.at("backbone.in_conv.6.weight").shape(), (Shape{32, 16, 3, 3}));
  EXPECT_EQ(sd.at("backbone.resblock_1.0.downsample.0.weight").shape(), (Shape{64, 32, 1, 1}));
  EXPECT_EQ(sd.at("backbone.branch4.1.weight").shape(), (Shape{32, 128, 1, 1}));
  EXPECT_EQ(sd.at("tokenizer.dense_block.0.denselayer4.norm1.weight").shape(), (Shape{240}));
  EXPECT_EQ(sd.at("tokenizer.up.1.convTrans.weight").shape(), (Shape{64, 64, 3, 3}));
  EXPECT_EQ(sd.at("transformer.cross_attn_layers.5.cross_attn.in_proj_weight").shape(), (Shape{384, 128}));
  EXPECT_EQ(sd.at("transformer.norm.weight").shape(), (Shape{128}));
  EXPECT_EQ(sd.at("regression_head.phi").shape(), (Shape{}));
  EXPECT_EQ(sd.at("regression_head.cal.layers.7.module.0.weight_g").shape(), (Shape{64, 1, 1, 1}));
  EXPECT_EQ(sd.at("regression_head.cal.layers.7.module.0.weight_v").shape(), (Shape{64, 17, 3, 3}));
  EXPECT_EQ(sd.at("regression_head.cal.occ_head.6.weight").shape(), (Shape{1, 16, 3, 3}));
}

TEST(SttrModel, SeededInitialisationMatchesReference) {
  auto m = seededModel();
  for (const auto& [name, t] : m->namedParameters()) {
    const std::vector<float> ref = fixValues("init/" + name);
    const std::vector<float> v = t.toHost();
    for (std::size_t i = 0; i < ref.size(); ++i) ASSERT_EQ(v[i], ref[i]) << name << "[" << i << "]";
  }
}

TEST(SttrModel, WeightFilesRoundTripAndRejectMismatches) {
  const auto dir = std::filesystem::temp_directory_path() / ("sttr_weights_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  auto m = seededModel();
  const auto path = dir / "w.safetensors";
  nets::saveSttrWeights(*m, path);
  SafetensorsFile f = readSafetensors(path);
  ASSERT_TRUE(f.contains("backbone.in_conv.1.num_batches_tracked"));
  EXPECT_EQ(f.at("backbone.in_conv.1.num_batches_tracked").dtype, "I64");
  nets::Initializer init(3);
  nets::SttrLight other(init);
  nets::loadSttrWeights(other, path);
  EXPECT_EQ(other.stateDict().at("tokenizer.up.0.convTrans.weight").toHost(),
            m->stateDict().at("tokenizer.up.0.convTrans.weight").toHost());
  // Missing, unexpected (including a num_batches_tracked that belongs to no BatchNorm) and mis-shaped
  // tensors.
  auto expectError = [&](SafetensorsFile g, const std::vector<std::string>& words) {
    const auto p = dir / "bad.safetensors";
    writeSafetensors(p, g);
    try {
      nets::loadSttrWeights(other, p);
      ADD_FAILURE() << "no error";
    } catch (const Error& e) {
      for (const auto& w : words) EXPECT_NE(std::string(e.what()).find(w), std::string::npos) << e.what();
    }
  };
  SafetensorsFile g = f;
  g.tensors.erase("regression_head.phi");
  g.tensors.emplace("transformer.norm.num_batches_tracked", f.at("backbone.in_conv.1.num_batches_tracked"));
  g.tensors["backbone.in_conv.0.weight"] = HostTensor::fromFloat(std::vector<float>(16 * 3 * 9), {16, 3, 9});
  expectError(g, {"missing", "regression_head.phi", "unexpected", "transformer.norm.num_batches_tracked",
                  "wrong shape", "backbone.in_conv.0.weight"});
  // Without the buffers (e.g. a file written by another tool) the weights load too.
  SafetensorsFile h = f;
  for (const auto& bn : m->batchNormNames()) h.tensors.erase(bn + ".num_batches_tracked");
  const auto p2 = dir / "nobuf.safetensors";
  writeSafetensors(p2, h);
  EXPECT_NO_THROW(nets::loadSttrWeights(other, p2));
  std::filesystem::remove_all(dir);
}

TEST(SttrModel, RejectsBadSizes) {
  EXPECT_THROW(nets::checkSttrInputSize(128, 120, 128, 120), Error);
  EXPECT_THROW(nets::checkSttrInputSize(128, 128, 128, 136), Error);
  EXPECT_NO_THROW(nets::checkSttrInputSize(128, 131, 128, 131));
}

TEST(SttrParity, EvalOutputsMatchFloat64Reference) {
  auto m = seededModel();
  m->eval();
  const Pair p = fixturePair();
  NoGradGuard ng;
  const nets::SttrOutput out = m->forward(p.left, p.right);
  const std::vector<float> d = out.disp.toHost(), o = out.occ.toHost();
  const std::vector<float> dr = fixValues("eval/disp"), orf = fixValues("eval/occ");
  ASSERT_EQ(d.size(), dr.size());
  std::size_t within = 0, occ_within = 0;
  double worst = 0;
  for (std::size_t i = 0; i < d.size(); ++i) {
    const double e = std::fabs(double(d[i]) - dr[i]);
    within += e <= 0.01;
    worst = std::max(worst, e);
    occ_within += std::fabs(double(o[i]) - orf[i]) <= 1e-3;
  }
  const double share = double(within) / d.size(), occ_share = double(occ_within) / d.size();
  std::printf(
      "eval disparity: %.4f%% of pixels within 0.01 px (worst %.3g px); occlusion within 1e-3: %.4f%%\n",
      100 * share, worst, 100 * occ_share);
  EXPECT_GE(share, 0.99);
  EXPECT_GE(occ_share, 0.99);
  // low-res outputs
  const std::vector<float> dl = out.disp_low.toHost(), dlr = fixValues("eval/disp_low");
  std::size_t low_within = 0;
  for (std::size_t i = 0; i < dl.size(); ++i) low_within += std::fabs(double(dl[i]) - dlr[i]) <= 0.01;
  EXPECT_GE(double(low_within) / dl.size(), 0.99);
}

TEST(SttrParity, TrainLossesAndGradientsMatchFloat64Reference) {
  auto m = seededModel();
  m->train();
  const Pair p = fixturePair();
  const nets::SttrOutput out = m->forward(p.left, p.right, p.occ);
  SttrLossInputs in{out.attn_ot, out.disp_low, out.disp, out.occ, p.gt, p.occ, p.occ_right};
  const SttrLosses l = sttrLosses(in);
  l.total.backward();
  const std::pair<const char*, const Tensor*> terms[5] = {
      {"rr", &l.rr}, {"l1_raw", &l.l1_raw}, {"l1", &l.l1}, {"occ_be", &l.occ_be}, {"aggregated", &l.total}};
  for (const auto& [name, t] : terms) {
    const double ref = fixScalar(std::string("loss/") + name), v = t->item();
    std::printf("loss %-10s ours %.9g reference %.9g rel %.2e\n", name, v, ref,
                std::fabs(v - ref) / std::fabs(ref));
    EXPECT_LE(std::fabs(v - ref), 1e-4 * std::fabs(ref)) << name;
  }
  double global = 0;
  for (const auto& [name, t] : m->namedParameters()) global += std::pow(fixScalar("gradnorm/" + name), 2);
  global = std::sqrt(global);
  double worst = 0, worst_ratio = 0;
  std::string worst_name, worst_ratio_name;
  int checked = 0, zeros = 0;
  for (const auto& [name, t] : m->namedParameters()) {
    const Tensor g = t.grad();
    const std::vector<float> gv = g.defined() ? g.toHost() : std::vector<float>(t.numel(), 0.0f);
    const double ref_norm = fixScalar("gradnorm/" + name);
    std::vector<double> full(gv.begin(), gv.end());
    if (ref_norm < 1e-12 * global) {  // zero in exact arithmetic
      ++zeros;
      EXPECT_LE(norm(full), 1e-6 * global) << name << ": gradient should be ~0";
      continue;
    }
    ++checked;
    const std::vector<float> ref = fixValues("grad/" + name);
    const std::size_t n = gv.size(), k = ref.size();
    std::vector<double> diff(k), refd(ref.begin(), ref.end());
    for (std::size_t i = 0; i < k; ++i) diff[i] = gv[(i * n) / k] - double(ref[i]);
    const double rel = norm(diff) / norm(refd);
    const double rel_norm = std::fabs(norm(full) - ref_norm) / ref_norm;
    const double tol = std::max(1e-3, 3.0 * fixScalar("err32max/" + name));
    EXPECT_LE(rel, tol) << name << " (float32 model's own error " << fixScalar("err32/" + name) << ", up to "
                        << fixScalar("err32max/" + name) << " on inputs perturbed at float32 rounding level)";
    EXPECT_LE(rel_norm, tol) << name << ": norm";
    if (rel > worst) worst = rel, worst_name = name;
    if (rel / tol > worst_ratio) worst_ratio = rel / tol, worst_ratio_name = name;
  }
  std::printf(
      "gradients: %d tensors checked, %d exactly-zero ones ~0; worst rel error %.2e (%s); worst error / "
      "tolerance %.2f (%s); global norm %.4g\n",
      checked, zeros, worst, worst_name.c_str(), worst_ratio, worst_ratio_name.c_str(), global);
}

// --- the commands ------------------------------------------------------------------------------------------

using RunResult = testing::CliResult;

// stdout (the JSON) and stderr apart.
RunResult runCli(const std::string& args, const std::filesystem::path& /*dir*/) {
  return testing::runCli(ENDODEPTH_BINARY, args, "", true);
}

// export-weights: a training checkpoint (weights + AdamW moments + train state) becomes a plain weight file with
// the same parameter bits, the BatchNorm buffers of the official state_dict, no optimizer state, and the step.
TEST(SttrCli, ExportWeightsTurnsACheckpointIntoAWeightFile) {
  const auto dir = std::filesystem::temp_directory_path() / ("sttr_export_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  nets::Initializer init(5);
  nets::SttrLight model(init);
  nets::initSttrWeights(model, 5);
  AdamW opt(model.parameters(), AdamWOptions{});
  nets::TrainState st;
  st.step = 42;
  nets::saveCheckpoint(dir / "ckpt.safetensors", model, opt, st);
  const std::string d = dir.string() + "/";
  RunResult r = runCli("export-weights --in " + d + "ckpt.safetensors --out " + d + "w.safetensors", dir);
  ASSERT_EQ(r.status, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["parameters"], nets::kSttrParameterCount);
  EXPECT_EQ(j["train_step"], "42");
  const SafetensorsFile ckpt = readSafetensors(dir / "ckpt.safetensors");
  const SafetensorsFile w = readSafetensors(dir / "w.safetensors");
  EXPECT_EQ(w.metadata.at("train.step"), "42");
  EXPECT_EQ(w.metadata.at("exported_from"), "ckpt.safetensors");
  EXPECT_EQ(w.tensors.size(), 337u) << "292 parameters + 45 num_batches_tracked, as the official state_dict";
  std::size_t params = 0;
  for (const auto& [name, t] : w.tensors) {
    EXPECT_EQ(name.rfind("__optim__", 0), std::string::npos) << name;
    if (name.ends_with("num_batches_tracked")) continue;
    ++params;
    ASSERT_TRUE(ckpt.tensors.count(name)) << name;
    EXPECT_EQ(t.shape, ckpt.tensors.at(name).shape) << name;
    EXPECT_EQ(t.data, ckpt.tensors.at(name).data) << name << ": not the checkpoint's bits";
  }
  EXPECT_EQ(params, 292u);
  // the file is a weight file: it loads, and is not mistaken for a checkpoint to resume
  EXPECT_NO_THROW(nets::loadSttrModel(dir / "w.safetensors"));
  EXPECT_LT(std::filesystem::file_size(dir / "w.safetensors"),
            std::filesystem::file_size(dir / "ckpt.safetensors"));
  // a corrupt checkpoint is refused, naming it, and nothing is written
  std::string bytes = testing::readFileBytes(dir / "ckpt.safetensors");
  bytes[bytes.size() - 7] ^= 0x10;
  { std::ofstream(dir / "bad.safetensors", std::ios::binary) << bytes; }
  r = runCli("export-weights --in " + d + "bad.safetensors --out " + d + "w2.safetensors", dir);
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.err.find("bad.safetensors"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("checksum mismatch"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "w2.safetensors"));
  std::filesystem::remove_all(dir);
}

TEST(SttrCli, InitWeightsInferAndGradMatchTheReference) {
  const auto dir = std::filesystem::temp_directory_path() / ("sttr_cli_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const HostTensor& l = fix("left");
  const int H = static_cast<int>(l.shape[0]), W = static_cast<int>(l.shape[1]);
  auto rgb = [&](const std::string& name) {
    cv::Mat m(H, W, CV_8UC3);
    std::memcpy(m.data, fix(name).data.data(), fix(name).data.size());
    return m;
  };
  auto mask = [&](const std::string& name) {
    cv::Mat m(H, W, CV_8UC1);
    const auto& d = fix(name).data;
    for (int i = 0; i < H * W; ++i) m.data[i] = d[i] ? 255 : 0;
    return m;
  };
  data::writeImage8(dir / "left.png", rgb("left"));
  data::writeImage8(dir / "right.png", rgb("right"));
  data::writeImage8(dir / "occ.png", mask("occ"));
  data::writeImage8(dir / "occr.png", mask("occ_right"));
  cv::Mat gt(H, W, CV_32FC1);
  const std::vector<float> g = fixValues("gt_disp");
  std::memcpy(gt.data, g.data(), g.size() * sizeof(float));
  data::writePfm(dir / "gt.pfm", gt);
  const std::string d = dir.string() + "/";
  RunResult r = runCli("init-weights --model sttr-light --seed 7 --out " + d + "w.safetensors", dir);
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(nlohmann::json::parse(r.out)["parameters"], nets::kSttrParameterCount);

  r = runCli("infer --model sttr-light --weights " + d + "w.safetensors --left " + d + "left.png --right " +
                 d + "right.png --out " + d + "inf",
             dir);
  ASSERT_EQ(r.status, 0) << r.err;
  const cv::Mat disp = data::readPfm(dir / "inf" / "disparity.pfm");
  const std::vector<float> ref = fixValues("eval/disp");
  std::size_t within = 0;
  for (int i = 0; i < H * W; ++i) within += std::fabs(disp.ptr<float>()[i] - ref[i]) <= 0.01f;
  EXPECT_GE(double(within) / (H * W), 0.99);
  EXPECT_TRUE(std::filesystem::exists(dir / "inf" / "occlusion.pfm"));
  // --memory-budget: a budget below what the pair needs unchunked runs the transformer in chunks and the context
  // adjustment layer in tiles, with the same bits; a malformed size names the flag.
  EXPECT_EQ(nlohmann::json::parse(r.out)["transformer_chunks"], 1) << r.out;
  r = runCli("infer --weights " + d + "w.safetensors --left " + d + "left.png --right " + d +
                 "right.png --out " + d + "inf_chunked --memory-budget 40M",
             dir);
  ASSERT_EQ(r.status, 0) << r.err;
  const auto jc = nlohmann::json::parse(r.out);
  EXPECT_EQ(jc["memory_budget_bytes"], 40u << 20) << r.out;
  EXPECT_GT(jc["transformer_chunks"].get<int>(), 1) << r.out;
  EXPECT_GT(jc["cal_tiles"].get<int>(), 1) << r.out;
  for (const char* f : {"disparity.pfm", "occlusion.pfm"}) {
    EXPECT_EQ(testing::readFileBytes(dir / "inf_chunked" / f), testing::readFileBytes(dir / "inf" / f)) << f;
  }
  r = runCli("infer --weights " + d + "w.safetensors --left " + d + "left.png --right " + d +
                 "right.png --out " + d + "inf_bad --memory-budget 2X",
             dir);
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.err.find("--memory-budget '2X': unknown unit"), std::string::npos) << r.err;

  // The specularity stage runs on both views before matching; a network without weights is an error.
  r = runCli("infer --model sttr-light --weights " + d + "w.safetensors --left " + d + "left.png --right " +
                 d + "right.png --out " + d + "inf_spec --despecular classical",
             dir);
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(nlohmann::json::parse(r.out)["despecular"], "classical");
  EXPECT_TRUE(std::filesystem::exists(dir / "inf_spec" / "disparity.pfm"));
  r = runCli("infer --model sttr-light --weights " + d + "w.safetensors --left " + d + "left.png --right " +
                 d + "right.png --out " + d + "inf_net --despecular net --despecular-weights " + d +
                 "nope.safetensors",
             dir);
  EXPECT_NE(r.status, 0);
  EXPECT_NE(r.err.find("nope.safetensors"), std::string::npos) << r.err;

  // --scale: the network runs on the resized pair, the maps come back at the input size; below 128 px it is
  // an error naming the flag
  r = runCli("infer --weights " + d + "w.safetensors --left " + d + "left.png --right " + d +
                 "right.png --out " + d + "inf_s --scale 1.5 --fill-occluded",
             dir);
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(nlohmann::json::parse(r.out)["scale"], 1.5);
  EXPECT_EQ(nlohmann::json::parse(r.out)["fill_occluded"], true);
  const cv::Mat disp_s = data::readPfm(dir / "inf_s" / "disparity.pfm");
  EXPECT_EQ(disp_s.size(), disp.size());
  EXPECT_TRUE(cv::checkRange(disp_s));
  r = runCli("infer --weights " + d + "w.safetensors --left " + d + "left.png --right " + d +
                 "right.png --out " + d + "inf_s2 --scale 0.5",
             dir);
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.err.find("--scale 0.5"), std::string::npos) << r.err;
  // without --weights: the shipped model (models/sttr-light-endo.safetensors)
  r = runCli("infer --left " + d + "left.png --right " + d + "right.png --out " + d + "inf_shipped", dir);
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_NE(
      nlohmann::json::parse(r.out)["weights"].get<std::string>().find("models/sttr-light-endo.safetensors"),
      std::string::npos)
      << r.out;
  EXPECT_TRUE(cv::checkRange(data::readPfm(dir / "inf_shipped" / "disparity.pfm")));
  // the classical baseline through the same command: a disparity, no occlusion, no weights
  r = runCli("infer --model sgbm --left " + d + "left.png --right " + d + "right.png --out " + d + "inf_sgbm",
             dir);
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_FALSE(nlohmann::json::parse(r.out).contains("weights")) << r.out;
  const cv::Mat disp_sgbm = data::readPfm(dir / "inf_sgbm" / "disparity.pfm");
  EXPECT_EQ(disp_sgbm.size(), disp.size());
  EXPECT_TRUE(cv::checkRange(disp_sgbm));
  EXPECT_FALSE(std::filesystem::exists(dir / "inf_sgbm" / "occlusion.pfm"));

  r = runCli("grad --model sttr-light --weights " + d + "w.safetensors --left " + d + "left.png --right " +
                 d + "right.png --disparity " + d + "gt.pfm --occlusion " + d + "occ.png --occlusion-right " +
                 d + "occr.png --out " + d + "g.safetensors",
             dir);
  ASSERT_EQ(r.status, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  for (const char* k : {"rr", "l1_raw", "l1", "occ_be", "aggregated"}) {
    const double ref_l = fixScalar(std::string("loss/") + k);
    EXPECT_LE(std::fabs(j[k].get<double>() - ref_l), 1e-4 * std::fabs(ref_l)) << k;
  }
  const SafetensorsFile gf = readSafetensors(dir / "g.safetensors");
  EXPECT_EQ(gf.tensors.size(), 292u);
  const std::vector<float> gphi = gf.at("regression_head.phi").toFloat(),
                           rphi = fixValues("grad/regression_head.phi");
  EXPECT_NEAR(gphi[0], rphi[0], 1e-3 * std::fabs(rphi[0]));

  // bad input: sizes, model name
  data::writeImage8(dir / "small.png", cv::Mat(100, 120, CV_8UC3, cv::Scalar(1, 2, 3)));
  r = runCli("infer --model sttr-light --weights " + d + "w.safetensors --left " + d + "left.png --right " +
                 d + "small.png --out " + d + "x",
             dir);
  EXPECT_NE(r.status, 0);
  EXPECT_NE(r.err.find("same size"), std::string::npos) << r.err;
  r = runCli("infer --model sttr-light --weights " + d + "w.safetensors --left " + d + "small.png --right " +
                 d + "small.png --out " + d + "x",
             dir);
  EXPECT_NE(r.status, 0);
  EXPECT_NE(r.err.find("at least 128x128"), std::string::npos) << r.err;
  r = runCli("infer --model sttr --weights " + d + "w.safetensors --left " + d + "left.png --right " + d +
                 "right.png --out " + d + "x",
             dir);
  EXPECT_NE(r.status, 0);
  EXPECT_NE(r.err.find("unknown model"), std::string::npos) << r.err;
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace endodepth
