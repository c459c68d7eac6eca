// The device context: one OpenCL device, one in-order queue, the program cache, the buffer pool and the
// profiler.
//
// Programs are built once per process per (file, options) and kept; across processes the driver's own cache
// is relied on (PoCL: POCL_CACHE_DIR, default ~/.cache/pocl; NVIDIA: ~/.nv/ComputeCache). We never read back
// CL_PROGRAM_BINARIES, which on PoCL triggers a second compile.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <utility>

#include "runtime/buffer_pool.h"
#include "runtime/cl.h"
#include "runtime/device.h"
#include "runtime/error.h"
#include "runtime/gemm_tuning.h"
#include "runtime/profiler.h"

namespace endodepth {

struct ContextOptions {
  std::string device_spec;  // see device.h; empty = ENDODEPTH_DEVICE or default
  bool profiling = false;   // per-kernel event timing (--profile)
};

class Context {
 public:
  // The process-wide context, created on first use with the options given to configure() (or the defaults).
  static Context& global();
  // Sets the options of the global context. Must be called before its first use; a later call with different
  // options throws.
  static void configure(const ContextOptions& options);
  // True once global() has created the context.
  static bool created();

  explicit Context(const ContextOptions& options);
  Context(const Context&) = delete;
  Context& operator=(const Context&) = delete;

  const DeviceInfo& device() const { return device_; }
  const cl::Context& clContext() const { return context_; }
  cl::CommandQueue& queue() { return queue_; }
  const std::shared_ptr<BufferPool>& pool() const { return pool_; }
  Profiler& profiler() { return profiler_; }

  // The options every program is built with: -cl-std from the device's OpenCL C version, then `extra`.
  std::string buildOptions(const std::string& extra) const;

  // A kernel of kernels/<file>, building the program on first use. A build failure throws BuildError naming
  // the file, the kernel, the device and carrying the whole log.
  cl::Kernel kernel(const std::string& file, const std::string& name, const std::string& options = "");

  // Queues `kernel` with `args` over `global` (rounded up to multiples of `local`). No synchronisation.
  template <typename... Args>
  void launch(const char* name, cl::Kernel& kernel, cl::NDRange global, cl::NDRange local,
              const Args&... args);

  void finish() { queue_.finish(); }

  // The GEMM variant and tile parameters for this device (runtime/gemm_tuning.h).
  const GemmConfig& gemmConfig() const { return gemm_config_; }

  // Number of clBuildProgram calls made by this context (a cache hit builds nothing).
  int programBuilds() const { return program_builds_; }

 private:
  struct Program {
    cl::Program program;
    std::string file;
    std::map<std::string, cl::Kernel> kernels;
  };
  Program& program(const std::string& file, const std::string& options, const std::string& kernel_for_error);
  void enqueue(const char* name, cl::Kernel& kernel, const cl::NDRange& global, const cl::NDRange& local);

  DeviceInfo device_;
  cl::Context context_;
  cl::CommandQueue queue_;
  std::shared_ptr<BufferPool> pool_;
  Profiler profiler_;
  std::string cl_std_;
  GemmConfig gemm_config_;
  std::map<std::pair<std::string, std::string>, Program> programs_;
  int program_builds_ = 0;
};

namespace detail {
template <typename T>
void setArg(cl::Kernel& k, cl_uint index, const T& value) {
  k.setArg(index, value);
}
}  // namespace detail

// Rounds n up to a multiple of m.
inline std::size_t roundUp(std::size_t n, std::size_t m) {
  return (n + m - 1) / m * m;
}

template <typename... Args>
void Context::launch(const char* name, cl::Kernel& kernel, cl::NDRange global, cl::NDRange local,
                     const Args&... args) {
  cl_uint index = 0;
  try {
    (detail::setArg(kernel, index++, args), ...);
  } catch (const cl::Error& e) {
    throw ClError(std::string("setting argument ") + std::to_string(index - 1) + " of kernel " + name,
                  e.err());
  }
  enqueue(name, kernel, global, local);
}

}  // namespace endodepth
