// Program building, caching, build errors, profiling and launch counts.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "runtime/context.h"
#include "runtime/error.h"

namespace fs = std::filesystem;

namespace endodepth {
namespace {

TEST(Context, ProgramsAreBuiltOncePerFileAndOptions) {
  auto& ctx = Context::global();
  ctx.kernel("elementwise.cl", "add_fwd");
  const int builds = ctx.programBuilds();
  ctx.kernel("elementwise.cl", "add_fwd");
  ctx.kernel("elementwise.cl", "relu_fwd");  // same program, another kernel
  EXPECT_EQ(ctx.programBuilds(), builds);
  ctx.kernel("elementwise.cl", "add_fwd", "-DENDODEPTH_TEST_OPTION=1");  // other options: another program
  EXPECT_EQ(ctx.programBuilds(), builds + 1);
  ctx.kernel("elementwise.cl", "add_fwd", "-DENDODEPTH_TEST_OPTION=1");
  EXPECT_EQ(ctx.programBuilds(), builds + 1);
}

TEST(Context, BuildOptionsCarryTheDevicesClStd) {
  auto& ctx = Context::global();
  const std::string opts = ctx.buildOptions("-DX=1");
  EXPECT_EQ(opts.rfind(clStdOption(ctx.device().opencl_c_version), 0), 0u) << opts;
  EXPECT_NE(opts.find("-DX=1"), std::string::npos);
}

TEST(Context, BrokenKernelReportsFileKernelDeviceAndWholeLog) {
  const fs::path dir = fs::temp_directory_path() / ("endodepth_broken_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  std::ofstream(dir / "broken_for_test.cl") << "// a deliberately broken kernel\n"
                                               "__kernel void broken_k(__global float* x) {\n"
                                               "  x[0] = endodepth_undefined_symbol;\n"
                                               "}\n";
  ::setenv("ENDODEPTH_KERNELS", dir.c_str(), 1);
  auto& ctx = Context::global();
  for (int attempt = 0; attempt < 2; ++attempt) {  // a failed build is not cached as a success
    try {
      ctx.kernel("broken_for_test.cl", "broken_k");
      FAIL() << "the broken kernel built";
    } catch (const BuildError& e) {
      const std::string msg = e.what();
      EXPECT_NE(msg.find((dir / "broken_for_test.cl").string()), std::string::npos) << msg;
      EXPECT_NE(msg.find("'broken_k'"), std::string::npos) << msg;
      EXPECT_NE(msg.find(ctx.device().name), std::string::npos) << msg;
      EXPECT_NE(msg.find("endodepth_undefined_symbol"), std::string::npos)
          << "the log names the culprit: " << msg;
      EXPECT_NE(msg.find("broken_for_test.cl:3"), std::string::npos)
          << "#line maps errors to the file: " << msg;
      EXPECT_NE(msg.find("--- build log ---"), std::string::npos);
      EXPECT_NE(msg.find("-cl-std="), std::string::npos) << "the options are reported";
      EXPECT_FALSE(e.log().empty());
    }
  }
  ::unsetenv("ENDODEPTH_KERNELS");
  fs::remove_all(dir);
}

TEST(Context, UnknownKernelNameIsAnError) {
  try {
    Context::global().kernel("elementwise.cl", "no_such_kernel");
    FAIL();
  } catch (const Error& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("no_such_kernel"), std::string::npos) << msg;
    EXPECT_NE(msg.find("elementwise.cl"), std::string::npos) << msg;
  }
}

TEST(Context, ProfilerTimesEveryLaunchPerKernel) {
  Context ctx(ContextOptions{"", true});
  ASSERT_TRUE(ctx.profiler().enabled());
  const int n = 1 << 16;
  cl::Buffer buf(ctx.clContext(), CL_MEM_READ_WRITE, n * sizeof(float));
  for (int i = 0; i < 3; ++i)
    ctx.run({"elementwise.cl", "fill"}, cl::NDRange(n), cl::NDRange(64), buf, n, 2.0f);
  std::vector<float> host(n);
  ctx.queue().enqueueReadBuffer(buf, CL_TRUE, 0, n * sizeof(float), host.data());
  EXPECT_EQ(host[n - 1], 2.0f);
  const auto timings = ctx.profiler().timings();
  ASSERT_EQ(timings.size(), 1u);
  EXPECT_EQ(timings[0].name, "fill");
  EXPECT_EQ(timings[0].calls, 3u);
  EXPECT_GT(timings[0].total_ms, 0.0);
  const std::string table = ctx.profiler().report();
  EXPECT_NE(table.find("fill"), std::string::npos);
  EXPECT_NE(table.find("all kernels"), std::string::npos);
}

TEST(Context, CountingNamesEveryLaunchWithoutEvents) {
  auto& ctx = Context::global();  // no profiling queue needed
  const int n = 100;
  cl::Buffer buf(ctx.clContext(), CL_MEM_READ_WRITE, n * sizeof(float));
  ctx.profiler().reset();
  ctx.profiler().setCounting(true);
  for (int i = 0; i < 2; ++i) launch1d({"elementwise.cl", "fill"}, n, 64, buf, n, 1.0f);
  launch1d({"elementwise.cl", "fill"}, 0, 64, buf, 0, 1.0f);  // empty: not launched, not counted
  ctx.profiler().setCounting(false);
  launch1d({"elementwise.cl", "fill"}, n, 64, buf, n, 1.0f);
  ctx.finish();
  const auto counts = ctx.profiler().counts();
  ctx.profiler().reset();
  ASSERT_EQ(counts.size(), 1u);
  EXPECT_EQ(counts.begin()->first, "fill");
  EXPECT_EQ(counts.begin()->second, 2u);
}

TEST(Context, EmptyRangeLaunchesNothing) {
  auto& ctx = Context::global();
  cl::Buffer buf(ctx.clContext(), CL_MEM_READ_WRITE, 64);
  EXPECT_NO_THROW(ctx.run({"elementwise.cl", "fill"}, cl::NDRange(0), cl::NDRange(64), buf, 0, 1.0f));
}

TEST(Context, ConfigureAfterCreationWithOtherOptionsThrows) {
  Context::global();
  EXPECT_THROW(Context::configure(ContextOptions{"9:9", true}), Error);
}

}  // namespace
}  // namespace endodepth
