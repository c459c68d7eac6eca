// Data-parallel training on MPI (train/distributed.h, docs/distributed.md), through `mpirun -np 2
// --oversubscribe endodepth train ...` with one PoCL thread per rank, on a small synthetic set:
//   - equivalence: 2 ranks with a global batch of 2 train as one process with the same batch in micro-batches
//     of 1 (each micro-batch, like each rank, has its own BatchNorm statistics);
//   - resume: a 2-rank run stopped and resumed gives the uninterrupted 2-rank run's weights bit for bit;
//   - failure: a killed rank, and a non-finite loss on one rank, end the job with a non-zero exit within a
//     bounded time, and the last checkpoint still loads;
//   - bad launches: ranks that disagree on the flags, a device list shorter than the ranks, a batch that the
//     ranks cannot share.
// Skipped when the build has no MPI or no mpirun is found.
#include <fmt/format.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "nets/checkpoint.h"
#include "nets/module.h"
#include "nets/sttr.h"
#include "runtime/optim.h"
#include "tests/support/cli_run.h"
#include "tests/support/fixtures.h"
#include "train/distributed.h"

#ifndef ENDODEPTH_BINARY
#define ENDODEPTH_BINARY "endodepth"
#endif
#ifndef ENDODEPTH_MPIEXEC
#define ENDODEPTH_MPIEXEC ""
#endif

namespace endodepth {
namespace {

namespace fs = std::filesystem;

std::string mpirun() {
  std::string m = ENDODEPTH_MPIEXEC;
  if (m.empty()) return m;
  // CI runs as root: Open MPI refuses that without being told.
  m += " --oversubscribe";
  if (::geteuid() == 0) m += " --allow-run-as-root";
  for (const char* v :
       {"ENDODEPTH_POOL_GUARD", "POCL_CACHE_DIR", "ENDODEPTH_DEBUG_NAN_STEP", "ENDODEPTH_DEBUG_NAN_RANK"}) {
    if (std::getenv(v) != nullptr) m += fmt::format(" -x {}", v);
  }
  m += " -x POCL_MAX_PTHREAD_COUNT=1";
  return m;
}

testing::CliResult sh(const std::string& command) {
  // runCli prepends `env` to the binary; here the "binary" is the whole mpirun line.
  return testing::runCli("POCL_MAX_PTHREAD_COUNT=1 " + command, "", "", true);
}

class Distributed : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = fs::temp_directory_path() / ("endodepth_mpi_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    const auto r = testing::runCli(ENDODEPTH_BINARY, fmt::format("synth --out {} --count 4 --size 160x128 "
                                                                 "--seed 5 --quiet",
                                                                 (dir_ / "data").string()));
    ASSERT_EQ(r.status, 0) << r.out;
  }
  static void TearDownTestSuite() { fs::remove_all(dir_); }
  void SetUp() override {
    if (!train::builtWithMpi() || mpirun().empty()) GTEST_SKIP() << "this build has no MPI, or no mpirun";
    ::unsetenv("ENDODEPTH_DEBUG_NAN_STEP");
    ::unsetenv("ENDODEPTH_DEBUG_NAN_RANK");
    ::unsetenv("ENDODEPTH_DEBUG_FAIL_STEP");
  }
  static std::string trainArgs(const std::string& out, int steps, const std::string& extra = "",
                               const std::string& lr = "1e-4", int batch = 2) {
    return fmt::format(
        "train --dataset synthetic --data {} --crop 128x128 --batch {} --steps {} --seed 3 "
        "--lr {} --no-augment --checkpoint-every 1 --keep 10 --quiet --out {} {}",
        (dir_ / "data").string(), batch, steps, lr, (dir_ / out).string(), extra);
  }
  static testing::CliResult single(const std::string& args) {
    return sh(fmt::format("{} {}", ENDODEPTH_BINARY, args));
  }
  static testing::CliResult ranks(int n, const std::string& args) {
    return sh(fmt::format("{} -np {} {} {}", mpirun(), n, ENDODEPTH_BINARY, args));
  }
  static std::vector<std::vector<float>> weights(const fs::path& file) {
    const auto model = nets::loadSttrModel(file);
    std::vector<std::vector<float>> out;
    for (const auto& [name, p] : model->namedParameters()) out.push_back(p.toHost());
    return out;
  }
  // Column `col` of log.csv (3 = loss, 14 = val_mae), one value per row that has it.
  static std::vector<double> losses(const fs::path& log, int col = 3) {
    std::ifstream in(log);
    std::string line;
    std::getline(in, line);  // header: step,epoch,lr,loss,...
    std::vector<double> out;
    while (std::getline(in, line)) {
      std::stringstream ss(line);
      std::string cell;
      for (int c = 0; c <= col && std::getline(ss, cell, ','); ++c) {
        if (c == col && !cell.empty()) out.push_back(std::stod(cell));
      }
    }
    return out;
  }
  static fs::path dir_;
};
fs::path Distributed::dir_;

