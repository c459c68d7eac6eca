// `endodepth train` and the trainer behind it (train/trainer.h): exact resume, a kill while a checkpoint is being
// written, the non-finite stop, skipped samples, the run folder, the augmentation rules and the flag errors. Every
// test writes its own tiny synthetic set (192x128) and trains a handful of steps on 128-pixel crops.
#include <fcntl.h>
#include <fmt/core.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <thread>
#include <vector>

#include "data/run_log.h"
#include "data/synth.h"
#include "eval/evaluation.h"
#include "nets/checkpoint.h"
#include "nets/sttr.h"
#include "runtime/buffer_pool.h"
#include "runtime/context.h"
#include "runtime/safetensors.h"
#include "tests/support/cli_run.h"
#include "tests/support/fixtures.h"
#include "train/objective.h"
#include "train/specular_trainer.h"
#include "train/trainer.h"

#ifndef ENDODEPTH_BINARY
#define ENDODEPTH_BINARY "endodepth"
#endif

namespace fs = std::filesystem;

namespace endodepth::train {
namespace {

using endodepth::testing::flipBit;

struct TmpDir {
  fs::path path;
  explicit TmpDir(const std::string& tag)
      : path(fs::temp_directory_path() / ("endodepth_train_" + tag + "_" + std::to_string(::getpid()))) {
    fs::remove_all(path);
    fs::create_directories(path);
  }
  ~TmpDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
};

fs::path writeSynth(const fs::path& dir, std::size_t count, std::uint64_t seed = 3) {
  data::SynthParams p;
  p.kind = data::SynthKind::Endo;
  p.width = 192;
  p.height = 128;
  data::writeSynthDataset(dir, p, count, seed, 2);
  return dir;
}

using Result = testing::CliResult;

Result run(const std::string& args, const std::string& env = "") {
  return testing::runCli(ENDODEPTH_BINARY, args, env);
}

bool contains(const std::string& s, const std::string& what) {
  return s.find(what) != std::string::npos;
}

// The small, fast configuration every test starts from (the command-line tests pass the same as flags).
TrainConfig smallConfig(const fs::path& data, const fs::path& out) {
  TrainConfig c;
  c.dataset = "synthetic";
  c.data = data;
  c.out = out;
  c.crop_h = 128;
  c.crop_w = 128;
  c.lr = 1e-4f;
  c.loss.op_weight = 0.05f;
  c.seed = 5;
  c.quiet = true;
  return c;
}
const char* kSmallFlags = "--dataset synthetic --crop 128x128 --lr 1e-4 --op-weight 0.05 --seed 5";

std::map<std::string, HostTensor> tensorsOf(const fs::path& p) {
  return readSafetensors(p).tensors;
}

void expectSameTensors(const fs::path& a, const fs::path& b) {
  const auto ta = tensorsOf(a), tb = tensorsOf(b);
  ASSERT_EQ(ta.size(), tb.size());
  std::size_t differing = 0;
  for (const auto& [name, t] : ta) {
    const auto it = tb.find(name);
    ASSERT_NE(it, tb.end()) << name;
    ASSERT_EQ(t.shape, it->second.shape) << name;
    if (t.data != it->second.data) ++differing;
  }
  EXPECT_EQ(differing, 0u) << "tensors differing bit-wise between " << a << " and " << b;
}

// --- no device ------------------------------------------------------------------------------------------------

TEST(TrainRng, StateRoundTripAndPortableDraws) {
  TrainRng a(42);
  for (int i = 0; i < 10; ++i) a.next();
  TrainRng b(1);
  b.setState(a.state());
  for (int i = 0; i < 100; ++i) {
    const auto v = a.uniformInt(3, 9);
    EXPECT_EQ(v, b.uniformInt(3, 9));
    EXPECT_GE(v, 3);
    EXPECT_LE(v, 9);
    const double u = a.uniform();
    EXPECT_EQ(u, b.uniform());
    EXPECT_GE(u, 0.0);
    EXPECT_LT(u, 1.0);
  }
  TrainRng c(1);
  EXPECT_THROW(c.setState("not a state"), Error);
}

data::Sample constantDisparitySample(float disp) {
  data::Sample s;
  s.name = "unit/0";
  s.left = cv::Mat(160, 200, CV_8UC3, cv::Scalar(100, 120, 140));
  cv::randu(s.left, 0, 255);
  s.right = s.left.clone();
  s.disparity_px = cv::Mat(160, 200, CV_32FC1, cv::Scalar(disp));
  s.camera.fx = s.camera.fy = 200;
  s.camera.cx = 99.5;
  s.camera.cy = 79.5;
  s.camera.baseline_mm = 4;
  s.camera.width = 200;
  s.camera.height = 160;
  s.depth_mm = cv::Mat(160, 200, CV_32FC1, cv::Scalar(200.0 * 4 / disp));
  s.valid = cv::Mat(160, 200, CV_8UC1, cv::Scalar(255));
  return s;
}

TEST(TrainAugment, CropMovesThePrincipalPointAndAppliesTheOcclusionRule) {
  const data::Sample in = constantDisparitySample(10.0f);
  for (bool augment : {false, true}) {
    TrainRng rng(7), again(7);
    data::Sample out, out2;
    ASSERT_TRUE(augmentTrainSample(in, 128, 144, augment, rng, out));
    ASSERT_TRUE(augmentTrainSample(in, 128, 144, augment, again, out2));
    EXPECT_EQ(cv::norm(out.left, out2.left, cv::NORM_INF), 0) << "same seed, same sample";
    EXPECT_EQ(cv::norm(out.right, out2.right, cv::NORM_INF), 0);
    ASSERT_EQ(out.left.size(), cv::Size(144, 128));
    ASSERT_EQ(out.right.size(), cv::Size(144, 128));
    // the crop offset is what moved cx / cy
    const double dx = in.camera.cx - out.camera.cx, dy = in.camera.cy - out.camera.cy;
    EXPECT_EQ(dx, std::round(dx));
    EXPECT_GE(dx, 0);
    EXPECT_LE(dx, 200 - 144);
    EXPECT_GE(dy, 0);
    EXPECT_LE(dy, 160 - 128);
    EXPECT_EQ(out.camera.width, 144);
    const cv::Rect roi(static_cast<int>(dx), static_cast<int>(dy), 144, 128);
    if (!augment) {
      EXPECT_EQ(cv::norm(out.left, in.left(roi), cv::NORM_INF), 0);
    } else {
      EXPECT_GT(cv::norm(out.right, in.right(roi), cv::NORM_L1), 0) << "photometric / right-view jitter";
    }
    // x - d < 0 (the first 10 columns) is occluded and has no GT; elsewhere GT is intact
    for (int y = 0; y < 128; y += 17) {
      for (int x = 0; x < 144; ++x) {
        const bool occ = x < 10;
        EXPECT_EQ(out.occlusion.at<std::uint8_t>(y, x) != 0, occ) << x;
        EXPECT_EQ(out.valid.at<std::uint8_t>(y, x) != 0, !occ) << x;
        EXPECT_EQ(out.disparity_px.at<float>(y, x), occ ? 0.0f : 10.0f) << x;
        EXPECT_EQ(out.depth_mm.at<float>(y, x) > 0, !occ) << x;
      }
    }
  }
  // A crop larger than the image is clamped to it.
  TrainRng rng(1);
  data::Sample out;
  ASSERT_TRUE(augmentTrainSample(in, 512, 512, false, rng, out));
  EXPECT_EQ(out.left.size(), in.left.size());
}

TEST(TrainAugment, NoValidGtInTheCropMeansSkip) {
  data::Sample in = constantDisparitySample(10.0f);
  in.disparity_px.setTo(0);
  in.depth_mm.setTo(0);
  in.valid.setTo(0);
  TrainRng rng(3);
  data::Sample out;
  EXPECT_FALSE(augmentTrainSample(in, 128, 128, true, rng, out));
  // disparities beyond the crop width are dropped too
  data::Sample far = constantDisparitySample(150.0f);
  EXPECT_FALSE(augmentTrainSample(far, 128, 128, false, rng, out));
}

TEST(TrainCommand, BadFlagsAreClearErrors) {
  TmpDir tmp("flags");
  const fs::path data = writeSynth(tmp.path / "syn", 2);
  const std::string base = "train --data " + data.string() + " --out " + (tmp.path / "run").string() + " ";
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"--steps 1 --crop 64x64", "--crop 64x64: STTR-light needs crops of at least 128x128"},
      {"--steps 1 --crop 12", "--crop must look like HxW"},
      {"", "give exactly one of --steps N or --epochs N"},
      {"--steps 1 --dataset bogus", "--dataset bogus: unknown kind"},
      {"--steps 1 --loss rr:x", "--loss 'rr:x': the weight of 'rr' is not a number"},
      {"--steps 1 --loss bogus:1", "unknown term 'bogus'"},
      {"--steps 1 --val-every 2", "--val-every needs a validation set"},
      {"--steps 1 --lr -1", "--lr -1: must be finite and > 0"},
      {"--steps 1 --model sttr", "--model sttr: unknown model"},
      {"--steps 1 --despecular net --despecular-weights " + (tmp.path / "nope.safetensors").string(),
       "nope.safetensors"},
      {"--steps 1 --init " + (tmp.path / "nope.safetensors").string(), "nope.safetensors: no such file"},
      {"--steps 1 --resume " + (tmp.path / "nope").string(), "--resume"},
  };
  for (const auto& [flags, message] : cases) {
    const Result r = run(base + flags);
    EXPECT_EQ(r.status, 1) << flags << "\n" << r.out;
    EXPECT_TRUE(contains(r.out, message)) << flags << "\n" << r.out;
  }
  const Result missing = run("train --data " + (tmp.path / "nothing").string() + " --out x --steps 1");
  EXPECT_EQ(missing.status, 1);
  EXPECT_TRUE(contains(missing.out, "--data " + (tmp.path / "nothing").string() + ": no such folder"))
      << missing.out;
  EXPECT_NE(run(base + "--steps 1 --epochs 1").status, 0) << "--steps and --epochs exclude each other";
  const Result help = run("train --help");
  EXPECT_EQ(help.status, 0);
  for (const char* flag : {"--dataset", "--resume", "--op-weight", "--despecular", "--val-every", "--device",
                           "ENDODEPTH_DEBUG_NAN_STEP"}) {
    EXPECT_TRUE(contains(help.out, flag)) << flag;
  }
}

