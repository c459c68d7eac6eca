#include "nets/checkpoint.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <regex>

#include "runtime/error.h"

namespace fs = std::filesystem;

namespace endodepth::nets {
namespace {

constexpr const char* kPrefix = "__optim__/";

HostTensor scalarI64(std::int64_t v) {
  HostTensor t;
  t.dtype = "I64";
  t.data.resize(8);
  std::memcpy(t.data.data(), &v, 8);
  return t;
}

void checkPairing(const Module& model, const AdamW& optimizer, const std::string& where) {
  const auto params = model.namedParameters();
  const auto& op = optimizer.params();
  if (params.size() != op.size()) {
    throw Error(fmt::format("{}: the optimizer holds {} tensors, the model {} parameters", where, op.size(),
                            params.size()));
  }
  for (std::size_t i = 0; i < params.size(); ++i) {
    if (params[i].second.impl() != op[i].impl()) {
      throw Error(fmt::format("{}: optimizer tensor {} is not the model's parameter '{}'", where, i,
                              params[i].first));
    }
  }
}

}  // namespace

void saveCheckpoint(const fs::path& path, const Module& model, const AdamW& optimizer,
                    const TrainState& state) {
  checkPairing(model, optimizer, path.string());
  SafetensorsFile f;
  const auto params = model.namedParameters();
  const auto& st = optimizer.state();
  for (std::size_t i = 0; i < params.size(); ++i) {
    const auto& [name, p] = params[i];
    f.tensors.emplace(name, toHostTensor(p));
    f.tensors.emplace(std::string(kPrefix) + name + "/step", scalarI64(st[i].step));
    if (st[i].m.defined()) {
      f.tensors.emplace(std::string(kPrefix) + name + "/exp_avg", toHostTensor(st[i].m));
      f.tensors.emplace(std::string(kPrefix) + name + "/exp_avg_sq", toHostTensor(st[i].v));
    }
  }
  f.metadata["format"] = "endodepth-checkpoint-1";
  f.metadata["train.step"] = std::to_string(state.step);
  f.metadata["train.rng"] = state.rng;
  const AdamWOptions& o = optimizer.options();
  f.metadata["adamw.lr"] = fmt::format("{:.9g}", o.lr);
  f.metadata["adamw.beta1"] = fmt::format("{:.9g}", o.beta1);
  f.metadata["adamw.beta2"] = fmt::format("{:.9g}", o.beta2);
  f.metadata["adamw.eps"] = fmt::format("{:.9g}", o.eps);
  f.metadata["adamw.weight_decay"] = fmt::format("{:.9g}", o.weight_decay);
  if (state.has_best) f.metadata["train.best_metric"] = fmt::format("{:.17g}", state.best_metric);
  for (const auto& [k, v] : state.extra) f.metadata["extra." + k] = v;
  writeSafetensors(path, f);
}

namespace {

// The first non-finite value of a floating-point tensor, as "<value> at index <i>"; empty when all are finite
// (and for integer tensors).
std::string firstNonFinite(const HostTensor& t) {
  if (t.dtype != "F32" && t.dtype != "F64") return {};
  const std::vector<double> v = t.toDouble();
  const auto bad = std::find_if(v.begin(), v.end(), [](double x) { return !std::isfinite(x); });
  return bad == v.end() ? std::string() : fmt::format("{} at index {}", *bad, bad - v.begin());
}

void checkFormat(const SafetensorsFile& f, const std::string& where) {
  const auto it = f.metadata.find("format");
  if (it != f.metadata.end() && it->second == "endodepth-checkpoint-1") return;
  if (looksLikeGradientFile(f.metadata)) {
    throw Error(fmt::format("{}: a gradient file (written by `endodepth grad`), not a checkpoint", where));
  }
  throw Error(
      fmt::format("{}: not an endodepth checkpoint (weights only?); use it with --init instead", where));
}

std::int64_t parseStep(const SafetensorsFile& f, const std::string& where) {
  try {
    std::size_t used = 0;
    const std::string& s = f.metadata.at("train.step");
    const long long v = std::stoll(s, &used);
    if (used != s.size() || v < 0) throw Error("bad");
    return v;
  } catch (const std::exception&) {
    throw Error(fmt::format("{}: checkpoint without a valid train.step", where));
  }
}

}  // namespace

bool looksLikeGradientFile(const std::map<std::string, std::string>& metadata) {
  // cli/cmd_grad.cpp writes {content=gradients, model, weights, left, right}; files of older builds lack content.
  const auto content = metadata.find("content");
  if (content != metadata.end()) return content->second == "gradients";
  return metadata.count("weights") != 0 && metadata.count("left") != 0 && metadata.count("right") != 0 &&
         metadata.count("format") == 0;
}

void verifyCheckpoint(const fs::path& path) {
  const SafetensorsFile f = readSafetensors(path);  // checksum
  checkFormat(f, path.string());
  parseStep(f, path.string());
  for (const auto& [name, t] : f.tensors) {
    if (const std::string bad = firstNonFinite(t); !bad.empty()) {
      throw Error(fmt::format("{}: tensor '{}' holds a non-finite value ({})", path.string(), name, bad));
    }
  }
}

TrainState loadCheckpoint(const fs::path& path, Module& model, AdamW& optimizer) {
  checkPairing(model, optimizer, path.string());
  const std::string where = path.string();
  const SafetensorsFile f = readSafetensors(path);  // verifies the checksum when there is one
  checkFormat(f, where);
  if (f.metadata.count(kChecksumKey) == 0) {
    fmt::print(stderr,
               "note: {}: a checkpoint without a checksum (written by an older version); loaded unverified\n",
               where);
  }
  // Everything is read and checked before the model or the optimizer changes.
  TrainState s;
  s.step = parseStep(f, where);
  if (auto it = f.metadata.find("train.rng"); it != f.metadata.end()) s.rng = it->second;
  AdamWOptions options;
  try {
    options = AdamWOptions{std::stof(f.metadata.at("adamw.lr")), std::stof(f.metadata.at("adamw.beta1")),
                           std::stof(f.metadata.at("adamw.beta2")), std::stof(f.metadata.at("adamw.eps")),
                           std::stof(f.metadata.at("adamw.weight_decay"))};
  } catch (const std::exception&) {
    throw Error(fmt::format("{}: checkpoint without valid AdamW settings (adamw.*)", where));
  }
  if (auto it = f.metadata.find("train.best_metric"); it != f.metadata.end()) {
    try {
      s.best_metric = std::stod(it->second);
    } catch (const std::exception&) {
      throw Error(fmt::format("{}: checkpoint with a malformed train.best_metric", where));
    }
    s.has_best = true;
  }
  for (const auto& [k, v] : f.metadata) {
    if (k.rfind("extra.", 0) == 0) s.extra[k.substr(6)] = v;
  }
  struct Moments {
    std::int64_t step = 0;
    bool present = false;  // exp_avg and exp_avg_sq (absent before the parameter's first step)
    std::vector<float> m, v;
  };
  const auto params = model.namedParameters();
  std::vector<Moments> moments(params.size());
  for (std::size_t i = 0; i < params.size(); ++i) {
    const std::string& name = params[i].first;
    const std::string base = std::string(kPrefix) + name;
    const auto step = f.tensors.find(base + "/step");
    if (step == f.tensors.end()) {
      throw Error(fmt::format("{}: optimizer state of '{}' is missing", where, name));
    }
    const std::vector<double> sv = step->second.toDouble();
    if (sv.size() != 1 || !std::isfinite(sv[0]) || sv[0] < 0) {
      throw Error(fmt::format("{}: optimizer step count of '{}' is malformed", where, name));
    }
    moments[i].step = static_cast<std::int64_t>(sv[0]);
    const auto m = f.tensors.find(base + "/exp_avg");
    const auto v = f.tensors.find(base + "/exp_avg_sq");
    if (m != f.tensors.end() && v != f.tensors.end()) {
      const Shape& shape = params[i].second.shape();
      if (m->second.shape != shape || v->second.shape != shape) {
        throw Error(fmt::format("{}: optimizer state of '{}' has the wrong shape", where, name));
      }
      for (const auto* t : {&m->second, &v->second}) {
        if (const std::string bad = firstNonFinite(*t); !bad.empty()) {
          throw Error(fmt::format("{}: tensor '{}' holds a non-finite value ({}); the checkpoint is unusable",
                                  where, t == &m->second ? base + "/exp_avg" : base + "/exp_avg_sq", bad));
        }
      }
      moments[i].present = true;
      moments[i].m = m->second.toFloat();
      moments[i].v = v->second.toFloat();
      if (std::any_of(moments[i].v.begin(), moments[i].v.end(), [](float x) { return x < 0; })) {
        throw Error(fmt::format(
            "{}: tensor '{}/exp_avg_sq' holds negative values; the checkpoint is unusable", where, base));
      }
    }
  }
  model.loadStateDict(f);  // checks every weight before changing any
  auto& st = optimizer.state();
  for (std::size_t i = 0; i < params.size(); ++i) {
    st[i].step = moments[i].step;
    if (moments[i].present) {
      const Shape& shape = params[i].second.shape();
      st[i].m = Tensor::fromHost(moments[i].m, shape);
      st[i].v = Tensor::fromHost(moments[i].v, shape);
    } else {
      st[i].m = Tensor();
      st[i].v = Tensor();
    }
  }
  optimizer.setOptions(options);
  return s;
}

ResumeChoice resumeNewestValid(const fs::path& arg, const std::function<void(const fs::path&)>& load,
                               const std::string& flag) {
  ResumeChoice choice;
  if (fs::is_directory(arg)) {
    auto all = CheckpointKeeper(arg, 1).list();
    if (all.empty()) {
      throw Error(
          fmt::format("{} {}: no checkpoint (ckpt_<step>.safetensors) in this folder", flag, arg.string()));
    }
    for (auto it = all.rbegin(); it != all.rend(); ++it) {
      try {
        load(*it);
        choice.checkpoint = *it;
        return choice;
      } catch (const Error& e) {
        choice.skipped.emplace_back(*it, e.what());
      }
    }
    std::string msg =
        fmt::format("{} {}: none of its {} checkpoints is usable:", flag, arg.string(), all.size());
    for (const auto& [p, why] : choice.skipped) msg += fmt::format("\n  {}: {}", p.filename().string(), why);
    throw Error(msg);
  }
  try {
    load(arg);
    choice.checkpoint = arg;
    return choice;
  } catch (const Error& e) {
    std::string msg = fmt::format("{} {}: cannot resume from this file: {}", flag, arg.string(), e.what());
    const fs::path dir = arg.parent_path().empty() ? fs::path(".") : arg.parent_path();
    std::error_code ec;
    if (fs::is_directory(dir, ec)) {
      const auto all = CheckpointKeeper(dir, 1).list();
      for (auto it = all.rbegin(); it != all.rend(); ++it) {
        if (fs::equivalent(*it, arg, ec)) continue;
        try {
          verifyCheckpoint(*it);
        } catch (const Error&) {
          continue;
        }
        msg += fmt::format("\n  the newest valid checkpoint in its folder is {} (--resume {})", it->string(),
                           it->string());
        break;
      }
    }
    throw Error(msg);
  }
}

CheckpointKeeper::CheckpointKeeper(fs::path dir, int keep_last)
    : dir_(std::move(dir)), keep_last_(keep_last) {
  if (keep_last_ < 1) throw Error("CheckpointKeeper: keep_last must be >= 1");
  std::error_code ec;
  fs::create_directories(dir_, ec);
  if (ec) throw Error(fmt::format("{}: cannot create the run folder: {}", dir_.string(), ec.message()));
}

std::vector<fs::path> CheckpointKeeper::list() const {
  static const std::regex re(R"(ckpt_(\d+)\.safetensors)");
  std::vector<std::pair<long long, fs::path>> found;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir_, ec)) {
    std::smatch m;
    const std::string name = e.path().filename().string();
    if (std::regex_match(name, m, re)) found.emplace_back(std::stoll(m[1]), e.path());
  }
  std::sort(found.begin(), found.end());
  std::vector<fs::path> out;
  for (auto& [s, p] : found) out.push_back(p);
  return out;
}

