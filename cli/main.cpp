// The `endodepth` command.
#include <fmt/core.h>

#include <cstdio>

#include "cli/common.h"
#include "runtime/cl.h"
#include "runtime/error.h"

#ifndef ENDODEPTH_VERSION
#define ENDODEPTH_VERSION "unknown"
#endif

int main(int argc, char** argv) {
  CLI::App app{
      "endodepth: stereo endoscopic depth estimation (STTR-light + Oriented Point loss) on OpenCL devices",
      "endodepth"};
  app.set_version_flag("--version", std::string("endodepth ") + ENDODEPTH_VERSION);
  app.require_subcommand(1);
  app.footer(
      "Run `endodepth <command> --help` for a command's options. Environment: ENDODEPTH_DEVICE (device "
      "choice), ENDODEPTH_KERNELS (kernel folder), POCL_CACHE_DIR (PoCL's compiled-kernel cache).");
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
  endodepth::cli::registerDespecular(app);
  endodepth::cli::registerDespecularTrain(app);
  endodepth::cli::registerTrain(app);
  endodepth::cli::registerEval(app);
  endodepth::cli::registerBench(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  } catch (const cl::Error& e) {
    fmt::print(stderr, "endodepth: error: OpenCL call {} failed: {}\n", e.what(),
               endodepth::clErrorName(e.err()));
    return 1;
  } catch (const std::exception& e) {
    fmt::print(stderr, "endodepth: error: {}\n", e.what());
    return 1;
  }
  return 0;
}