// --- training -------------------------------------------------------------------------------------------------

// A run stopped at step 2 and resumed to step 4 gives the uninterrupted run's weights bit for bit, and the same
// log; a second run into a folder with checkpoints must say --resume.
TEST(Train, ResumeGivesTheUninterruptedWeightsBitForBit) {
  TmpDir tmp("resume");
  const fs::path data = writeSynth(tmp.path / "syn", 3);
  TrainConfig a = smallConfig(data, tmp.path / "a");
  a.steps = 4;
  a.checkpoint_every = 2;
  const TrainResult ra = runTraining(a);
  EXPECT_EQ(ra.final_step, 4);
  EXPECT_EQ(ra.last_checkpoint.filename(), "ckpt_00000004.safetensors");

  TrainConfig b = smallConfig(data, tmp.path / "b");
  b.steps = 2;
  b.checkpoint_every = 2;
  EXPECT_EQ(runTraining(b).final_step, 2);
  b.steps = 4;
  try {
    runTraining(b);
    ADD_FAILURE() << "a second fresh run into a folder with checkpoints must fail";
  } catch (const Error& e) {
    EXPECT_TRUE(contains(e.what(), "--resume")) << e.what();
  }
  b.resume = b.out;
  const TrainResult rb = runTraining(b);
  EXPECT_EQ(rb.start_step, 2);
  EXPECT_EQ(rb.final_step, 4);

  expectSameTensors(ra.final_weights, rb.final_weights);
  expectSameTensors(ra.last_checkpoint, rb.last_checkpoint);  // optimizer moments too
  const auto [ha, rows_a] = data::CsvLog::read(ra.log_csv);
  const auto [hb, rows_b] = data::CsvLog::read(rb.log_csv);
  ASSERT_EQ(rows_a.size(), 4u);
  ASSERT_EQ(rows_b.size(), 4u);
  for (std::size_t i = 0; i < 4; ++i) {
    EXPECT_EQ(rows_a[i][0], static_cast<double>(i + 1));
    EXPECT_EQ(rows_b[i][0], static_cast<double>(i + 1));
    EXPECT_EQ(rows_a[i][3], rows_b[i][3]) << "loss of step " << i + 1;
  }
  // The checkpoint is a weight file for infer / eval; final.safetensors too.
  nets::Initializer init(0);
  nets::SttrLight m(init);
  EXPECT_NO_THROW(nets::loadSttrWeights(m, rb.last_checkpoint));
  EXPECT_NO_THROW(nets::loadSttrWeights(m, rb.final_weights));
}

