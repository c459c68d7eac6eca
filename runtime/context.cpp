#include "runtime/context.h"

#include <fmt/format.h>

#include "runtime/kernel_source.h"

namespace endodepth {
namespace {

std::mutex g_mutex;
std::unique_ptr<Context> g_context;
ContextOptions g_options;

bool sameOptions(const ContextOptions& a, const ContextOptions& b) {
  return a.device_spec == b.device_spec && a.profiling == b.profiling;
}

}  // namespace

Context& Context::global() {
  std::lock_guard<std::mutex> lock(g_mutex);
  if (!g_context) g_context = std::make_unique<Context>(g_options);
  return *g_context;
}

void Context::configure(const ContextOptions& options) {
  std::lock_guard<std::mutex> lock(g_mutex);
  if (g_context) {
    if (sameOptions(options, g_options)) return;
    throw Error("Context::configure called after the device context was created with other options");
  }
  g_options = options;
}

bool Context::created() {
  std::lock_guard<std::mutex> lock(g_mutex);
  return g_context != nullptr;
}

Context::Context(const ContextOptions& options) : device_(selectDevice(options.device_spec)) {
  try {
    context_ = cl::Context(device_.device);
    cl_command_queue_properties props = options.profiling ? CL_QUEUE_PROFILING_ENABLE : 0;
    queue_ = cl::CommandQueue(context_, device_.device, props);
  } catch (const cl::Error& e) {
    throw ClError(fmt::format("creating a context on device '{}' ({})", device_.name, e.what()), e.err());
  }
  pool_ = std::make_shared<BufferPool>(context_, queue_, BufferPool::guardRequested());
  profiler_.setEnabled(options.profiling);
  cl_std_ = clStdOption(device_.opencl_c_version);
  gemm_config_ = gemmConfigFor(device_);
}

std::string Context::buildOptions(const std::string& extra) const {
  std::string opts = cl_std_;
  if (!extra.empty()) opts += " " + extra;
  return opts;
}

Context::Program& Context::program(std::string_view file, std::string_view options,
                                   std::string_view kernel_for_error) {
  const auto key = std::make_pair(file, options);
  auto it = programs_.find(key);
  if (it != programs_.end()) return it->second;

  const auto path = findKernelFile(std::string(file));
  const KernelSource src = loadKernelSource(path);
  const std::string opts = buildOptions(std::string(options));
  cl::Program prog(context_, src.text);
  ++program_builds_;
  try {
    prog.build(std::vector<cl::Device>{device_.device}, opts.c_str());
  } catch (const cl::Error& e) {
    std::string log;
    try {
      log = prog.getBuildInfo<CL_PROGRAM_BUILD_LOG>(device_.device);
    } catch (const cl::Error&) {
      log = "(no build log available)";
    }
    if (e.err() != CL_BUILD_PROGRAM_FAILURE)
      log = fmt::format("{} ({})\n{}", clErrorName(e.err()), e.what(), log);
    throw BuildError(path.string(), std::string(kernel_for_error), device_.name, opts, log);
  }
  Program p;
  p.program = std::move(prog);
  p.file = path.string();
  return programs_.emplace(std::make_pair(std::string(file), std::string(options)), std::move(p))
      .first->second;
}

cl::Kernel& Context::cachedKernel(const KernelId& id) {
  Program& p = program(id.file, id.options, id.name);
  const std::string_view name = id.name;
  auto it = p.kernels.find(name);
  if (it != p.kernels.end()) return it->second;
  try {
    cl::Kernel k(p.program, id.name);
    return p.kernels.emplace(std::string(name), k).first->second;
  } catch (const cl::Error& e) {
    throw Error(fmt::format("kernel '{}' not found in '{}' on device '{}' ({})", name, p.file, device_.name,
                            clErrorName(e.err())));
  }
}

cl::Kernel Context::kernel(const std::string& file, const std::string& name, const std::string& options) {
  return cachedKernel(KernelId{file.c_str(), name.c_str(), options});
}

void Context::enqueue(const char* name, cl::Kernel& kernel, const cl::NDRange& global,
                      const cl::NDRange& local) {
  for (cl_uint i = 0; i < global.dimensions(); ++i) {
    if (global[i] == 0) return;  // nothing to do; OpenCL rejects empty ranges
  }
  cl::NDRange g = global;
  if (local.dimensions() != 0) {
    std::size_t dims[3] = {1, 1, 1};
    for (cl_uint i = 0; i < global.dimensions(); ++i) dims[i] = roundUp(global[i], local[i]);
    g = global.dimensions() == 1   ? cl::NDRange(dims[0])
        : global.dimensions() == 2 ? cl::NDRange(dims[0], dims[1])
                                   : cl::NDRange(dims[0], dims[1], dims[2]);
  }
  if (profiler_.counting()) profiler_.count(name);
  try {
    if (profiler_.enabled()) {
      cl::Event ev;
      queue_.enqueueNDRangeKernel(kernel, cl::NullRange, g, local, nullptr, &ev);
      profiler_.record(name, ev);
    } else {
      queue_.enqueueNDRangeKernel(kernel, cl::NullRange, g, local);
    }
  } catch (const cl::Error& e) {
    throw ClError(fmt::format("launching kernel '{}' on '{}'", name, device_.name), e.err());
  }
}

}  // namespace endodepth
