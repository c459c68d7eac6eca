// The device context: one OpenCL device, one in-order queue, the program cache, the buffer pool and the
// profiler.
//
// Programs are built once per process per (file, options) and kept; across processes the driver's own cache
// is relied on (PoCL: POCL_CACHE_DIR, default ~/.cache/pocl; NVIDIA: ~/.nv/ComputeCache). We never read back
// CL_PROGRAM_BINARIES, which on PoCL triggers a second compile.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <utility>

#include "runtime/buffer_pool.h"
#include "runtime/cl.h"
#include "runtime/device.h"
#include "runtime/error.h"
#include "runtime/gemm_tuning.h"
#include "runtime/profiler.h"

namespace endodepth {

// One kernel, named once: kernels/<file>:<name> built with `options` (-D parameters; empty for most kernels).
// The name is also the kernel's label in the profiler and in launch errors.
struct KernelId {
  const char* file;
  const char* name;
  std::string_view options = {};
};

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

  // Queues kernel `id` with `args` over `global` (rounded up to multiples of `local`; an empty range queues
  // nothing), building its program on first use. No synchronisation. The lookup of a built kernel allocates
  // nothing.
  template <typename... Args>
  void run(const KernelId& id, cl::NDRange global, cl::NDRange local, const Args&... args);

  void finish() { queue_.finish(); }

  // The GEMM variant and tile parameters for this device (runtime/gemm_tuning.h).
  const GemmConfig& gemmConfig() const { return gemm_config_; }

  // Number of clBuildProgram calls made by this context (a cache hit builds nothing).
  int programBuilds() const { return program_builds_; }

 private:
  struct Program {
    cl::Program program;
    std::string file;
    std::map<std::string, cl::Kernel, std::less<>> kernels;
  };
  // (file, options) -> program, found from string views without building a key.
  struct ProgramKeyLess {
    using is_transparent = void;
    template <typename A, typename B>
    bool operator()(const A& a, const B& b) const {
      return std::pair<std::string_view, std::string_view>(a.first, a.second) <
             std::pair<std::string_view, std::string_view>(b.first, b.second);
    }
  };
  Program& program(std::string_view file, std::string_view options, std::string_view kernel_for_error);
  cl::Kernel& cachedKernel(const KernelId& id);
  void enqueue(const char* name, cl::Kernel& kernel, const cl::NDRange& global, const cl::NDRange& local);

  DeviceInfo device_;
  cl::Context context_;
  cl::CommandQueue queue_;
  std::shared_ptr<BufferPool> pool_;
  Profiler profiler_;
  std::string cl_std_;
  GemmConfig gemm_config_;
  std::map<std::pair<std::string, std::string>, Program, ProgramKeyLess> programs_;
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
void Context::run(const KernelId& id, cl::NDRange global, cl::NDRange local, const Args&... args) {
  cl::Kernel& kernel = cachedKernel(id);
  cl_uint index = 0;
  try {
    (detail::setArg(kernel, index++, args), ...);
  } catch (const cl::Error& e) {
    throw ClError(std::string("setting argument ") + std::to_string(index - 1) + " of kernel " + id.name,
                  e.err());
  }
  enqueue(id.name, kernel, global, local);
}

// The 1-D launch of every op family: kernel `id` on the global context over n work-items (rounded up to a
// multiple of `local`), work-groups of `local` (each family keeps one fixed size: PoCL compiles once per local
// size). n == 0 queues nothing.
template <typename... Args>
void launch1d(const KernelId& id, std::int64_t n, std::size_t local, const Args&... args) {
  Context::global().run(id, cl::NDRange(static_cast<std::size_t>(n)), cl::NDRange(local), args...);
}

}  // namespace endodepth