struct Child {
  pid_t pid = -1;
};

Child spawn(const std::vector<std::string>& args, const fs::path& log) {
  Child c;
  c.pid = ::fork();
  if (c.pid == 0) {
    const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    ::dup2(fd, 1);
    ::dup2(fd, 2);
    std::vector<char*> argv;
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    ::execv(argv[0], argv.data());
    ::_exit(127);
  }
  return c;
}

// The real command killed (SIGKILL) while it writes a checkpoint: the previous checkpoint loads, and --resume
// continues and finishes.
TEST(TrainCommand, KillWhileWritingACheckpointLeavesThePreviousOneLoadable) {
  TmpDir tmp("kill");
  const fs::path data = writeSynth(tmp.path / "syn", 3);
  const fs::path runDir = tmp.path / "run";
  std::vector<std::string> args = {ENDODEPTH_BINARY, "train",   "--data", data.string(),        "--out",
                                   runDir.string(),  "--steps", "4",      "--checkpoint-every", "1"};
  for (const char* f : {"--dataset", "synthetic", "--crop", "128x128", "--lr", "1e-4", "--op-weight", "0.05",
                        "--seed", "5", "--keep", "5"}) {
    args.emplace_back(f);
  }
  const Child c = spawn(args, tmp.path / "child.log");
  ASSERT_GT(c.pid, 0);
  // Watch for a checkpoint being written (its temporary file) after the first complete one, and kill then.
  fs::path torn;
  int killed_at = 0;
  int status = 0;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::minutes(4);
  while (std::chrono::steady_clock::now() < deadline) {
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(runDir, ec)) {
      const std::string n = e.path().filename().string();
      int step = 0;
      if (std::sscanf(n.c_str(), "ckpt_%d.safetensors.tmp.", &step) == 1 && contains(n, ".tmp.") &&
          step >= 2) {
        ::kill(c.pid, SIGKILL);
        torn = e.path();
        killed_at = step;
        break;
      }
    }
    if (killed_at > 0) break;
    if (::waitpid(c.pid, &status, WNOHANG) == c.pid) break;  // finished without being caught
    std::this_thread::sleep_for(std::chrono::microseconds(200));
  }
  if (killed_at > 0) ::waitpid(c.pid, &status, 0);
  ASSERT_GT(killed_at, 0) << "never caught a checkpoint write in progress";
  ASSERT_TRUE(WIFSIGNALED(status)) << "the child was killed";
  // killed before the rename: the torn temporary file is still there, the new checkpoint is not
  EXPECT_TRUE(fs::exists(torn)) << torn;
  const fs::path previous = runDir / fmt::format("ckpt_{:08d}.safetensors", killed_at - 1);
  ASSERT_TRUE(fs::exists(previous));
  {
    nets::Initializer init(0);
    nets::SttrLight m(init);
    AdamW opt(m.parameters(), {});
    const nets::TrainState st = nets::loadCheckpoint(previous, m, opt);
    EXPECT_EQ(st.step, killed_at - 1);
    EXPECT_FALSE(st.rng.empty());
  }
  const Result r = run("train --data " + data.string() + " --resume " + runDir.string() +
                       " --steps 4 --checkpoint-every 1 --keep 5 " + kSmallFlags);
  ASSERT_EQ(r.status, 0) << r.out;
  EXPECT_TRUE(contains(r.out, "step 4/4")) << r.out;
  EXPECT_TRUE(fs::exists(runDir / "ckpt_00000004.safetensors"));
  EXPECT_FALSE(fs::exists(torn)) << "the stale temporary file is cleaned up";
  const auto [header, rows] = data::CsvLog::read(runDir / "log.csv");
  ASSERT_EQ(rows.size(), 4u) << "one row per step, none twice";
  for (std::size_t i = 0; i < rows.size(); ++i) EXPECT_EQ(rows[i][0], static_cast<double>(i + 1));
}