std::optional<fs::path> CheckpointKeeper::latest() const {
  const auto all = list();
  if (all.empty()) return std::nullopt;
  return all.back();
}

std::optional<fs::path> CheckpointKeeper::latestValid() const {
  const auto all = list();
  for (auto it = all.rbegin(); it != all.rend(); ++it) {
    try {
      verifyCheckpoint(*it);
      return *it;
    } catch (const Error&) {
    }
  }
  return std::nullopt;
}

fs::path CheckpointKeeper::save(const Module& model, const AdamW& optimizer, TrainState& state,
                                std::optional<double> metric) {
  if (metric && (!state.has_best || *metric < state.best_metric)) {
    state.best_metric = *metric;
    state.has_best = true;
    saveCheckpoint(dir_ / "best.safetensors", model, optimizer, state);
  }
  const fs::path p = dir_ / fmt::format("ckpt_{:08d}.safetensors", state.step);
  saveCheckpoint(p, model, optimizer, state);
  auto all = list();
  for (std::size_t i = 0; i + static_cast<std::size_t>(keep_last_) < all.size(); ++i) {
    if (all[i] == p) continue;  // resumed from an older step: never drop the checkpoint just written
    std::error_code ec;
    fs::remove(all[i], ec);
  }
  return p;
}

}  // namespace endodepth::nets
