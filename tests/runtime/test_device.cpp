// Device discovery and choice.
#include <gtest/gtest.h>

#include <cstdlib>

#include "runtime/device.h"
#include "runtime/error.h"
#include "runtime/gemm_tuning.h"

namespace endodepth {
namespace {

DeviceInfo fake(int p, int d, const char* platform, const char* name, bool gpu) {
  DeviceInfo x;
  x.platform_index = p;
  x.device_index = d;
  x.platform_name = platform;
  x.platform_vendor = platform;
  x.name = name;
  x.vendor = name;
  x.is_gpu = gpu;
  x.is_cpu = !gpu;
  return x;
}

std::vector<DeviceInfo> machine() {
  return {fake(0, 0, "Portable Computing Language", "pthread-skylake", false),
          fake(1, 0, "NVIDIA CUDA", "NVIDIA H100", true), fake(1, 1, "NVIDIA CUDA", "NVIDIA H100 #2", true)};
}

TEST(DeviceChoice, ByTypeVendorAndIndex) {
  const auto devs = machine();
  EXPECT_EQ(selectFrom(devs, "cpu").name, "pthread-skylake");
  EXPECT_EQ(selectFrom(devs, "gpu").name, "NVIDIA H100");
  EXPECT_EQ(selectFrom(devs, "GPU").name, "NVIDIA H100");
  EXPECT_EQ(selectFrom(devs, "pocl").name, "pthread-skylake");
  EXPECT_EQ(selectFrom(devs, "nvidia").name, "NVIDIA H100");
  EXPECT_EQ(selectFrom(devs, "1:1").name, "NVIDIA H100 #2");
  EXPECT_EQ(selectFrom(devs, " 0:0 ").name, "pthread-skylake");
  EXPECT_EQ(selectFrom(devs, "").name, "NVIDIA H100") << "the default prefers a GPU";
}

TEST(DeviceChoice, MatchingDevicesForRanks) {
  const auto devs = machine();
  auto names = [](const std::vector<DeviceInfo>& m) {
    std::vector<std::string> n;
    for (const auto& d : m) n.push_back(d.name);
    return n;
  };
  EXPECT_EQ(names(matchingDevices(devs, "gpu")), (std::vector<std::string>{"NVIDIA H100", "NVIDIA H100 #2"}));
  EXPECT_EQ(names(matchingDevices(devs, "")), names(matchingDevices(devs, "gpu"))) << "empty: every GPU";
  EXPECT_EQ(names(matchingDevices(devs, "cpu")), (std::vector<std::string>{"pthread-skylake"}));
  EXPECT_EQ(names(matchingDevices(devs, "1:1")), (std::vector<std::string>{"NVIDIA H100 #2"}));
  auto cpu_only = devs;
  cpu_only.resize(1);
  EXPECT_EQ(names(matchingDevices(cpu_only, "")), (std::vector<std::string>{"pthread-skylake"}));
  EXPECT_THROW(matchingDevices(cpu_only, "gpu"), Error);
  EXPECT_THROW(matchingDevices(devs, "7:7"), Error);
}

TEST(DeviceChoice, DefaultWithoutGpuIsFirstDevice) {
  auto devs = machine();
  devs.resize(1);
  EXPECT_EQ(selectFrom(devs, "").name, "pthread-skylake");
}

TEST(DeviceChoice, NoMatchListsWhatExists) {
  auto devs = machine();
  devs.resize(1);
  for (const char* bad : {"gpu", "nvidia", "2:0", "0:5", "fpga", "1-2"}) {
    try {
      selectFrom(devs, bad);
      FAIL() << "expected an error for " << bad;
    } catch (const Error& e) {
      const std::string msg = e.what();
      EXPECT_NE(msg.find(std::string("'") + bad + "'"), std::string::npos) << msg;
      EXPECT_NE(msg.find("0:0  pthread-skylake"), std::string::npos)
          << "the message lists the devices: " << msg;
    }
  }
}

TEST(DeviceChoice, EnvironmentVariableIsTheFallback) {
  ::setenv("ENDODEPTH_DEVICE", "nvidia", 1);
  EXPECT_EQ(effectiveDeviceSpec(""), "nvidia");
  EXPECT_EQ(effectiveDeviceSpec("cpu"), "cpu") << "an explicit --device wins";
  ::unsetenv("ENDODEPTH_DEVICE");
  EXPECT_EQ(effectiveDeviceSpec(""), "");
}

TEST(DeviceChoice, ClStdFromDeviceOpenClCVersion) {
  EXPECT_EQ(clStdOption("OpenCL C 1.2 PoCL"), "-cl-std=CL1.2");
  EXPECT_EQ(clStdOption("OpenCL C 3.0 "), "-cl-std=CL3.0");
  EXPECT_EQ(clStdOption("OpenCL C 1.2 "), "-cl-std=CL1.2");
  EXPECT_THROW(clStdOption("garbage"), Error);
}

TEST(DeviceDiscovery, SeesAtLeastOneRealDevice) {
  const auto devs = listDevices();
  ASSERT_FALSE(devs.empty());
  for (const auto& d : devs) {
    EXPECT_FALSE(d.name.empty());
    EXPECT_GT(d.compute_units, 0u);
    EXPECT_GT(d.global_mem_bytes, 0u);
    EXPECT_NO_THROW(clStdOption(d.opencl_c_version)) << d.opencl_c_version;
  }
  const std::string table = formatDeviceTable(devs);
  EXPECT_NE(table.find("OpenCL C"), std::string::npos);
  EXPECT_NE(table.find("compute units"), std::string::npos);
}

}  // namespace
}  // namespace endodepth

