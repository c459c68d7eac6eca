// The shared STTR-light objective and prediction helpers (train/objective.h, eval/predict.h): loss-weight
// parsing, host depth conversion, batches from dataset samples, the objective's composition (STTR losses
// + w * L_OP with per-sample intrinsics) and frame metrics.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <deque>
#include <string>
#include <utility>
#include <vector>

#include "data/synth.h"
#include "eval/predict.h"
#include "runtime/autograd.h"
#include "runtime/error.h"
#include "runtime/ops_tensor.h"
#include "tests/support/scoped_env.h"
#include "train/objective.h"

namespace endodepth::train {
namespace {

data::Sample synthSample(int w, int h, std::size_t index) {
  data::SynthParams p;
  p.kind = data::SynthKind::Endo;
  p.width = w;
  p.height = h;
  p.supersample = 1;
  const data::SynthPair s = data::renderSynthPair(p, 5, index);
  data::Sample out;
  out.name = "synthetic/" + data::synthStem(index);
  out.left = s.left;
  out.right = s.right;
  out.depth_mm = s.depth_mm;
  out.disparity_px = s.disparity_px;
  out.valid = s.valid;
  out.occlusion = s.occlusion;
  out.camera = p.camera();
  return out;
}

TEST(SttrLossConfig, ParsesWeightsAndNamesBadTerms) {
  SttrLossConfig c;
  c.parseSttrWeights("rr:2,l1:0.5");
  EXPECT_EQ(c.sttr.w_rr, 2.0f);
  EXPECT_EQ(c.sttr.w_l1, 0.5f);
  EXPECT_EQ(c.sttr.w_l1_raw, 1.0f);  // unnamed terms keep their weight
  EXPECT_EQ(c.sttr.w_occ_be, 1.0f);
  EXPECT_EQ(c.sttrWeightsString(), "rr:2,l1_raw:1,l1:0.5,occ_be:1");
  auto message = [](const std::string& spec) {
    try {
      SttrLossConfig d;
      d.parseSttrWeights(spec);
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_NE(message("rr:1,foo:2").find("unknown term 'foo'"), std::string::npos);
  EXPECT_NE(message("rr").find("not name:weight"), std::string::npos);
  EXPECT_NE(message("rr:abc").find("not a number"), std::string::npos);
  EXPECT_NE(message("rr:1x").find("not a number"), std::string::npos);
  EXPECT_NE(message("l1:-1").find(">= 0"), std::string::npos);
}

TEST(SttrStep, DepthFromDisparityUsesDoffsAndTheClamp) {
  data::Camera cam;
  cam.fx = 100;
  cam.baseline_mm = 5;
  cam.doffs = 2;
  cv::Mat d = (cv::Mat_<float>(1, 4) << 8.0f, -2.0f, -1.995f, NAN);
  const cv::Mat z = eval::depthFromDisparity(d, cam);
  EXPECT_FLOAT_EQ(z.at<float>(0, 0), 50.0f);  // 100 * 5 / (8 + 2)
  EXPECT_EQ(z.at<float>(0, 1), 0.0f);         // d + doffs = 0: no depth
  EXPECT_EQ(z.at<float>(0, 2), 0.0f);         // 0.005 <= the 0.01 clamp
  EXPECT_EQ(z.at<float>(0, 3), 0.0f);         // non-finite
}

TEST(SttrStep, BatchHasTheSamplesTensorsAndRejectsBadSamples) {
  const data::Sample a = synthSample(144, 128, 0), b = synthSample(144, 128, 1);
  const SttrBatch batch = makeSttrBatch({a, b});
  EXPECT_EQ(batch.n, 2);
  EXPECT_EQ(batch.left.shape(), (std::vector<std::int64_t>{2, 3, 128, 144}));
  EXPECT_EQ(batch.gt_disp.shape(), (std::vector<std::int64_t>{2, 128, 144}));
  EXPECT_EQ(batch.valid_pixels[0], cv::countNonZero(a.valid));
  const std::vector<float> occ = batch.occ_mask.toHost();
  EXPECT_EQ(static_cast<int>(std::count(occ.begin(), occ.begin() + 128 * 144, 1.0f)),
            cv::countNonZero(a.occlusion));
  const std::vector<float> gd = batch.gt_depth.toHost();
  EXPECT_EQ(gd[128 * 144 + 77], b.depth_mm.at<float>(0, 77));

  data::Sample no_gt = a;
  no_gt.valid = cv::Mat();
  try {
    makeSttrBatch({no_gt});
    FAIL() << "no error for a sample without GT";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("synthetic/000000: no ground truth"), std::string::npos) << e.what();
  }
  const data::Sample other = synthSample(160, 128, 2);
  try {
    makeSttrBatch({a, other});
    FAIL() << "no error for mixed sizes";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("synthetic/000002"), std::string::npos) << e.what();
  }
}

// The objective is the STTR losses plus w times the mean of the per-sample OP losses, each computed with its own
// sample's intrinsics; the gradient reaches the parameters.
TEST(SttrStep, ObjectiveAddsTheWeightedOpLossWithPerSampleIntrinsics) {
  data::Sample a = synthSample(128, 128, 3), b = synthSample(128, 128, 4);
  b.camera.cx += 7.0;  // as if b were cropped elsewhere
  const SttrBatch batch = makeSttrBatch({a, b});
  nets::Initializer init(0);
  nets::SttrLight model(init);
  nets::initSttrWeights(model, 3);
  model.train();
  SttrLossConfig cfg;
  cfg.op_weight = 0.05f;
  const SttrObjective o = sttrObjective(model, batch, cfg);
  ASSERT_TRUE(o.op.defined());
  const double sttr = o.sttr.total.item(), op = o.op.item(), total = o.total.item();
  EXPECT_TRUE(std::isfinite(sttr) && std::isfinite(op) && op > 0);
  EXPECT_NEAR(total, sttr + 0.05 * op, 1e-5 * std::abs(total));
  EXPECT_NEAR(o.op.item(), o.p2p.item() + o.n2n.item(), 1e-5 * op);  // alpha1 = alpha2 = 1

  // Reference: the OP loss of each sample on its own, with its own intrinsics, averaged.
  double ref = 0;
  for (int i = 0; i < 2; ++i) {
    NoGradGuard ng;
    const OPLoss l = opLoss(dispToDepth(narrow(o.out.disp, 0, i, 1), batch.rigs[i]),
                            narrow(batch.gt_depth, 0, i, 1), batch.intrinsics[i], cfg.op);
    ref += 0.5 * l.op.item();
  }
  EXPECT_NEAR(op, ref, 1e-6 * ref);
  EXPECT_EQ(batch.intrinsics[1].cx, static_cast<float>(b.camera.cx));

  o.total.backward();
  int with_grad = 0;
  for (const auto& [name, p] : model.namedParameters()) with_grad += p.grad().defined() ? 1 : 0;
  EXPECT_GT(with_grad, 250);
  clearTape();

  // Weight 0: no OP term unless asked for (then it is reported but not added).
  cfg.op_weight = 0.0f;
  {
    NoGradGuard ng;
    const SttrObjective plain = sttrObjective(model, batch, cfg);
    EXPECT_FALSE(plain.op.defined());
    const SttrObjective logged = sttrObjective(model, batch, cfg, true);
    ASSERT_TRUE(logged.op.defined());
    EXPECT_EQ(logged.total.item(), logged.sttr.total.item());
  }
}

// The loss and every parameter's gradient of one objective with the environment variables `env` set (and then
// restored), for the switches that select between bit-identical code paths.
struct LossAndGrads {
  float loss = 0.0f;
  std::vector<std::vector<float>> grads;
};

LossAndGrads objectiveUnder(nets::SttrLight& model, const SttrBatch& batch, const SttrLossConfig& cfg,
                            const std::vector<std::pair<std::string, std::string>>& env) {
  std::deque<testing::ScopedEnv> scoped;
  for (const auto& [name, value] : env) scoped.emplace_back(name, value);
  LossAndGrads r;
  for (const auto& [name, p] : model.namedParameters()) p.zeroGrad();
  const SttrObjective o = sttrObjective(model, batch, cfg);
  o.total.backward();
  r.loss = o.total.item();
  for (const auto& [name, p] : model.namedParameters())
    r.grads.push_back(p.grad().defined() ? p.grad().toHost() : std::vector<float>{});
  clearTape();
  return r;
}

void expectSameBits(const LossAndGrads& a, const LossAndGrads& b) {
  EXPECT_EQ(a.loss, b.loss);
  ASSERT_EQ(a.grads.size(), b.grads.size());
  std::size_t differ = 0;
  for (std::size_t i = 0; i < a.grads.size(); ++i) differ += a.grads[i] != b.grads[i] ? 1 : 0;
  EXPECT_EQ(differ, 0U) << differ << " of " << a.grads.size() << " parameter gradients differ";
}

// At 128x128 the transformer's width is W = 32, so its attention runs the 16-row block kernels
// (attn_combine_softmax, attn_softmax_bwd_block); they are bit-identical to the general kernels
// (ENDODEPTH_ATTN_BLOCKS=0), which this checks through the whole objective: the loss and every parameter's
// gradient.
TEST(SttrStep, AttentionBlockKernelsMatchTheGeneralPathThroughTheNetwork) {
  const SttrBatch batch = makeSttrBatch({synthSample(128, 128, 5)});
  nets::Initializer init(0);
  nets::SttrLight model(init);
  nets::initSttrWeights(model, 4);
  model.train();
  SttrLossConfig cfg;
  cfg.op_weight = 0.05f;
  expectSameBits(objectiveUnder(model, batch, cfg, {{"ENDODEPTH_ATTN_BLOCKS", "1"}}),
                 objectiveUnder(model, batch, cfg, {{"ENDODEPTH_ATTN_BLOCKS", "0"}}));
}

// The backward pass recomputes the attention probabilities instead of keeping them on the tape; with the same
// launches in the same order that gives the gradients of the kept probabilities (ENDODEPTH_ATTN_RECOMPUTE=0) bit
// for bit, on both kernel paths.
TEST(SttrStep, RecomputedAttentionProbabilitiesGiveTheSameGradients) {
  const SttrBatch batch = makeSttrBatch({synthSample(128, 128, 7)});
  nets::Initializer init(0);
  nets::SttrLight model(init);
  nets::initSttrWeights(model, 5);
  model.train();
  SttrLossConfig cfg;
  cfg.op_weight = 0.05f;
  for (const char* blocks : {"1", "0"}) {
    SCOPED_TRACE(std::string("ENDODEPTH_ATTN_BLOCKS=") + blocks);
    expectSameBits(objectiveUnder(model, batch, cfg,
                                  {{"ENDODEPTH_ATTN_BLOCKS", blocks}, {"ENDODEPTH_ATTN_RECOMPUTE", "1"}}),
                   objectiveUnder(model, batch, cfg,
                                  {{"ENDODEPTH_ATTN_BLOCKS", blocks}, {"ENDODEPTH_ATTN_RECOMPUTE", "0"}}));
  }
}

TEST(SttrStep, FrameMetricsOfTheGroundTruthAreZero) {
  const data::Sample s = synthSample(160, 128, 5);
  const cv::Mat depth = eval::depthFromDisparity(s.disparity_px, s.camera);
  cv::Mat occ(s.left.size(), CV_32FC1);
  for (int y = 0; y < occ.rows; ++y)
    for (int x = 0; x < occ.cols; ++x) occ.at<float>(y, x) = s.occlusion.at<std::uint8_t>(y, x) ? 1.0f : 0.0f;
  const eval::FrameMetrics f = eval::frameMetrics(s.disparity_px, depth, occ, s);
  EXPECT_EQ(f.depth.count, cv::countNonZero(s.valid));
  EXPECT_LT(f.depth.mae(), 1e-4);  // float round trip of Z = fB / d
  EXPECT_EQ(f.disp.epe(), 0.0);
  EXPECT_EQ(f.disp.count, cv::countNonZero(s.valid) - cv::countNonZero(s.occlusion & s.valid));
  EXPECT_TRUE(f.disp.has_occlusion);
  EXPECT_DOUBLE_EQ(f.disp.iou(), 1.0);

  // A 1 px offset: EPE 1 exactly; no occlusion prediction -> no IoU, occluded pixels still left out.
  const cv::Mat off = s.disparity_px + 1.0f;
  const eval::FrameMetrics g =
      eval::frameMetrics(off, eval::depthFromDisparity(off, s.camera), cv::Mat(), s, 100.0f);
  EXPECT_NEAR(g.disp.epe(), 1.0, 1e-6);
  EXPECT_FALSE(g.disp.has_occlusion);
  EXPECT_EQ(g.disp.count, f.disp.count);
  EXPECT_LE(g.depth.count, f.depth.count);  // the 100 mm cap
  EXPECT_GT(g.depth.mae(), 0.0);
}

// Without the dataset's occlusion mask, the official rule (x - d < 0: the match falls left of the right image)
// still keeps those left-border pixels out of EPE / 3-px, and there is no IoU.
TEST(SttrStep, FrameMetricsWithoutAMaskApplyTheOfficialOcclusionRule) {
  data::Sample s = synthSample(160, 128, 6);
  s.occlusion = cv::Mat();
  cv::Mat pred = s.disparity_px.clone();
  int border = 0, valid = 0;
  for (int y = 0; y < pred.rows; ++y) {
    for (int x = 0; x < pred.cols; ++x) {
      const float d = s.disparity_px.at<float>(y, x);
      if (!(d > 0)) continue;
      ++valid;
      if (static_cast<float>(x) - d < 0.0f) {
        pred.at<float>(y, x) = d + 10.0f;  // wrong only where the rule says occluded
        ++border;
      }
    }
  }
  ASSERT_GT(border, 0);
  const eval::FrameMetrics f =
      eval::frameMetrics(pred, eval::depthFromDisparity(pred, s.camera), cv::Mat(), s);
  EXPECT_EQ(f.disp.count, valid - border);
  EXPECT_EQ(f.disp.epe(), 0.0);
  EXPECT_FALSE(f.disp.has_occlusion);
  EXPECT_GT(f.depth.mae(), 0.0) << "depth metrics still cover every GT pixel";
}

}  // namespace
}  // namespace endodepth::train
