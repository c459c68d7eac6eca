#include "nets/checkpoint.h"

#include <fmt/format.h>

#include <algorithm>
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

TrainState loadCheckpoint(const fs::path& path, Module& model, AdamW& optimizer) {
  checkPairing(model, optimizer, path.string());
  const SafetensorsFile f = readSafetensors(path);
  if (f.metadata.count("format") == 0 || f.metadata.at("format") != "endodepth-checkpoint-1") {
    throw Error(fmt::format("{}: not an endodepth checkpoint (weights only?); use it with --init instead",
                            path.string()));
  }
  model.loadStateDict(f);
  const auto params = model.namedParameters();
  auto& st = optimizer.state();
  for (std::size_t i = 0; i < params.size(); ++i) {
    const std::string base = std::string(kPrefix) + params[i].first;
    const auto step = f.tensors.find(base + "/step");
    if (step == f.tensors.end()) {
      throw Error(fmt::format("{}: optimizer state of '{}' is missing", path.string(), params[i].first));
    }
    st[i].step = static_cast<std::int64_t>(step->second.toDouble().at(0));
    const auto m = f.tensors.find(base + "/exp_avg");
    const auto v = f.tensors.find(base + "/exp_avg_sq");
    if (m != f.tensors.end() && v != f.tensors.end()) {
      const Shape& shape = params[i].second.shape();
      if (m->second.shape != shape || v->second.shape != shape) {
        throw Error(
            fmt::format("{}: optimizer state of '{}' has the wrong shape", path.string(), params[i].first));
      }
      st[i].m = Tensor::fromHost(m->second.toFloat(), shape);
      st[i].v = Tensor::fromHost(v->second.toFloat(), shape);
    } else {
      st[i].m = Tensor();
      st[i].v = Tensor();
    }
  }
  TrainState s;
  try {
    s.step = std::stoll(f.metadata.at("train.step"));
  } catch (const std::exception&) {
    throw Error(fmt::format("{}: checkpoint without a valid train.step", path.string()));
  }
  if (auto it = f.metadata.find("train.rng"); it != f.metadata.end()) s.rng = it->second;
  try {
    optimizer.setOptions(
        AdamWOptions{std::stof(f.metadata.at("adamw.lr")), std::stof(f.metadata.at("adamw.beta1")),
                     std::stof(f.metadata.at("adamw.beta2")), std::stof(f.metadata.at("adamw.eps")),
                     std::stof(f.metadata.at("adamw.weight_decay"))});
  } catch (const std::exception&) {
    throw Error(fmt::format("{}: checkpoint without valid AdamW settings (adamw.*)", path.string()));
  }
  if (auto it = f.metadata.find("train.best_metric"); it != f.metadata.end()) {
    s.best_metric = std::stod(it->second);
    s.has_best = true;
  }
  for (const auto& [k, v] : f.metadata) {
    if (k.rfind("extra.", 0) == 0) s.extra[k.substr(6)] = v;
  }
  return s;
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