namespace endodepth {
namespace {

TEST(GemmTuning, ParsesVariantsAndRejectsGarbage) {
  EXPECT_EQ(parseGemmConfig("naive").variant, "naive");
  const GemmConfig p = parseGemmConfig("packed:6x48x2");
  EXPECT_EQ(p.variant, "packed");
  EXPECT_EQ(p.mr, 6);
  EXPECT_EQ(p.nr, 48);
  EXPECT_EQ(p.ku, 2);
  EXPECT_EQ(p.describe(), "packed:6x48x2");
  EXPECT_NE(p.buildOptions().find("-DGEMM_NR=48"), std::string::npos);
  const GemmConfig d = parseGemmConfig("packed:8x32x4:d256:a0");
  EXPECT_EQ(d.direct_b_max_m, 256);
  EXPECT_EQ(d.direct_a_max_nt, 0);
  EXPECT_EQ(d.describe(), "packed:8x32x4:d256:a0");
  EXPECT_EQ(parseGemmConfig("packed:8x32x4:a7").direct_a_max_nt, 7);
  EXPECT_EQ(parseGemmConfig("packed:8x32x4:a7").direct_b_max_m, 0);
  EXPECT_EQ(parseGemmConfig("local").kb, 16);
  EXPECT_EQ(parseGemmConfig("local:8").describe(), "local:8");
  for (const char* bad : {"packed:8x20x4", "packed:0x32x4", "fast", "local:0", "packed:8x32",
                          "packed:8x32x4:a", "packed:8x32x4:a1:d2"}) {
    EXPECT_THROW(parseGemmConfig(bad), Error) << bad;
  }
}

TEST(GemmTuning, DefaultsByDeviceType) {
  DeviceInfo cpu;
  cpu.is_cpu = true;
  cpu.name = "some-cpu";
  DeviceInfo gpu;
  gpu.is_gpu = true;
  gpu.name = "some-gpu";
  ::unsetenv("ENDODEPTH_GEMM");
  EXPECT_EQ(gemmConfigFor(cpu).variant, "packed");
  EXPECT_EQ(gemmConfigFor(gpu).variant, "local");
  ::setenv("ENDODEPTH_GEMM", "naive", 1);
  EXPECT_EQ(gemmConfigFor(gpu).variant, "naive");
  ::unsetenv("ENDODEPTH_GEMM");
}

}  // namespace
}  // namespace endodepth