// The largest |a - b| over every tensor, and the same relative to each tensor's largest |a|.
struct Diff {
  double abs = 0, rel = 0;
};
Diff compare(const std::vector<std::vector<float>>& a, const std::vector<std::vector<float>>& b) {
  Diff d;
  EXPECT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size() && i < b.size(); ++i) {
    EXPECT_EQ(a[i].size(), b[i].size());
    double scale = 0, worst = 0;
    for (std::size_t k = 0; k < a[i].size() && k < b[i].size(); ++k) {
      scale = std::max(scale, std::abs(double(a[i][k])));
      worst = std::max(worst, std::abs(double(a[i][k]) - double(b[i][k])));
    }
    d.abs = std::max(d.abs, worst);
    if (scale > 0) d.rel = std::max(d.rel, worst / scale);
  }
  return d;
}

// AdamW's first moments in a checkpoint: after step 1 they are 0.1 x the clipped gradient of step 1.
std::vector<std::vector<float>> firstMoments(const fs::path& ckpt) {
  nets::Initializer init(0);
  nets::SttrLight model(init);
  AdamW opt(model.parameters(), {});
  nets::loadCheckpoint(ckpt, model, opt);
  std::vector<std::vector<float>> out;
  for (const auto& st : opt.state()) out.push_back(st.m.defined() ? st.m.toHost() : std::vector<float>{});
  return out;
}

TEST_F(Distributed, TwoRanksTrainAsOneProcessWithMicroBatchesOfOne) {
  const auto one = single(trainArgs("one", 3, "--micro-batch 1"));
  ASSERT_EQ(one.status, 0) << one.out << one.err;
  const auto two = ranks(2, trainArgs("two", 3));
  ASSERT_EQ(two.status, 0) << two.out << two.err;
  // Step 1 starts from the same weights on the same two samples: the same loss (rank 0 logs the whole batch's),
  // and the same gradient up to float summation order: the single process adds the two micro-batches' terms of
  // a weight into one sum in tape order, the ranks sum each half and then the halves (MPI_Allreduce).
  const std::vector<double> l1 = losses(dir_ / "one" / "log.csv"), l2 = losses(dir_ / "two" / "log.csv");
  ASSERT_EQ(l1.size(), 3U);
  ASSERT_EQ(l2.size(), 3U);
  EXPECT_NEAR(l2[0], l1[0], 1e-6 * std::abs(l1[0]));
  const Diff grad = compare(firstMoments(dir_ / "one" / "ckpt_00000001.safetensors"),
                            firstMoments(dir_ / "two" / "ckpt_00000001.safetensors"));
  EXPECT_LT(grad.rel, 1e-5) << "gradient of step 1, relative to each tensor's largest entry";
  // Later steps: AdamW divides by the root of the second moment, so a weight whose gradient is at rounding level
  // moves by up to lr either way: after k steps the bound is 2 k lr, and the losses follow the weights.
  for (std::size_t i = 1; i < 3; ++i) EXPECT_NEAR(l2[i], l1[i], 1e-3 * std::abs(l1[i])) << "step " << i + 1;
  const Diff w =
      compare(weights(dir_ / "one" / "final.safetensors"), weights(dir_ / "two" / "final.safetensors"));
  EXPECT_LT(w.abs, 2 * 3 * 1e-4) << "largest weight difference after 3 steps of lr 1e-4";
  // The ranks themselves stay identical: the checksums at the start and after every step agree.
  const auto checked = ranks(2, trainArgs("checked", 2, "--check-weights-every 1"));
  EXPECT_EQ(checked.status, 0) << checked.out << checked.err;
  fmt::print("equivalence: loss step 1 {:.3g} rel, gradient {:.3g} rel, weights after 3 steps {:.3g} abs\n",
             std::abs(l2[0] - l1[0]) / std::abs(l1[0]), grad.rel, w.abs);
}

