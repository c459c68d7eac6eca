// The `endodepth` command.
#include <fmt/format.h>

#include <cstdio>
#include <new>
#if defined(__GLIBC__)
#include <malloc.h>
#endif
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "cli/common.h"
#include "runtime/cl.h"
#include "runtime/context.h"
#include "runtime/error.h"

#ifndef ENDODEPTH_VERSION
#define ENDODEPTH_VERSION "unknown"
#endif

namespace {

// Waits for the device work still queued. PoCL compiles a kernel's work-group function in its worker threads when
// the kernel first runs; a process that exits while one is compiling crashes in LLVM's exit-time destructors, so
// every path out of main, errors included, drains the queue first. Errors while draining are not reported: the
// error that brought us here is the one the user needs.
void finishDeviceWork() {
  if (!endodepth::Context::created()) return;
  try {
    endodepth::Context::global().finish();
  } catch (...) {
  }
}

// The subcommand a parse error belongs to (the deepest one given on the command line), for the message.
const CLI::App* parsedSubcommand(const CLI::App& app) {
  for (const CLI::App* sub : app.get_subcommands()) return parsedSubcommand(*sub);
  return &app;
}

// Reports a command-line error. CLI11 checks required options before unknown ones, so an unknown flag would be
// masked by "--left is required": arguments nothing consumed are reported first.
int reportParseError(const CLI::App& app, const CLI::ParseError& e, int argc, char** argv) {
  if (e.get_exit_code() == 0) return 0;  // --help, --version: printed by app.exit()
  if (argc >= 2 && argv[1][0] != '-' && app.get_subcommands().empty()) {
    std::vector<std::string> names;
    for (const CLI::App* sub : app.get_subcommands([](const CLI::App*) { return true; }))
      names.push_back(sub->get_name());
    fmt::print(stderr, "endodepth: error: unknown command '{}' (commands: {}); see `endodepth --help`\n",
               argv[1], fmt::join(names, ", "));
    return 1;
  }
  const CLI::App* sub = parsedSubcommand(app);
  const std::string where = sub == &app ? "endodepth" : "endodepth " + sub->get_name();
  const std::vector<std::string> extra = sub->remaining();
  if (!extra.empty()) {
    fmt::print(stderr, "endodepth: error: {}: unknown option or argument '{}'; see `{} --help`\n", where,
               extra[0], where);
    return 1;
  }
  fmt::print(stderr, "endodepth: error: {}: {}; see `{} --help`\n", where, e.what(), where);
  return 1;
}

}  // namespace

int main(int argc, char** argv) {
#if defined(__GLIBC__)
  // Host allocations of 1 MiB and more get their own mappings, returned to the system when freed. On a CPU device
  // the buffer pool's buffers are such allocations; with glibc's default, a threshold that rises to 32 MiB with the
  // first large free, freed buffers stay in the heap and a 1280 x 1024 inference held 3.4 GB of resident memory
  // for 1.3 GB of buffers (1.7 GB with this).
  mallopt(M_MMAP_THRESHOLD, 1 << 20);
#endif
  CLI::App app{
      "endodepth: stereo endoscopic depth estimation (STTR-light + Oriented Point loss) on OpenCL devices",
      "endodepth"};
  app.set_version_flag("--version", std::string("endodepth ") + ENDODEPTH_VERSION);
  app.require_subcommand(1);
  app.footer(
      "Run `endodepth <command> --help` for a command's options. Environment: ENDODEPTH_DEVICE (device "
      "choice), ENDODEPTH_KERNELS (kernel folder), ENDODEPTH_MODELS (shipped weights), POCL_CACHE_DIR "
      "(PoCL's "
      "compiled-kernel cache). Errors print one line naming the file or flag and exit with status 1.");
  endodepth::cli::registerDevices(app);
  endodepth::cli::registerSelftest(app);
  endodepth::cli::registerDemo(app);
  endodepth::cli::registerAblation(app);
  endodepth::cli::registerSynth(app);
  endodepth::cli::registerRectify(app);
  endodepth::cli::registerLoss(app);
  endodepth::cli::registerInfer(app);
  endodepth::cli::registerGrad(app);
  endodepth::cli::registerInitWeights(app);
  endodepth::cli::registerExportWeights(app);
  endodepth::cli::registerDespecular(app);
  endodepth::cli::registerDespecularTrain(app);
  endodepth::cli::registerTrain(app);
  endodepth::cli::registerEval(app);
  endodepth::cli::registerBench(app);
  endodepth::cli::registerVideo(app);
  endodepth::cli::registerRender(app);
  endodepth::cli::checkUnsignedOptions(app);
  int status = 0;
  try {
    app.parse(argc, argv);
  } catch (const endodepth::cli::QuietExit& e) {
    status = e.status;
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == 0) {
      status = app.exit(e);
    } else {
      status = reportParseError(app, e, argc, argv);
    }
  } catch (const cv::Exception& e) {
    // An OpenCV check that no endodepth check came before: its words, without the source location.
    fmt::print(stderr, "endodepth: error: OpenCV ({}): {}\n", e.func.empty() ? "?" : e.func, e.err);
    status = 1;
  } catch (const cl::Error& e) {
    fmt::print(stderr, "endodepth: error: OpenCL call {} failed: {}\n", e.what(),
               endodepth::clErrorName(e.err()));
    status = 1;
  } catch (const std::bad_alloc&) {
    fmt::print(stderr,
               "endodepth: error: out of host memory; the input may be too large for this machine (infer and "
               "eval take --scale to run on a resized pair)\n");
    status = 1;
  } catch (const std::exception& e) {
    fmt::print(stderr, "endodepth: error: {}\n", e.what());
    status = 1;
  }
  finishDeviceWork();
  return status;
}
