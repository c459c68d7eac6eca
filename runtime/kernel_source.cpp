#include "runtime/kernel_source.h"

#include <fmt/format.h>
#include <unistd.h>

#include <cstdlib>
#include <fstream>
#include <regex>
#include <set>
#include <sstream>

#include "runtime/error.h"

#ifndef ENDODEPTH_SOURCE_KERNELS_DIR
#define ENDODEPTH_SOURCE_KERNELS_DIR ""
#endif
#ifndef ENDODEPTH_INSTALL_KERNELS_REL
#define ENDODEPTH_INSTALL_KERNELS_REL "share/endodepth/kernels"
#endif

namespace fs = std::filesystem;

namespace endodepth {
namespace {

fs::path executableDir() {
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  return ec ? fs::path() : exe.parent_path();
}

std::string readFile(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  if (!in) throw Error(fmt::format("cannot read kernel file '{}'", p.string()));
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

void expand(const fs::path& path, std::set<fs::path>& done, std::vector<fs::path>& stack, KernelSource& out) {
  const fs::path canon = fs::weakly_canonical(path);
  for (const auto& s : stack) {
    if (s == canon) throw Error(fmt::format("kernel include cycle: '{}' includes itself", canon.string()));
  }
  if (!done.insert(canon).second) return;  // each header once
  stack.push_back(canon);
  out.files.push_back(canon);
  const std::string text = readFile(canon);
  static const std::regex inc(R"(^\s*#\s*include\s*"([^"]+)\"\s*$)");
  std::istringstream lines(text);
  std::string line;
  int lineno = 0;
  out.text += fmt::format("#line 1 \"{}\"\n", canon.filename().string());
  while (std::getline(lines, line)) {
    ++lineno;
    std::smatch m;
    if (std::regex_match(line, m, inc)) {
      const fs::path target = canon.parent_path() / m[1].str();
      if (!fs::exists(target)) {
        throw Error(fmt::format("{}:{}: included file '{}' not found (looked for '{}')", canon.string(),
                                lineno, m[1].str(), target.string()));
      }
      expand(target, done, stack, out);
      out.text += fmt::format("#line {} \"{}\"\n", lineno + 1, canon.filename().string());
    } else {
      out.text += line;
      out.text += '\n';
    }
  }
  stack.pop_back();
}

}  // namespace

namespace {

// $ENV, <exe>/<sub>, <exe>/../<install_rel>, <source_dir>: the search of kernelSearchPath / modelSearchPath.
// `env_only`: a set $ENV is the whole search.
std::vector<fs::path> searchPath(const char* env_name, const char* sub, const char* install_rel,
                                 const char* source_dir, bool env_only = false) {
  std::vector<fs::path> dirs;
  if (const char* env = std::getenv(env_name); env != nullptr && *env != '\0') {
    if (!fs::is_directory(env)) throw Error(fmt::format("{}='{}' is not a directory", env_name, env));
    dirs.emplace_back(env);
    if (env_only) return dirs;
  }
  const fs::path exe = executableDir();
  if (!exe.empty()) {
    dirs.push_back(exe / sub);
    dirs.push_back(exe.parent_path() / install_rel);
  }
  if (std::string(source_dir).size() > 0) dirs.emplace_back(source_dir);
  return dirs;
}

fs::path findIn(const std::vector<fs::path>& dirs, const std::string& file, const char* what,
                const char* env_name) {
  for (const auto& d : dirs) {
    const fs::path p = d / file;
    if (fs::is_regular_file(p)) return p;
  }
  std::string searched;
  for (const auto& d : dirs) searched += "\n  " + d.string();
  throw Error(
      fmt::format("{} '{}' not found; searched (set {} to override):{}", what, file, env_name, searched));
}

}  // namespace

std::vector<fs::path> kernelSearchPath() {
  return searchPath("ENDODEPTH_KERNELS", "kernels", ENDODEPTH_INSTALL_KERNELS_REL,
                    ENDODEPTH_SOURCE_KERNELS_DIR);
}

fs::path findKernelFile(const std::string& file) {
  return findIn(kernelSearchPath(), file, "kernel file", "ENDODEPTH_KERNELS");
}

std::vector<fs::path> modelSearchPath() {
  return searchPath("ENDODEPTH_MODELS", "models", ENDODEPTH_INSTALL_MODELS_REL, ENDODEPTH_SOURCE_MODELS_DIR,
                    /*env_only=*/true);
}

fs::path findShippedModel(const std::string& file) {
  return findIn(modelSearchPath(), file, "shipped model", "ENDODEPTH_MODELS");
}

KernelSource loadKernelSource(const fs::path& path) {
  KernelSource out;
  out.path = path;
  std::set<fs::path> done;
  std::vector<fs::path> stack;
  expand(path, done, stack, out);
  return out;
}

}  // namespace endodepth