TEST_F(Distributed, ShardedValidationGivesTheOneProcessFigures) {
  // Two pairs train, two validate: each rank evaluates one, the pixel sums are reduced. A learning rate of 1e-12
  // keeps the weights of the two runs equal to far below what a prediction notices (AdamW moves each by at most
  // ~lr), so the figures must agree to float precision.
  const auto one = single(trainArgs("val1", 1, "--micro-batch 1 --val-split 0.5 --val-every 1", "1e-12"));
  ASSERT_EQ(one.status, 0) << one.out << one.err;
  const auto two = ranks(2, trainArgs("val2", 1, "--val-split 0.5 --val-every 1", "1e-12"));
  ASSERT_EQ(two.status, 0) << two.out << two.err;
  for (int col : {14, 15, 16, 17}) {  // val_mae, val_rmse, val_epe, val_bad3
    const std::vector<double> a = losses(dir_ / "val1" / "log.csv", col),
                              b = losses(dir_ / "val2" / "log.csv", col);
    ASSERT_EQ(a.size(), 1U);
    ASSERT_EQ(b.size(), 1U);
    EXPECT_NEAR(b[0], a[0], 1e-5 * std::abs(a[0]) + 1e-9) << "log.csv column " << col;
  }
}

TEST_F(Distributed, AResumedTwoRankRunGivesTheUninterruptedWeights) {
  const auto whole = ranks(2, trainArgs("whole", 4));
  ASSERT_EQ(whole.status, 0) << whole.out << whole.err;
  const auto first = ranks(2, trainArgs("part", 2));
  ASSERT_EQ(first.status, 0) << first.out << first.err;
  const auto rest =
      ranks(2, fmt::format("train --dataset synthetic --data {} --crop 128x128 --batch 2 --steps 4 "
                           "--seed 3 --lr 1e-4 --no-augment --checkpoint-every 1 --keep 10 --quiet "
                           "--resume {}",
                           (dir_ / "data").string(), (dir_ / "part").string()));
  ASSERT_EQ(rest.status, 0) << rest.out << rest.err;
  EXPECT_EQ(weights(dir_ / "whole" / "final.safetensors"), weights(dir_ / "part" / "final.safetensors"));
  // Resumed by one process: it continues, and says that the split of the batches changed.
  const auto alone =
      single(fmt::format("train --dataset synthetic --data {} --crop 128x128 --batch 2 --steps 5 "
                         "--seed 3 --lr 1e-4 --no-augment --checkpoint-every 1 --keep 10 --quiet "
                         "--resume {}",
                         (dir_ / "data").string(), (dir_ / "part").string()));
  EXPECT_EQ(alone.status, 0) << alone.out << alone.err;
  EXPECT_NE(alone.err.find("written by a run on 2 rank(s) and this one has 1"), std::string::npos)
      << alone.err;
}