// A NaN loss (forced at step 3) stops training with a message naming the step and the sample, exit status 1,
// and the last good checkpoint (step 2) stays loadable; nothing after it is written, log.csv included.
TEST(TrainCommand, NonFiniteLossStopsWithAClearMessage) {
  TmpDir tmp("nan");
  const fs::path data = writeSynth(tmp.path / "syn", 3);
  const fs::path runDir = tmp.path / "run";
  const Result r = run("train --data " + data.string() + " --out " + runDir.string() +
                           " --steps 5 --checkpoint-every 2 " + kSmallFlags,
                       "ENDODEPTH_DEBUG_NAN_STEP=3");
  EXPECT_EQ(r.status, 1) << r.out;
  EXPECT_TRUE(contains(r.out, "step 3: non-finite loss (nan) on sample 00000")) << r.out;
  EXPECT_TRUE(contains(r.out, " of " + data.string() + "; training stopped before the optimizer step"))
      << r.out;
  EXPECT_TRUE(contains(r.out, "ckpt_00000002.safetensors")) << r.out;
  EXPECT_TRUE(fs::exists(runDir / "ckpt_00000002.safetensors"));
  EXPECT_FALSE(fs::exists(runDir / "ckpt_00000003.safetensors"));
  EXPECT_FALSE(fs::exists(runDir / "final.safetensors"));
  nets::Initializer init(0);
  nets::SttrLight m(init);
  AdamW opt(m.parameters(), {});
  EXPECT_EQ(nets::loadCheckpoint(runDir / "ckpt_00000002.safetensors", m, opt).step, 2);
  const auto [header, rows] = data::CsvLog::read(runDir / "log.csv");
  ASSERT_EQ(rows.size(), 2u) << "the failed step gets no row";
  EXPECT_EQ(rows[1][0], 2.0);
  EXPECT_TRUE(std::isfinite(rows[1][3]));
}

