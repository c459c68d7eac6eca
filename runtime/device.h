// OpenCL platform/device discovery and choice.
//
// A device is chosen by a spec string, from --device or the ENDODEPTH_DEVICE environment variable:
//   cpu | gpu        first device of that type
//   pocl | nvidia    first device on a platform whose name or vendor contains that word (case-insensitive)
//   P:D              platform index P, device index D, as `endodepth devices` lists them
//   (empty)          ENDODEPTH_DEVICE if set, else the first GPU, else the first device
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "runtime/cl.h"

namespace endodepth {

struct DeviceInfo {
  int platform_index = 0;
  int device_index = 0;
  std::string platform_name;
  std::string platform_vendor;
  std::string platform_version;
  std::string name;
  std::string vendor;
  std::string driver_version;
  std::string device_version;    // "OpenCL 3.0 PoCL ..."
  std::string opencl_c_version;  // "OpenCL C 1.2 PoCL"
  bool is_cpu = false;
  bool is_gpu = false;
  std::uint32_t compute_units = 0;
  std::uint32_t max_clock_mhz = 0;
  std::uint64_t global_mem_bytes = 0;
  std::uint64_t local_mem_bytes = 0;
  std::uint64_t max_alloc_bytes = 0;
  std::size_t max_work_group_size = 0;
  cl::Device device;

  // "0:0" style index pair.
  std::string id() const;
  // "CPU", "GPU" or "other".
  std::string typeName() const;
  // True when the device runs on PoCL.
  bool isPocl() const;
  // True when the device runs on NVIDIA's driver.
  bool isNvidia() const;
};

// Every device of every platform the ICD loader sees. Throws endodepth::Error if no platform exists.
std::vector<DeviceInfo> listDevices();

// Picks one device by spec (see above). Throws endodepth::Error naming the spec and listing what exists when
// the spec matches nothing or is malformed.
DeviceInfo selectDevice(const std::string& spec);

// Pure selection logic over a given list (used by selectDevice and by tests).
const DeviceInfo& selectFrom(const std::vector<DeviceInfo>& devices, const std::string& spec);

// Every device `spec` can mean, in listing order: cpu / gpu / pocl / nvidia: all devices of that kind; P:D: that
// one; empty: all GPUs, or all devices when there is none. Throws as selectFrom when nothing matches. (Ranks
// of a data-parallel run take local rank modulo these.)
std::vector<DeviceInfo> matchingDevices(const std::vector<DeviceInfo>& devices, const std::string& spec);

// The spec in force: `explicit_spec` if non-empty, else ENDODEPTH_DEVICE, else "".
std::string effectiveDeviceSpec(const std::string& explicit_spec);

// "-cl-std=CL1.2" from a CL_DEVICE_OPENCL_C_VERSION string such as "OpenCL C 1.2 PoCL". Throws on garbage.
std::string clStdOption(const std::string& opencl_c_version);

// A multi-line human-readable table of devices.
std::string formatDeviceTable(const std::vector<DeviceInfo>& devices);

}  // namespace endodepth
