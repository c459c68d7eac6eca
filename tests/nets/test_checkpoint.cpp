// Checkpoints: exact resume, atomic writes under SIGKILL, the keeper's pruning and best file.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <random>
#include <sstream>
#include <thread>

#include "nets/checkpoint.h"
#include "nets/layers.h"
#include "runtime/error.h"
#include "runtime/ops.h"
#include "tests/support/compare.h"

namespace fs = std::filesystem;

namespace endodepth::nets {
namespace {

class Mlp : public Module {
 public:
  explicit Mlp(Initializer& init) {
    a = &registerModule("a", std::make_unique<Linear>(init, 6, 16));
    b = &registerModule("b", std::make_unique<Linear>(init, 16, 2));
  }
  Tensor forward(const Tensor& x) const { return b->forward(relu(a->forward(x))); }
  Linear* a;
  Linear* b;
};

fs::path tmpDir(const std::string& n) {
  const fs::path p = fs::temp_directory_path() / ("endodepth_ckpt_" + std::to_string(::getpid()) + "_" + n);
  fs::remove_all(p);
  fs::create_directories(p);
  return p;
}

// One optimizer step on a random mini-batch drawn from `rng` (the sampling order is part of what resume restores).
void trainStep(Mlp& m, AdamW& opt, std::mt19937_64& rng) {
  std::normal_distribution<float> d;
  std::vector<float> x(8 * 6), t(8 * 2);
  for (auto& v : x) v = d(rng);
  for (auto& v : t) v = d(rng);
  const Tensor diff = add(m.forward(Tensor::fromHost(x, {8, 6})), scale(Tensor::fromHost(t, {8, 2}), -1.0f));
  opt.zeroGrad();
  mean(mul(diff, diff)).backward();
  opt.step(clipGradNorm(opt.params(), 0.1f));
}

std::string rngText(const std::mt19937_64& rng) {
  std::ostringstream s;
  s << rng;
  return s.str();
}

std::vector<float> weights(const Module& m) {
  std::vector<float> out;
  for (const auto& p : m.parameters()) {
    const auto v = p.toHost();
    out.insert(out.end(), v.begin(), v.end());
  }
  return out;
}

TEST(Checkpoint, ResumeGivesTheSameBitsAsAnUninterruptedRun) {
  const fs::path dir = tmpDir("resume");
  constexpr int kTotal = 12, kStop = 5;
  // Uninterrupted.
  Initializer i1(9);
  Mlp full(i1);
  AdamW opt_full(full.parameters(), AdamWOptions{.lr = 1e-2f, .weight_decay = 1e-4f});
  std::mt19937_64 rng_full(77);
  for (int s = 0; s < kTotal; ++s) trainStep(full, opt_full, rng_full);
  // Stopped at kStop, saved, and continued by fresh objects (another "process").
  {
    Initializer i2(9);
    Mlp m(i2);
    AdamW opt(m.parameters(), AdamWOptions{.lr = 1e-2f, .weight_decay = 1e-4f});
    std::mt19937_64 rng(77);
    for (int s = 0; s < kStop; ++s) trainStep(m, opt, rng);
    saveCheckpoint(dir / "ck.safetensors", m, opt, TrainState{kStop, rngText(rng)});
  }
  Initializer i3(123);  // other initial weights: everything must come from the checkpoint
  Mlp resumed(i3);
  AdamW opt(resumed.parameters(), AdamWOptions{.lr = 5.0f});
  const TrainState st = loadCheckpoint(dir / "ck.safetensors", resumed, opt);
  EXPECT_EQ(st.step, kStop);
  EXPECT_FLOAT_EQ(opt.lr(), 1e-2f);
  EXPECT_FLOAT_EQ(opt.options().weight_decay, 1e-4f) << "hyperparameters come from the checkpoint";
  std::mt19937_64 rng;
  std::istringstream(st.rng) >> rng;
  for (int s = kStop; s < kTotal; ++s) trainStep(resumed, opt, rng);
  EXPECT_TRUE(testing::bitwiseEqual(weights(resumed), weights(full), "weights at step 12"));
  fs::remove_all(dir);
}

TEST(Checkpoint, IsAlsoAWeightFileAndWeightsAreNotACheckpoint) {
  const fs::path dir = tmpDir("weights");
  Initializer i1(1), i2(2);
  Mlp m(i1), other(i2);
  AdamW opt(m.parameters(), AdamWOptions{});
  std::mt19937_64 rng(1);
  trainStep(m, opt, rng);
  saveCheckpoint(dir / "ck.safetensors", m, opt, TrainState{1, ""});
  loadWeights(other, dir / "ck.safetensors");  // the optimizer state is ignored
  EXPECT_TRUE(testing::bitwiseEqual(weights(other), weights(m)));
  saveWeights(m, dir / "w.safetensors");
  AdamW other_opt(other.parameters(), AdamWOptions{});
  try {
    loadCheckpoint(dir / "w.safetensors", other, other_opt);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("not an endodepth checkpoint"), std::string::npos) << e.what();
  }
  AdamW wrong({m.parameters()[0]}, AdamWOptions{});
  EXPECT_THROW(saveCheckpoint(dir / "x.safetensors", m, wrong, TrainState{}), Error);
  fs::remove_all(dir);
}

TEST(Checkpoint, KeeperPrunesAndTracksTheBest) {
  const fs::path dir = tmpDir("keeper");
  Initializer init(1);
  Mlp m(init);
  AdamW opt(m.parameters(), AdamWOptions{});
  CheckpointKeeper keeper(dir, 2);
  TrainState st;
  for (int s : {10, 20, 30, 40}) {
    st.step = s;
    keeper.save(m, opt, st, s == 20 ? 0.5 : 1.0 + s);
  }
  const auto all = keeper.list();
  ASSERT_EQ(all.size(), 2u);
  EXPECT_EQ(all[0].filename(), "ckpt_00000030.safetensors");
  EXPECT_EQ(keeper.latest()->filename(), "ckpt_00000040.safetensors");
  EXPECT_TRUE(st.has_best);
  EXPECT_DOUBLE_EQ(st.best_metric, 0.5);
  const SafetensorsFile best = readSafetensors(dir / "best.safetensors");
  EXPECT_EQ(best.metadata.at("train.step"), "20");

  // Resumed from an older step into the same folder: the checkpoint just written is never the one pruned.
  st.step = 35;
  const fs::path p35 = keeper.save(m, opt, st);
  EXPECT_TRUE(fs::exists(p35)) << "pruning removed the checkpoint it had just written";
  CheckpointKeeper one(dir, 1);
  st.step = 36;
  const fs::path p36 = one.save(m, opt, st);
  EXPECT_TRUE(fs::exists(p36));
  fs::remove_all(dir);
}

// A process killed at a random moment while rewriting a checkpoint leaves a complete, loadable file: the old one
// or the new one, never a torn one. The child writes with the same atomic writer (writeSafetensors) and no OpenCL.
TEST(Checkpoint, KillDuringWriteLeavesTheLastCompleteFile) {
  const fs::path dir = tmpDir("kill");
  const fs::path path = dir / "ck.safetensors";
  auto content = [](int version) {
    SafetensorsFile f;
    f.metadata["format"] = "endodepth-checkpoint-1";
    f.metadata["train.step"] = std::to_string(version);
    f.tensors["w"] =
        HostTensor::fromFloat(std::vector<float>(4 << 20, static_cast<float>(version)), {4 << 20});
    return f;
  };
  writeSafetensors(path, content(0));
  for (int trial = 0; trial < 4; ++trial) {
    const pid_t pid = ::fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) {
      for (int v = 1;; ++v) writeSafetensors(path, content(v));  // until killed
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(40 + 37 * trial));
    ::kill(pid, SIGKILL);
    int status = 0;
    ::waitpid(pid, &status, 0);
    const SafetensorsFile f = readSafetensors(path);  // throws if torn
    const auto w = f.at("w").toFloat();
    const float v = static_cast<float>(std::stoi(f.metadata.at("train.step")));
    EXPECT_EQ(w.front(), v);
    EXPECT_EQ(w.back(), v);
  }
  fs::remove_all(dir);
}

}  // namespace
}  // namespace endodepth::nets