// --- integrity of the run folder --------------------------------------------------------------------------------

std::string ckptName(int step) {
  return fmt::format("ckpt_{:08d}.safetensors", step);
}

// A run of `steps` steps with a checkpoint at every step (all kept).
TrainResult shortRun(const fs::path& data, const fs::path& out, int steps) {
  TrainConfig c = smallConfig(data, out);
  c.steps = steps;
  c.checkpoint_every = 1;
  c.keep_last = 10;
  return runTraining(c);
}

// --resume RUN whose newest checkpoint is truncated: it is skipped with a warning (on stderr, even with --quiet),
// the run resumes from the previous one and ends with the uninterrupted run's bits; a changed setting is warned
// about on stderr despite --quiet, and stdout stays empty.
TEST(TrainCommand, ResumeSkipsABadNewestCheckpointAndWarnsEvenWhenQuiet) {
  TmpDir tmp("fallback");
  const fs::path data = writeSynth(tmp.path / "syn", 3);
  const fs::path runDir = tmp.path / "run";
  shortRun(data, runDir, 3);
  const fs::path last = runDir / ckptName(3);
  fs::copy_file(last, tmp.path / "uninterrupted.safetensors");
  fs::resize_file(last, fs::file_size(last) / 2);
  // the same samples at another path: a changed setting (data) that leaves the numbers as they were
  fs::copy(data, tmp.path / "syn2", fs::copy_options::recursive);
  const Result r =
      testing::runCli(ENDODEPTH_BINARY,
                      "train --data " + (tmp.path / "syn2").string() + " --resume " + runDir.string() +
                          " --steps 3 --checkpoint-every 1 --keep 10 --quiet " + kSmallFlags,
                      "", /*split_stderr=*/true);
  ASSERT_EQ(r.status, 0) << r.out << r.err;
  EXPECT_TRUE(contains(r.err, "warning: --resume: skipped a checkpoint that does not load: " + last.string()))
      << r.err;
  EXPECT_TRUE(
      contains(r.err, "warning: --resume: resuming from " + (runDir / ckptName(2)).string() + " (step 2)"))
      << r.err;
  EXPECT_TRUE(contains(r.err, "warning: --resume: data was"))
      << "a changed setting, despite --quiet: " << r.err;
  EXPECT_EQ(r.out, "") << "--quiet: nothing on stdout";
  expectSameTensors(last, tmp.path / "uninterrupted.safetensors");
  EXPECT_NO_THROW(nets::verifyCheckpoint(last));
  const auto [header, rows] = data::CsvLog::read(runDir / "log.csv");
  ASSERT_EQ(rows.size(), 3u);
  for (std::size_t i = 0; i < rows.size(); ++i) EXPECT_EQ(rows[i][0], static_cast<double>(i + 1));
}

// A bit-flipped newest checkpoint is not resumed from, and when the run then stops on a NaN the message names the
// newest checkpoint that verifies, not the corrupt one; log.csv gains no NaN row.
TEST(TrainCommand, NonFiniteStopNamesTheNewestCheckpointThatVerifies) {
  TmpDir tmp("nanbad");
  const fs::path data = writeSynth(tmp.path / "syn", 3);
  const fs::path runDir = tmp.path / "run";
  shortRun(data, runDir, 3);
  flipBit(runDir / ckptName(3));
  const Result r = run("train --data " + data.string() + " --resume " + runDir.string() +
                           " --steps 5 --checkpoint-every 1 --keep 10 " + kSmallFlags,
                       "ENDODEPTH_DEBUG_NAN_STEP=3");
  EXPECT_EQ(r.status, 1) << r.out;
  EXPECT_TRUE(contains(r.out, ckptName(3) + ": corrupt file: checksum mismatch")) << r.out;
  EXPECT_TRUE(contains(r.out, "step 3: non-finite loss (nan)")) << r.out;
  EXPECT_TRUE(contains(r.out, "Last good checkpoint: " + (runDir / ckptName(2)).string())) << r.out;
  const auto [header, rows] = data::CsvLog::read(runDir / "log.csv");
  ASSERT_EQ(rows.size(), 2u) << "rows up to the resumed checkpoint, no NaN row";
  for (const auto& row : rows) EXPECT_TRUE(std::isfinite(row[3]));
}

