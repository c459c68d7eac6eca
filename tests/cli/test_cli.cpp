// The endodepth command as a user runs it: exit codes, help, errors, and the cross-process kernel cache.
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <string>

#include "tests/support/cli_run.h"

#ifndef ENDODEPTH_BINARY
#define ENDODEPTH_BINARY "endodepth"
#endif

namespace fs = std::filesystem;

namespace {

using Result = endodepth::testing::CliResult;

Result run(const std::string& args, const std::string& env = "") {
  return endodepth::testing::runCli(ENDODEPTH_BINARY, args, env);
}

TEST(Cli, VersionAndHelp) {
  const Result v = run("--version");
  EXPECT_EQ(v.status, 0);
  EXPECT_NE(v.out.find("endodepth 0."), std::string::npos) << v.out;
  const Result h = run("--help");
  EXPECT_EQ(h.status, 0);
  for (const char* sub : {"devices", "selftest", "demo", "train", "eval", "ablation"}) {
    EXPECT_NE(h.out.find(sub), std::string::npos) << h.out;
    const Result s = run(std::string(sub) + " --help");
    EXPECT_EQ(s.status, 0) << sub;
    EXPECT_NE(s.out.find("--device"), std::string::npos) << s.out;
  }
}

TEST(Cli, NoOrUnknownSubcommandFails) {
  EXPECT_NE(run("").status, 0);
  EXPECT_NE(run("frobnicate").status, 0);
  EXPECT_NE(run("selftest --steps -3").status, 0);
  EXPECT_NE(run("demo --steps -3").status, 0);
}

TEST(Cli, DevicesListsEveryField) {
  const Result r = run("devices");
  ASSERT_EQ(r.status, 0) << r.out;
  for (const char* field :
       {"vendor", "driver", "compute units", "global memory", "local memory", "OpenCL C", "selected:"}) {
    EXPECT_NE(r.out.find(field), std::string::npos) << field << "\n" << r.out;
  }
}

TEST(Cli, BadDeviceChoiceIsAClearError) {
  for (const std::string& args :
       {std::string("devices --device 7:7"), std::string("selftest --device 7:7 --steps 1")}) {
    const Result r = run(args);
    EXPECT_EQ(r.status, 1) << r.out;
    EXPECT_NE(r.out.find("device '7:7' matches no OpenCL device"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("0:0"), std::string::npos) << "lists what exists: " << r.out;
  }
  const Result e = run("devices", "ENDODEPTH_DEVICE=bogus");
  EXPECT_EQ(e.status, 1);
  EXPECT_NE(e.out.find("'bogus' is not a valid device choice"), std::string::npos) << e.out;
}

TEST(Cli, SelftestTrainsAndProfiles) {
  const Result r = run("selftest --steps 60 --profile");
  ASSERT_EQ(r.status, 0) << r.out;
  EXPECT_NE(r.out.find("selftest OK"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("ETA"), std::string::npos);
  EXPECT_NE(r.out.find("gemm_"), std::string::npos) << "the profile table lists kernels: " << r.out;
  EXPECT_NE(r.out.find("adamw_step"), std::string::npos);
}

// Few steps are judged by the loss having fallen (the convergence check needs more steps), never as broken kernels.
TEST(Cli, SelftestWithFewStepsJudgesTheLossHonestly) {
  for (const char* steps : {"1", "3"}) {
    const Result r = run(std::string("selftest --steps ") + steps);
    ASSERT_EQ(r.status, 0) << r.out;
    EXPECT_NE(r.out.find("selftest OK (the loss fell; the convergence check needs --steps >= 50)"),
              std::string::npos)
        << r.out;
    EXPECT_EQ(r.out.find("broken"), std::string::npos) << r.out;
  }
  const Result h = run("selftest --help");
  EXPECT_NE(h.out.find("from 50 steps on"), std::string::npos) << h.out;
}

TEST(Cli, MissingKernelFolderIsAClearError) {
  const Result r = run("selftest --steps 1", "ENDODEPTH_KERNELS=/nonexistent/kernels");
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.out.find("ENDODEPTH_KERNELS='/nonexistent/kernels' is not a directory"), std::string::npos)
      << r.out;
}

TEST(Cli, CompiledKernelsPersistAcrossProcessesInPoclCache) {
  if (run("devices").out.find("selected: [0:0] pthread") == std::string::npos &&
      run("devices").out.find("Portable Computing Language") == std::string::npos) {
    GTEST_SKIP() << "not running on PoCL; the NVIDIA driver keeps its own cache (~/.nv/ComputeCache)";
  }
  const fs::path cache = fs::temp_directory_path() / ("endodepth_pocl_cache_" + std::to_string(::getpid()));
  fs::remove_all(cache);
  fs::create_directories(cache);
  const std::string env = "POCL_CACHE_DIR=" + cache.string() + " ENDODEPTH_DEVICE=pocl";
  ASSERT_EQ(run("selftest --steps 30", env).status, 0);
  std::size_t files = 0;
  for (const auto& e : fs::recursive_directory_iterator(cache)) files += e.is_regular_file() ? 1 : 0;
  EXPECT_GT(files, 0u) << "PoCL wrote compiled programs to POCL_CACHE_DIR";
  ASSERT_EQ(run("selftest --steps 30", env).status, 0) << "a second process runs from the cache";
  fs::remove_all(cache);
}

}  // namespace
