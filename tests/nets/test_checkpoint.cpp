// Checkpoints: exact resume, atomic writes under SIGKILL, the keeper's pruning and best file, the checksum and the
// refusal of corrupt or non-finite files, and the newest-valid choice of --resume.
#include <fmt/format.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <random>
#include <sstream>
#include <thread>

#include "nets/checkpoint.h"
#include "nets/layers.h"
#include "nets/sttr.h"
#include "runtime/error.h"
#include "runtime/ops.h"
#include "tests/support/compare.h"
#include "tests/support/fixtures.h"

namespace fs = std::filesystem;

namespace endodepth::nets {
namespace {

using endodepth::testing::flipBit;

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

// --- integrity --------------------------------------------------------------------------------------------------

bool has(const std::string& s, const std::string& what) {
  return s.find(what) != std::string::npos;
}

std::string errorOf(const std::function<void()>& fn) {
  try {
    fn();
  } catch (const Error& e) {
    return e.what();
  }
  return "(no error)";
}

// A checkpoint of a trained Mlp (seed 1, `steps` steps) at `path`.
void writeCheckpoint(const fs::path& path, int steps) {
  Initializer init(1);
  Mlp m(init);
  AdamW opt(m.parameters(), AdamWOptions{.lr = 1e-2f});
  std::mt19937_64 rng(3);
  for (int s = 0; s < steps; ++s) trainStep(m, opt, rng);
  saveCheckpoint(path, m, opt, TrainState{steps, rngText(rng)});
}

TEST(Checksum, Fnv1a64KnownValuesAndEveryFileCarriesOne) {
  EXPECT_EQ(fnv1a64("", 0), 0xcbf29ce484222325ull);
  EXPECT_EQ(fnv1a64("a", 1), 0xaf63dc4c8601ec8cull);
  EXPECT_EQ(fnv1a64("foobar", 6), 0x85944171f73967e8ull);
  const fs::path dir = tmpDir("sum");
  SafetensorsFile f;
  f.metadata["k"] = "v";
  f.tensors["w"] = HostTensor::fromFloat({1, 2, 3}, {3});
  writeSafetensors(dir / "a.safetensors", f);
  const SafetensorsFile back = readSafetensors(dir / "a.safetensors");
  ASSERT_TRUE(back.metadata.count(kChecksumKey));
  EXPECT_EQ(back.metadata.at(kChecksumKey), safetensorsChecksum(f));
  EXPECT_TRUE(back.metadata.at(kChecksumKey).starts_with("fnv1a64:")) << back.metadata.at(kChecksumKey);
  // The checksum covers values, names, shapes and metadata.
  SafetensorsFile g = f;
  g.tensors["w"].data[0] ^= 1;
  EXPECT_NE(safetensorsChecksum(g), safetensorsChecksum(f));
  g = f;
  g.tensors["w"].shape = {3, 1};
  EXPECT_NE(safetensorsChecksum(g), safetensorsChecksum(f));
  g = f;
  g.metadata["k"] = "w";
  EXPECT_NE(safetensorsChecksum(g), safetensorsChecksum(f));
  g = f;
  g.metadata[kChecksumKey] = "anything";
  EXPECT_EQ(safetensorsChecksum(g), safetensorsChecksum(f)) << "the checksum entry itself is left out";
  fs::remove_all(dir);
}

TEST(Checksum, ABitFlipAnywhereInTheDataIsACorruptFile) {
  const fs::path dir = tmpDir("flip");
  const fs::path p = dir / "ckpt_00000003.safetensors";
  writeCheckpoint(p, 3);
  EXPECT_NO_THROW(verifyCheckpoint(p));
  flipBit(p);
  const std::string e = errorOf([&] { readSafetensors(p); });
  EXPECT_TRUE(has(e, p.string() + ": corrupt file: checksum mismatch (expected fnv1a64:")) << e;
  EXPECT_TRUE(has(e, ", found fnv1a64:")) << e;
  EXPECT_TRUE(has(errorOf([&] { verifyCheckpoint(p); }), "corrupt")) << "verifyCheckpoint";
  // loadCheckpoint refuses it and leaves the model and the optimizer as they were
  Initializer init(2);
  Mlp m(init);
  AdamW opt(m.parameters(), AdamWOptions{.lr = 0.5f});
  const std::vector<float> before = weights(m);
  EXPECT_TRUE(has(errorOf([&] { loadCheckpoint(p, m, opt); }), "checksum mismatch"));
  EXPECT_TRUE(testing::bitwiseEqual(weights(m), before, "weights after a refused load"));
  EXPECT_FLOAT_EQ(opt.lr(), 0.5f);
  EXPECT_FALSE(opt.state()[0].m.defined());
  // a changed metadata value (the step) in the header is caught too
  writeCheckpoint(p, 3);
  {
    std::fstream f(p, std::ios::in | std::ios::out | std::ios::binary);
    std::string head(fs::file_size(p), '\0');  // the header and the data
    f.read(head.data(), static_cast<std::streamsize>(head.size()));
    const auto at = head.find("\"train.step\":\"3\"");
    ASSERT_NE(at, std::string::npos);
    f.clear();
    f.seekp(static_cast<std::streamoff>(at + 14));
    f.put('7');
  }
  EXPECT_TRUE(has(errorOf([&] { loadCheckpoint(p, m, opt); }), "checksum mismatch"));
  fs::remove_all(dir);
}

TEST(Checksum, FilesWithoutOneLoadUnchecked) {
  const fs::path dir = tmpDir("nosum");
  // a safetensors file as other writers produce it: no __metadata__ at all
  const std::string header = R"({"w":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}})";
  {
    std::ofstream out(dir / "plain.safetensors", std::ios::binary);
    const std::uint64_t n = header.size();
    out.write(reinterpret_cast<const char*>(&n), 8);
    out << header;
    const float v[2] = {1.5f, -2.0f};
    out.write(reinterpret_cast<const char*>(v), 8);
  }
  EXPECT_EQ(readSafetensors(dir / "plain.safetensors").at("w").toFloat(), (std::vector<float>{1.5f, -2.0f}));
  fs::remove_all(dir);
}

// The checkpoint shipped in models/training/ predates checksums: it must keep loading (and resuming).
TEST(Checksum, TheShippedOlderCheckpointStillLoads) {
  const fs::path p = fs::path(ENDODEPTH_REFERENCE_DIR) / ".." / ".." / ".." / "models" / "training" /
                     "finetune_ckpt_00001200.safetensors";
  if (!fs::exists(p)) GTEST_SKIP() << p << " is not in this tree";
  EXPECT_FALSE(readSafetensors(p).metadata.count(kChecksumKey));
  Initializer init(0);
  SttrLight m(init);
  AdamW opt(m.parameters(), AdamWOptions{});
  ::testing::internal::CaptureStderr();
  TrainState st;
  EXPECT_NO_THROW(st = loadCheckpoint(p, m, opt));
  const std::string err = ::testing::internal::GetCapturedStderr();
  EXPECT_EQ(st.step, 1200);
  EXPECT_TRUE(has(err, "without a checksum")) << err;
  EXPECT_NO_THROW(verifyCheckpoint(p));
}

TEST(Checkpoint, NonFiniteWeightsOrMomentsAreRefusedNamingTheTensor) {
  const fs::path dir = tmpDir("nan");
  writeCheckpoint(dir / "good.safetensors", 2);
  const SafetensorsFile good = readSafetensors(dir / "good.safetensors");
  Initializer init(2);
  Mlp m(init);
  AdamW opt(m.parameters(), AdamWOptions{});
  const std::vector<float> before = weights(m);
  // re-written with a valid checksum: only the finiteness check can catch these
  const std::vector<std::pair<std::string, float>> cases = {
      {"a.weight", std::numeric_limits<float>::quiet_NaN()},
      {"b.bias", std::numeric_limits<float>::infinity()},
      {"__optim__/a.bias/exp_avg", std::numeric_limits<float>::quiet_NaN()},
      {"__optim__/b.weight/exp_avg_sq", -std::numeric_limits<float>::infinity()}};
  for (const auto& [name, value] : cases) {
    SafetensorsFile f = good;
    ASSERT_TRUE(f.contains(name)) << name;
    std::vector<float> v = f.tensors[name].toFloat();
    v[1] = value;
    f.tensors[name] = HostTensor::fromFloat(v, f.tensors[name].shape);
    const fs::path p = dir / "bad.safetensors";
    writeSafetensors(p, f);
    const std::string e = errorOf([&] { loadCheckpoint(p, m, opt); });
    EXPECT_TRUE(has(e, p.string())) << e;
    EXPECT_TRUE(has(e, "'" + name + "'")) << e;
    EXPECT_TRUE(has(e, "non-finite")) << e;
    EXPECT_TRUE(has(errorOf([&] { verifyCheckpoint(p); }), "non-finite")) << name;
    if (name.find("__") != 0) {
      EXPECT_TRUE(has(errorOf([&] { loadWeights(m, p); }), "non-finite")) << "weight loading too: " << name;
    }
    EXPECT_TRUE(testing::bitwiseEqual(weights(m), before, "weights after a refused load"));
  }
  // negative second moments cannot come from AdamW either
  SafetensorsFile f = good;
  std::vector<float> v = f.tensors["__optim__/a.weight/exp_avg_sq"].toFloat();
  v[0] = -1.0f;
  f.tensors["__optim__/a.weight/exp_avg_sq"] =
      HostTensor::fromFloat(v, f.tensors["__optim__/a.weight/exp_avg_sq"].shape);
  writeSafetensors(dir / "neg.safetensors", f);
  EXPECT_TRUE(has(errorOf([&] { loadCheckpoint(dir / "neg.safetensors", m, opt); }), "negative"))
      << "exp_avg_sq";
  EXPECT_NO_THROW(loadCheckpoint(dir / "good.safetensors", m, opt));
  fs::remove_all(dir);
}

TEST(Checkpoint, GradientFilesAreNeitherWeightsNorCheckpoints) {
  const fs::path dir = tmpDir("grad");
  Initializer init(1);
  Mlp m(init);
  SafetensorsFile f;
  f.metadata = {{"model", "mlp"}, {"weights", "w.safetensors"}, {"left", "l.png"}, {"right", "r.png"}};
  for (const auto& [name, p] : m.namedParameters()) f.tensors.emplace(name, toHostTensor(p));
  writeSafetensors(dir / "grad.safetensors", f);
  EXPECT_TRUE(looksLikeGradientFile(readSafetensors(dir / "grad.safetensors").metadata));
  AdamW opt(m.parameters(), AdamWOptions{});
  EXPECT_TRUE(has(errorOf([&] { loadCheckpoint(dir / "grad.safetensors", m, opt); }), "a gradient file"));
  EXPECT_FALSE(looksLikeGradientFile({{"format", "pt"}, {"model", "sttr-light"}}));
  fs::remove_all(dir);
}

// --resume RUN: the newest checkpoint that loads; bad newer ones are skipped and reported.
TEST(Checkpoint, ResumeTakesTheNewestValidCheckpoint) {
  const fs::path dir = tmpDir("newest");
  for (int s : {1, 2, 3, 4}) writeCheckpoint(dir / fmt::format("ckpt_{:08d}.safetensors", s), s);
  fs::resize_file(dir / "ckpt_00000004.safetensors", fs::file_size(dir / "ckpt_00000004.safetensors") / 2);
  flipBit(dir / "ckpt_00000003.safetensors");
  CheckpointKeeper keeper(dir, 5);
  EXPECT_EQ(keeper.latest()->filename(), "ckpt_00000004.safetensors");
  EXPECT_EQ(keeper.latestValid()->filename(), "ckpt_00000002.safetensors");

  Initializer init(5);
  Mlp m(init);
  AdamW opt(m.parameters(), AdamWOptions{});
  TrainState st;
  const auto load = [&](const fs::path& p) { st = loadCheckpoint(p, m, opt); };
  const ResumeChoice c = resumeNewestValid(dir, load);
  EXPECT_EQ(c.checkpoint.filename(), "ckpt_00000002.safetensors");
  EXPECT_EQ(st.step, 2);
  ASSERT_EQ(c.skipped.size(), 2u);
  EXPECT_EQ(c.skipped[0].first.filename(), "ckpt_00000004.safetensors");
  EXPECT_TRUE(has(c.skipped[0].second, "ckpt_00000004.safetensors")) << c.skipped[0].second;
  EXPECT_EQ(c.skipped[1].first.filename(), "ckpt_00000003.safetensors");
  EXPECT_TRUE(has(c.skipped[1].second, "checksum mismatch")) << c.skipped[1].second;

  // a bad file named directly: an error naming it, pointing at the newest valid one
  const std::string e = errorOf([&] { resumeNewestValid(dir / "ckpt_00000003.safetensors", load); });
  EXPECT_TRUE(has(e, "--resume " + (dir / "ckpt_00000003.safetensors").string())) << e;
  EXPECT_TRUE(has(e, "checksum mismatch")) << e;
  EXPECT_TRUE(
      has(e, "newest valid checkpoint in its folder is " + (dir / "ckpt_00000002.safetensors").string()))
      << e;

  // nothing valid: every one listed with its reason
  flipBit(dir / "ckpt_00000002.safetensors");
  fs::resize_file(dir / "ckpt_00000001.safetensors", 7);
  const std::string none = errorOf([&] { resumeNewestValid(dir, load); });
  EXPECT_TRUE(has(none, "none of its 4 checkpoints is usable")) << none;
  for (int s : {1, 2, 3, 4}) EXPECT_TRUE(has(none, fmt::format("ckpt_{:08d}.safetensors: ", s))) << none;
  EXPECT_TRUE(has(none, "shorter than 8 bytes")) << none;
  EXPECT_FALSE(keeper.latestValid());
  fs::remove_all(dir);
  fs::create_directories(dir);
  EXPECT_TRUE(has(errorOf([&] { resumeNewestValid(dir, load); }), "no checkpoint")) << "empty folder";
  fs::remove_all(dir);
}

}  // namespace
}  // namespace endodepth::nets