// Bad files given to --resume / --init: clear errors naming the file, never a silent load.
TEST(TrainCommand, BadResumeAndInitFilesAreClearErrors) {
  TmpDir tmp("badfiles");
  const fs::path data = writeSynth(tmp.path / "syn", 3);
  const fs::path runDir = tmp.path / "run";
  const TrainResult base = shortRun(data, runDir, 2);
  const std::string head = "train --data " + data.string() + " --steps 3 " + kSmallFlags + " ";
  auto expectError = [&](const std::string& flags, const std::vector<std::string>& messages) {
    const Result r = run(head + flags);
    EXPECT_EQ(r.status, 1) << flags << "\n" << r.out;
    EXPECT_TRUE(contains(r.out, "endodepth: error: ")) << r.out;
    for (const auto& m : messages)
      EXPECT_TRUE(contains(r.out, m)) << flags << "\nwanted: " << m << "\n" << r.out;
  };
  // weights and gradient files are not checkpoints; a gradient file is not weights either
  SafetensorsFile grad;
  grad.metadata = {{"model", "sttr-light"}, {"weights", "w"}, {"left", "l.png"}, {"right", "r.png"}};
  grad.tensors = readSafetensors(base.final_weights).tensors;
  writeSafetensors(tmp.path / "grad.safetensors", grad);
  expectError("--resume " + base.final_weights.string(), {"not an endodepth checkpoint"});
  expectError("--resume " + (tmp.path / "grad.safetensors").string(),
              {"a gradient file (written by `endodepth grad`), not a checkpoint"});
  expectError("--out " + (tmp.path / "o1").string() + " --init " + (tmp.path / "grad.safetensors").string(),
              {"--init: ", "a gradient file (written by `endodepth grad`), not weights"});
  // weights with a NaN, re-written with a valid checksum
  SafetensorsFile nan = readSafetensors(base.final_weights);
  const std::string name = "regression_head.cal.in_conv.bias";
  ASSERT_TRUE(nan.contains(name));
  std::vector<float> v = nan.tensors[name].toFloat();
  v[0] = std::numeric_limits<float>::quiet_NaN();
  nan.tensors[name] = HostTensor::fromFloat(v, nan.tensors[name].shape);
  writeSafetensors(tmp.path / "nan.safetensors", nan);
  expectError(
      "--out " + (tmp.path / "o2").string() + " --init " + (tmp.path / "nan.safetensors").string(),
      {"--init: " + (tmp.path / "nan.safetensors").string(), "tensor '" + name + "' holds a non-finite"});
  // a corrupt checkpoint named directly: the error names it and points at the newest valid one
  flipBit(runDir / ckptName(2));
  expectError("--resume " + (runDir / ckptName(2)).string(),
              {"--resume " + (runDir / ckptName(2)).string() + ": cannot resume from this file: ",
               "corrupt file: checksum mismatch (expected fnv1a64:",
               "the newest valid checkpoint in its folder is " + (runDir / ckptName(1)).string()});
  // every checkpoint of the folder bad: each listed with its reason
  fs::resize_file(runDir / ckptName(1), 100);
  expectError("--resume " + runDir.string(),
              {"--resume " + runDir.string() + ": none of its 2 checkpoints is usable:", ckptName(1) + ": ",
               ckptName(2) + ": "});
}

// Samples without GT are skipped and counted; a dataset with none that has GT is an error.
TEST(Train, SamplesWithoutGtAreSkippedAndCounted) {
  TmpDir tmp("skip");
  const fs::path data = writeSynth(tmp.path / "syn", 2);
  fs::remove(data / "depth" / "000001.exr");  // sample 1 now has no GT at all
  fs::remove(data / "disparity" / "000001.pfm");
  TrainConfig c = smallConfig(data, tmp.path / "run");
  c.steps = 3;
  c.despecular.method = "classical";  // the stage runs on both views of every sample
  const TrainResult r = runTraining(c);
  EXPECT_EQ(r.final_step, 3);
  // each step needs the one sample with GT, one per epoch: epochs 1 and 2 certainly skipped sample 1
  EXPECT_GE(r.skipped, 2);
  EXPECT_LE(r.skipped, 3);
  const auto [header, rows] = data::CsvLog::read(r.log_csv);
  ASSERT_EQ(rows.size(), 3u);
  const auto col =
      static_cast<std::size_t>(std::find(header.begin(), header.end(), "skipped") - header.begin());
  EXPECT_EQ(rows.back().at(col), static_cast<double>(r.skipped));

  fs::remove(data / "depth" / "000000.exr");
  fs::remove(data / "disparity" / "000000.pfm");
  TrainConfig none = smallConfig(data, tmp.path / "run2");
  none.steps = 1;
  try {
    runTraining(none);
    ADD_FAILURE() << "no sample with GT must be an error";
  } catch (const Error& e) {
    EXPECT_TRUE(contains(e.what(), "no valid GT")) << e.what();
  }
}

