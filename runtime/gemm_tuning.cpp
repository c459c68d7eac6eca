#include "runtime/gemm_tuning.h"

#include <fmt/format.h>

#include <cstdlib>
#include <regex>

#include "runtime/error.h"

namespace endodepth {
namespace {

struct Entry {
  const char* name_contains;  // matched against the device name
  GemmConfig config;
};

// Measured with endodepth_bench (BM_Gemm) on each device; see docs/performance.md. First match wins.
const Entry kTable[] = {
    {"skylake-avx512", GemmConfig{"packed", 8, 32, 4, 16, 0, 2}},
    // AVX2 (16 vector registers of 8 floats): the 8 x 32 tile's 16 float16 accumulators need 32 and spill.
    {"haswell", GemmConfig{"packed", 8, 16, 4, 16, 0, 2}},
};

struct ConvEntry {
  const char* name_contains;  // matched against the device name
  ConvConfig config;
};

// Measured with endodepth_bench (BM_Conv2d) on each device; see docs/kernels.md (conv2d). First match wins.
const ConvEntry kConvTable[] = {
    // AVX-512 on an AMD EPYC (PoCL names its LLVM target skylake-avx512): 4 output channels x 64 pixels (the same
    // 16 float16 accumulators) read longer row pieces per channel; no slower at any shape of BM_Conv2d there
    // beyond the noise, faster most where Co is 16 or 17 (the context adjustment layer): docs/performance.md.
    {"skylake-avx512-AMD", ConvConfig{"direct", 4, 64, 8}},
    {"skylake-avx512", ConvConfig{"direct", 8, 32, 8}},
    // AVX2: 4 float16 accumulators (8 registers) instead of 16; the weight gradient's 3 x 1 (6 registers)
    {"haswell", ConvConfig{"direct", 4, 16, 8, 1}},
};

}  // namespace

std::string ConvConfig::buildOptions() const {
  return fmt::format("-DCONV_CO={} -DCONV_PX={} -DCONV_DW_ROWS={} -DCONV_DW_CO={}", co, px, dw_rows, dwCo());
}

ConvConfig convConfigFor(const DeviceInfo& device) {
  if (const char* env = std::getenv("ENDODEPTH_CONV"); env != nullptr && *env != '\0') {
    const std::string text = env;
    if (text == "gemm") return ConvConfig{"gemm", 8, 32, 8};
    static const std::regex re(R"(direct(?::(\d+)x(\d+)x(\d+)(?:x(\d+))?)?)");
    std::smatch m;
    if (std::regex_match(text, m, re)) {
      ConvConfig c;
      if (m[1].matched) c = ConvConfig{"direct", std::stoi(m[1]), std::stoi(m[2]), std::stoi(m[3])};
      if (m[4].matched) c.dw_co = std::stoi(m[4]);
      if (c.co >= 1 && c.co <= 16 && c.px >= 16 && c.px <= 64 && c.px % 16 == 0 && c.dw_rows >= 1 &&
          c.dw_rows <= 64 && c.dw_co >= 0 && c.dw_co <= 16)
        return c;
    }
    throw Error(
        fmt::format("ENDODEPTH_CONV='{}' is not a conv configuration (expected 'gemm' or "
                    "'direct[:COxPXxR[xDCO]]' with CO 1..16, PX 16/32/48/64, R 1..64, DCO 0..16 (0: CO))",
                    text));
  }
  for (const auto& e : kConvTable) {
    if (device.name.find(e.name_contains) != std::string::npos) return e.config;
  }
  return device.is_cpu ? ConvConfig{} : ConvConfig{"gemm", 8, 32, 8};
}

std::string GemmConfig::buildOptions() const {
  return fmt::format("-DGEMM_MR={} -DGEMM_NR={} -DGEMM_KU={} -DGEMM_KB={}", mr, nr, ku, kb);
}

std::string GemmConfig::describe() const {
  if (variant == "packed") {
    std::string text = fmt::format("packed:{}x{}x{}", mr, nr, ku);
    if (direct_b_max_m != GemmConfig{}.direct_b_max_m) text += fmt::format(":d{}", direct_b_max_m);
    if (direct_a_max_nt != GemmConfig{}.direct_a_max_nt) text += fmt::format(":a{}", direct_a_max_nt);
    return text;
  }
  if (variant == "local") return fmt::format("local:{}", kb);
  return variant;
}

GemmConfig parseGemmConfig(const std::string& text) {
  if (text == "naive") return GemmConfig{"naive", 0, 0, 0, 0, 0, 0};
  static const std::regex local(R"(local(?::(\d+))?)");
  static const std::regex re(R"(packed:(\d+)x(\d+)x(\d+)(?::d(\d+))?(?::a(\d+))?)");
  std::smatch m;
  if (std::regex_match(text, m, local)) {
    GemmConfig c{"local", 64, 64, 1, m[1].matched ? std::stoi(m[1]) : 16, 0, 0};
    if (c.kb >= 1 && c.kb <= 64) return c;
  }
  if (std::regex_match(text, m, re)) {
    GemmConfig c{"packed",
                 std::stoi(m[1]),
                 std::stoi(m[2]),
                 std::stoi(m[3]),
                 16,
                 m[4].matched ? std::stoi(m[4]) : GemmConfig{}.direct_b_max_m,
                 m[5].matched ? std::stoi(m[5]) : GemmConfig{}.direct_a_max_nt};
    if (c.mr >= 1 && c.mr <= 16 && c.nr >= 16 && c.nr <= 64 && c.nr % 16 == 0 && c.ku >= 1 && c.ku <= 16)
      return c;
  }
  throw Error(fmt::format(
      "ENDODEPTH_GEMM='{}' is not a GEMM configuration (expected 'naive' or "
      "'local[:KB]' or 'packed:MRxNRxKU[:dD][:aA]' with MR 1..16, NR 16/32/48/64, KU 1..16, KB 1..64)",
      text));
}

GemmConfig gemmConfigFor(const DeviceInfo& device) {
  if (const char* env = std::getenv("ENDODEPTH_GEMM"); env != nullptr && *env != '\0')
    return parseGemmConfig(env);
  for (const auto& e : kTable) {
    if (device.name.find(e.name_contains) != std::string::npos) return e.config;
  }
  // Defaults by type: CPUs want register tiles, GPUs local-memory tiles.
  return device.is_cpu ? GemmConfig{} : GemmConfig{"local", 64, 64, 1, 16, 0, 0};
}

}  // namespace endodepth