TEST_F(Distributed, ANonFiniteLossOnOneRankStopsEveryRank) {
  ::setenv("ENDODEPTH_DEBUG_NAN_STEP", "2", 1);
  ::setenv("ENDODEPTH_DEBUG_NAN_RANK", "2", 1);  // rank 1 alone
  const auto t0 = std::chrono::steady_clock::now();
  const auto r = ranks(2, trainArgs("nan", 5));
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_NE(r.status, 0);
  EXPECT_NE(r.err.find("non-finite loss"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("step 2"), std::string::npos) << r.err;
  EXPECT_LT(s, 120.0);
  // The checkpoint of step 1 is there and loads.
  EXPECT_NO_THROW(nets::verifyCheckpoint(dir_ / "nan" / "ckpt_00000001.safetensors"));
  EXPECT_FALSE(fs::exists(dir_ / "nan" / "ckpt_00000002.safetensors"));
}

TEST_F(Distributed, AnErrorOnOneRankStopsEveryRank) {
  ::setenv("ENDODEPTH_DEBUG_FAIL_STEP", "3", 1);
  ::setenv("ENDODEPTH_DEBUG_NAN_RANK", "2", 1);  // rank 1 alone; rank 0 would wait for it in the reduction
  const auto t0 = std::chrono::steady_clock::now();
  const auto r = ranks(2, trainArgs("fail", 5));
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_NE(r.status, 0);
  EXPECT_NE(r.err.find("error (rank 1 of 2): step 3: a failure on this rank"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("stopping every rank"), std::string::npos) << r.err;
  EXPECT_LT(s, 120.0);
  // Rank 0 wrote step 1's checkpoint before it took part in step 2's reduction; step 2's may have been cut off by
  // the abort (then its temporary is all that is left: the writes are atomic). The newest that verifies loads.
  EXPECT_NO_THROW(nets::verifyCheckpoint(dir_ / "fail" / "ckpt_00000001.safetensors"));
  const std::optional<fs::path> last = nets::CheckpointKeeper(dir_ / "fail", 10).latestValid();
  ASSERT_TRUE(last.has_value());
  EXPECT_NO_THROW(nets::loadSttrModel(*last));
}

TEST_F(Distributed, AKilledRankEndsTheJobAndTheLastCheckpointLoads) {
  const fs::path out = dir_ / "killed";
  const std::string cmd =
      fmt::format("POCL_MAX_PTHREAD_COUNT=1 {} -np 2 {} {} > {} 2>&1", mpirun(), ENDODEPTH_BINARY,
                  trainArgs("killed", 500), (dir_ / "killed.log").string());
  const pid_t job = ::fork();
  ASSERT_GE(job, 0);
  if (job == 0) {
    ::execl("/bin/sh", "sh", "-c", cmd.c_str(), static_cast<char*>(nullptr));
    ::_exit(127);
  }
  // Wait for the first checkpoint, then kill rank 1 (the process of the run that is not mpirun and not rank 0:
  // the ranks' command lines are alike, so take the second endodepth process).
  auto wait_for = [&](auto pred, double seconds) {
    const auto t0 = std::chrono::steady_clock::now();
    while (!pred()) {
      if (std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() > seconds)
        return false;
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    return true;
  };
  const bool started = wait_for([&] { return fs::exists(out / "ckpt_00000001.safetensors"); }, 180);
  std::vector<pid_t> pids;
  {
    const auto ps = testing::runCli(
        "pgrep", fmt::format("-f -- '^{} train .*--out {}( |$)'", ENDODEPTH_BINARY, out.string()));
    std::stringstream ss(ps.out);
    pid_t p = 0;
    while (ss >> p) pids.push_back(p);
  }
  if (!started || pids.size() != 2) {
    for (pid_t p : pids) ::kill(p, SIGKILL);
    ::kill(job, SIGKILL);
    ::waitpid(job, nullptr, 0);
    FAIL() << "the run did not start as expected (checkpoint: " << started << ", ranks found: " << pids.size()
           << "): " << testing::readFileBytes(dir_ / "killed.log");
  }
  ::kill(pids[1], SIGKILL);
  const auto t0 = std::chrono::steady_clock::now();
  int status = 0;
  const bool ended = wait_for([&] { return ::waitpid(job, &status, WNOHANG) == job; }, 60);
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (!ended) {
    for (pid_t p : pids) ::kill(p, SIGKILL);
    ::kill(job, SIGKILL);
    ::waitpid(job, &status, 0);
  }
  ASSERT_TRUE(ended) << "the job was still running 60 s after a rank was killed";
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) != 0) << testing::readFileBytes(dir_ / "killed.log");
  EXPECT_LT(s, 60.0);
  const std::optional<fs::path> last = nets::CheckpointKeeper(out, 10).latestValid();
  ASSERT_TRUE(last.has_value());
  EXPECT_NO_THROW(nets::loadSttrModel(*last));
}

TEST_F(Distributed, BadLaunchesAreClearErrors) {
  // The ranks disagree on a flag (an MPMD launch with two command lines).
  const auto lr =
      sh(fmt::format("{} -np 1 {} {} : -np 1 {} {}", mpirun(), ENDODEPTH_BINARY, trainArgs("disagree", 2),
                     ENDODEPTH_BINARY, trainArgs("disagree", 2, "", "2e-4")));
  EXPECT_NE(lr.status, 0);
  EXPECT_NE(lr.err.find("the ranks disagree on the flags"), std::string::npos) << lr.err;
  EXPECT_NE(lr.err.find("lr"), std::string::npos) << lr.err;
  EXPECT_FALSE(fs::exists(dir_ / "disagree"));
  // Fewer devices than ranks.
  const auto dev = ranks(2, trainArgs("devices", 2, "--rank-devices 0:0"));
  EXPECT_NE(dev.status, 0);
  EXPECT_NE(dev.err.find("--rank-devices 0:0: names 1 device(s) for 2 ranks"), std::string::npos) << dev.err;
  const auto nodev = ranks(2, trainArgs("devices", 2, "--rank-devices 0:0,7:7"));
  EXPECT_NE(nodev.status, 0);
  EXPECT_NE(nodev.err.find("rank 1"), std::string::npos) << nodev.err;
  EXPECT_NE(nodev.err.find("matches no OpenCL device"), std::string::npos) << nodev.err;
  // A global batch the ranks cannot share.
  const auto batch = ranks(2, trainArgs("batch", 2, "", "1e-4", 3));
  EXPECT_NE(batch.status, 0);
  EXPECT_NE(batch.err.find("multiple of the 2 ranks"), std::string::npos) << batch.err;
  EXPECT_FALSE(fs::exists(dir_ / "devices"));
  EXPECT_FALSE(fs::exists(dir_ / "batch"));
}

}  // namespace
}  // namespace endodepth