// Overfitting one pair: the loss falls; validation on the held-out pair is logged, plotted, and picks the best
// checkpoint.
TEST(Train, LossFallsAndTheRunFolderIsComplete) {
  TmpDir tmp("fit");
  const fs::path data = writeSynth(tmp.path / "syn", 2);
  TrainConfig c = smallConfig(data, tmp.path / "run");
  c.steps = 6;
  c.crop_h = 0;  // the whole 128x192 image
  c.crop_w = 0;
  c.augment = false;
  c.lr = 5e-4f;
  c.val_split = 0.5;  // sample 1 for validation
  c.val_every = 3;
  c.checkpoint_every = 3;
  c.keep_last = 1;
  const TrainResult r = runTraining(c);
  EXPECT_EQ(r.final_step, 6);
  const auto [header, rows] = data::CsvLog::read(r.log_csv);
  ASSERT_EQ(rows.size(), 6u);
  auto col = [&](const char* name) {
    const auto it = std::find(header.begin(), header.end(), name);
    EXPECT_NE(it, header.end()) << name;
    return static_cast<std::size_t>(it - header.begin());
  };
  const std::size_t loss = col("loss"), mae = col("val_mae"), op = col("op");
  const double first = (rows[0][loss] + rows[1][loss]) / 2, last = (rows[4][loss] + rows[5][loss]) / 2;
  EXPECT_LT(last, 0.9 * first) << "loss " << first << " -> " << last;
  EXPECT_TRUE(std::isfinite(rows[0][op]) && rows[0][op] > 0) << "the OP loss is logged";
  EXPECT_TRUE(std::isnan(rows[0][mae]));
  EXPECT_TRUE(std::isnan(rows[1][mae]));
  EXPECT_TRUE(std::isfinite(rows[2][mae]) && rows[2][mae] > 0);
  EXPECT_TRUE(std::isfinite(rows[5][mae]));
  ASSERT_TRUE(r.final_val.valid());
  EXPECT_EQ(r.final_val.frames, 1u);
  EXPECT_NEAR(r.final_val.mae_mm, rows[5][mae], 1e-6 * rows[5][mae]);  // the log has 9 digits
  EXPECT_EQ(r.best_step, rows[2][mae] <= rows[5][mae] ? 3 : 6);
  EXPECT_NEAR(r.best_val.mae_mm, std::min(rows[2][mae], rows[5][mae]), 1e-6 * r.best_val.mae_mm);
  EXPECT_EQ(r.best_checkpoint, c.out / "best.safetensors");
  EXPECT_EQ(readSafetensors(r.best_checkpoint).metadata.at("train.step"), std::to_string(r.best_step));
  EXPECT_EQ(nets::CheckpointKeeper(c.out, 1).list().size(), 1u) << "keep_last 1";
  const cv::Mat png = cv::imread(r.curves_png.string());
  EXPECT_FALSE(png.empty()) << r.curves_png;
  EXPECT_GT(png.cols, 1000);
  nets::Initializer init(0);
  nets::SttrLight m(init);
  EXPECT_NO_THROW(nets::loadSttrWeights(m, r.final_weights));
  EXPECT_TRUE(std::isfinite(r.seconds_per_step));
}

// --val-fill: the validation of the trainer scores the held-out pair as `eval --fill-occluded` does (and
// without it as plain `eval`), and validating either way leaves the training itself untouched.
TEST(Train, ValidationAtFullCoverageMatchesEvalFillOccluded) {
  TmpDir tmp("valfill");
  const fs::path data = writeSynth(tmp.path / "syn", 2);
  const auto ds = data::openDataset(data, "folder");
  const data::Sample held_out = ds->load(1);  // val_split 0.5: the last sample
  ASSERT_TRUE(held_out.hasGt());
  TrainResult runs[2];
  for (int fill = 0; fill < 2; ++fill) {
    TrainConfig c = smallConfig(data, tmp.path / fmt::format("run{}", fill));
    c.steps = 2;
    c.val_split = 0.5;
    c.val_fill = fill == 1;
    runs[fill] = runTraining(c);
    ASSERT_TRUE(runs[fill].final_val.valid());
    eval::SttrPredictor predictor(nets::loadSttrModel(runs[fill].final_weights), "sttr-light", 1.0,
                                  c.val_fill);
    const eval::Prediction p = predictor.predict(held_out);
    const eval::FrameMetrics f = eval::frameMetrics(p.disparity, p.depth, p.occlusion, held_out, 0.0f);
    EXPECT_NEAR(runs[fill].final_val.mae_mm, f.depth.mae(), 1e-9 * f.depth.mae()) << "fill " << fill;
    EXPECT_NEAR(runs[fill].final_val.rmse_mm, f.depth.rmse(), 1e-9 * f.depth.rmse()) << "fill " << fill;
    EXPECT_NEAR(runs[fill].final_val.epe_px, f.disp.epe(), 1e-9 * f.disp.epe()) << "fill " << fill;
    if (fill == 1) {
      EXPECT_EQ(f.depth.invalid_predictions, 0) << "full coverage: every GT pixel has a depth";
    }
  }
  expectSameTensors(runs[0].final_weights, runs[1].final_weights);
  EXPECT_NE(runs[0].final_val.mae_mm, runs[1].final_val.mae_mm) << "the fill changes what is scored";
}

