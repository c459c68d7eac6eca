#include "runtime/device.h"

#include <fmt/format.h>

#include <algorithm>
#include <cctype>
#include <cstdlib>
#include <regex>

#include "runtime/error.h"

namespace endodepth {
namespace {

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

std::string trim(std::string s) {
  while (!s.empty() && (s.back() == '\0' || std::isspace(static_cast<unsigned char>(s.back())))) s.pop_back();
  std::size_t b = 0;
  while (b < s.size() && std::isspace(static_cast<unsigned char>(s[b]))) ++b;
  return s.substr(b);
}

std::string listing(const std::vector<DeviceInfo>& devices) {
  std::string out;
  for (const auto& d : devices) {
    out += fmt::format("\n  {}  {} ({}, {}, {})", d.id(), d.name, d.typeName(), d.platform_name,
                       d.driver_version);
  }
  if (devices.empty()) out = "\n  (none)";
  return out;
}

}  // namespace

std::string DeviceInfo::id() const {
  return fmt::format("{}:{}", platform_index, device_index);
}

std::string DeviceInfo::typeName() const {
  return is_gpu ? "GPU" : (is_cpu ? "CPU" : "other");
}

bool DeviceInfo::isPocl() const {
  const std::string p = lower(platform_name + " " + platform_vendor + " " + platform_version);
  return p.find("portable computing language") != std::string::npos || p.find("pocl") != std::string::npos;
}

bool DeviceInfo::isNvidia() const {
  return lower(platform_name + " " + platform_vendor + " " + vendor).find("nvidia") != std::string::npos;
}

std::vector<DeviceInfo> listDevices() {
  std::vector<cl::Platform> platforms;
  try {
    cl::Platform::get(&platforms);
  } catch (const cl::Error& e) {
    throw Error(
        fmt::format("no OpenCL platform found ({} from {}); install an OpenCL driver, e.g. `apt-get install "
                    "pocl-opencl-icd`",
                    clErrorName(e.err()), e.what()));
  }
  if (platforms.empty()) {
    throw Error("no OpenCL platform found; install an OpenCL driver, e.g. `apt-get install pocl-opencl-icd`");
  }
  std::vector<DeviceInfo> out;
  for (std::size_t p = 0; p < platforms.size(); ++p) {
    std::vector<cl::Device> devs;
    try {
      platforms[p].getDevices(CL_DEVICE_TYPE_ALL, &devs);
    } catch (const cl::Error&) {
      continue;  // a platform with no devices (CL_DEVICE_NOT_FOUND) is not an error
    }
    for (std::size_t d = 0; d < devs.size(); ++d) {
      DeviceInfo info;
      info.platform_index = static_cast<int>(p);
      info.device_index = static_cast<int>(d);
      info.platform_name = trim(platforms[p].getInfo<CL_PLATFORM_NAME>());
      info.platform_vendor = trim(platforms[p].getInfo<CL_PLATFORM_VENDOR>());
      info.platform_version = trim(platforms[p].getInfo<CL_PLATFORM_VERSION>());
      const cl::Device& dev = devs[d];
      info.name = trim(dev.getInfo<CL_DEVICE_NAME>());
      info.vendor = trim(dev.getInfo<CL_DEVICE_VENDOR>());
      info.driver_version = trim(dev.getInfo<CL_DRIVER_VERSION>());
      info.device_version = trim(dev.getInfo<CL_DEVICE_VERSION>());
      info.opencl_c_version = trim(dev.getInfo<CL_DEVICE_OPENCL_C_VERSION>());
      const cl_device_type type = dev.getInfo<CL_DEVICE_TYPE>();
      info.is_cpu = (type & CL_DEVICE_TYPE_CPU) != 0;
      info.is_gpu = (type & CL_DEVICE_TYPE_GPU) != 0;
      info.compute_units = dev.getInfo<CL_DEVICE_MAX_COMPUTE_UNITS>();
      info.max_clock_mhz = dev.getInfo<CL_DEVICE_MAX_CLOCK_FREQUENCY>();
      info.global_mem_bytes = dev.getInfo<CL_DEVICE_GLOBAL_MEM_SIZE>();
      info.local_mem_bytes = dev.getInfo<CL_DEVICE_LOCAL_MEM_SIZE>();
      info.max_alloc_bytes = dev.getInfo<CL_DEVICE_MAX_MEM_ALLOC_SIZE>();
      info.max_work_group_size = dev.getInfo<CL_DEVICE_MAX_WORK_GROUP_SIZE>();
      info.device = dev;
      out.push_back(std::move(info));
    }
  }
  return out;
}

std::string effectiveDeviceSpec(const std::string& explicit_spec) {
  if (!explicit_spec.empty()) return explicit_spec;
  if (const char* env = std::getenv("ENDODEPTH_DEVICE"); env != nullptr) return trim(env);
  return "";
}

const DeviceInfo& selectFrom(const std::vector<DeviceInfo>& devices, const std::string& raw_spec) {
  const std::string spec = lower(trim(raw_spec));
  if (devices.empty())
    throw Error("no OpenCL device found; install an OpenCL driver such as pocl-opencl-icd");
  auto fail = [&](const std::string& why) -> const DeviceInfo& {
    throw Error(fmt::format(
        "device '{}' {}; available devices (use --device or ENDODEPTH_DEVICE with cpu, gpu, pocl, "
        "nvidia or P:D):{}",
        raw_spec, why, listing(devices)));
  };
  auto first = [&](auto pred) -> const DeviceInfo* {
    for (const auto& d : devices)
      if (pred(d)) return &d;
    return nullptr;
  };
  const DeviceInfo* hit = nullptr;
  if (spec.empty()) {
    hit = first([](const DeviceInfo& d) { return d.is_gpu; });
    return hit != nullptr ? *hit : devices.front();
  }
  if (spec == "cpu") {
    hit = first([](const DeviceInfo& d) { return d.is_cpu; });
  } else if (spec == "gpu") {
    hit = first([](const DeviceInfo& d) { return d.is_gpu; });
  } else if (spec == "pocl") {
    hit = first([](const DeviceInfo& d) { return d.isPocl(); });
  } else if (spec == "nvidia") {
    hit = first([](const DeviceInfo& d) { return d.isNvidia(); });
  } else {
    static const std::regex pd(R"((\d+):(\d+))");
    std::smatch m;
    if (!std::regex_match(spec, m, pd)) {
      return fail("is not a valid device choice (expected cpu, gpu, pocl, nvidia or P:D)");
    }
    const int p = std::stoi(m[1].str());
    const int d = std::stoi(m[2].str());
    hit = first([&](const DeviceInfo& x) { return x.platform_index == p && x.device_index == d; });
  }
  if (hit == nullptr) return fail("matches no OpenCL device");
  return *hit;
}

std::vector<DeviceInfo> matchingDevices(const std::vector<DeviceInfo>& devices, const std::string& raw_spec) {
  const std::string spec = lower(trim(raw_spec));
  std::vector<DeviceInfo> out;
  auto all = [&](auto pred) {
    for (const auto& d : devices)
      if (pred(d)) out.push_back(d);
  };
  if (spec.empty()) {
    all([](const DeviceInfo& d) { return d.is_gpu; });
    if (out.empty()) out = devices;
  } else if (spec == "cpu") {
    all([](const DeviceInfo& d) { return d.is_cpu; });
  } else if (spec == "gpu") {
    all([](const DeviceInfo& d) { return d.is_gpu; });
  } else if (spec == "pocl") {
    all([](const DeviceInfo& d) { return d.isPocl(); });
  } else if (spec == "nvidia") {
    all([](const DeviceInfo& d) { return d.isNvidia(); });
  }
  if (out.empty()) out.push_back(selectFrom(devices, raw_spec));  // P:D, or the error naming the spec
  return out;
}

DeviceInfo selectDevice(const std::string& spec) {
  const auto devices = listDevices();
  return selectFrom(devices, effectiveDeviceSpec(spec));
}

std::string clStdOption(const std::string& opencl_c_version) {
  static const std::regex ver(R"(OpenCL C (\d+)\.(\d+))");
  std::smatch m;
  if (!std::regex_search(opencl_c_version, m, ver)) {
    throw Error(fmt::format("cannot read the device's OpenCL C version from '{}'", opencl_c_version));
  }
  return fmt::format("-cl-std=CL{}.{}", m[1].str(), m[2].str());
}

std::string formatDeviceTable(const std::vector<DeviceInfo>& devices) {
  std::string out;
  for (const auto& d : devices) {
    out += fmt::format("[{}] {}\n", d.id(), d.name);
    out += fmt::format("    type            {}\n", d.typeName());
    out += fmt::format("    vendor          {}\n", d.vendor);
    out += fmt::format("    platform        {} ({})\n", d.platform_name, d.platform_version);
    out += fmt::format("    driver          {}\n", d.driver_version);
    out += fmt::format("    OpenCL C        {}\n", d.opencl_c_version);
    out += fmt::format("    compute units   {}\n", d.compute_units);
    out += fmt::format("    clock           {} MHz\n", d.max_clock_mhz);
    out +=
        fmt::format("    global memory   {:.1f} MiB\n", static_cast<double>(d.global_mem_bytes) / (1 << 20));
    out += fmt::format("    local memory    {:.1f} KiB\n", static_cast<double>(d.local_mem_bytes) / 1024.0);
    out +=
        fmt::format("    max allocation  {:.1f} MiB\n", static_cast<double>(d.max_alloc_bytes) / (1 << 20));
    out += fmt::format("    max work-group  {}\n", d.max_work_group_size);
  }
  return out;
}

}  // namespace endodepth