// despecular-train --resume RUN: the same newest-valid choice (a bit-flipped newest checkpoint is skipped with a
// warning) and the uninterrupted run's bits.
TEST(SpecularTrain, ResumeSkipsACorruptNewestCheckpoint) {
  TmpDir tmp("specfallback");
  data::SynthParams p;
  p.kind = data::SynthKind::Endo;
  p.width = 64;
  p.height = 64;
  data::writeSynthDataset(tmp.path / "syn", p, 3, 5, 1);
  SpecularTrainConfig c;
  c.data = tmp.path / "syn";
  c.out = tmp.path / "run";
  c.steps = 2;
  c.crop_h = c.crop_w = 32;
  c.batch = 2;
  c.net.depth = 3;
  c.net.base_channels = 4;
  c.net.max_channels = 8;
  c.checkpoint_every = 1;
  c.keep_last = 5;
  c.quiet = true;
  trainSpecularNet(c);
  const fs::path last = c.out / ckptName(2);
  fs::copy_file(last, tmp.path / "uninterrupted.safetensors");
  flipBit(last);
  c.resume = c.out;
  ::testing::internal::CaptureStderr();
  const SpecularTrainResult r = trainSpecularNet(c);
  const std::string err = ::testing::internal::GetCapturedStderr();
  EXPECT_EQ(r.start_step, 1);
  EXPECT_TRUE(contains(err, "warning: --resume: skipped a checkpoint that does not load: " + last.string()))
      << err;
  EXPECT_TRUE(contains(err, "checksum mismatch")) << err;
  expectSameTensors(last, tmp.path / "uninterrupted.safetensors");
}

// Training's pool policy lasts as long as its TrainingPoolBound (runTraining holds one): with it, a cached 256 MiB
// buffer that the next request cannot reuse is dropped before the driver allocation that would take the pool past
// its high water + 32 MiB; once the last bound ends, everything released stays cached again, as inference wants
// (demo and ablation evaluate in the training's process). Capacities as the pool reports them (guard zones, under
// ENDODEPTH_POOL_GUARD, make them larger than the requests).
TEST(Train, PoolBoundLastsAsLongAsTheTraining) {
  BufferPool& pool = *Context::global().pool();
  const std::size_t mb = std::size_t{1} << 20;
  std::size_t big_cap = 0, small_cap = 0;
  const auto cached_after_two_sizes = [&] {
    pool.trim();
    const cl::Buffer big = pool.acquire(256 * mb, &big_cap);
    pool.release(big, big_cap, 256 * mb);
    const cl::Buffer small = pool.acquire(64 * mb, &small_cap);  // too small to take the 256 MiB buffer
    pool.release(small, small_cap, 64 * mb);
    const std::size_t cached = pool.stats().bytes_cached;
    pool.trim();
    return cached;
  };
  std::size_t cached = cached_after_two_sizes();  // (the capacities are known once it has run)
  EXPECT_EQ(cached, big_cap + small_cap) << "no bound before any training";
  {
    const TrainingPoolBound bound;
    cached = cached_after_two_sizes();
    EXPECT_EQ(cached, small_cap);
    {
      const TrainingPoolBound nested;
      cached = cached_after_two_sizes();
      EXPECT_EQ(cached, small_cap);
    }
    cached = cached_after_two_sizes();
    EXPECT_EQ(cached, small_cap) << "an inner bound's end must not end the outer one";
  }
  cached = cached_after_two_sizes();
  EXPECT_EQ(cached, big_cap + small_cap) << "the bound outlived the training";
  EXPECT_GE(small_cap, 64 * mb);
  EXPECT_LT(small_cap, big_cap);
  Context::global().finish();
}

}  // namespace
}  // namespace endodepth::train
