#include "nets/module.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>

#include "runtime/error.h"

namespace endodepth::nets {

bool isReservedName(const std::string& name) {
  return name.rfind("__", 0) == 0;
}

Tensor Module::registerParameter(const std::string& name, const Shape& shape,
                                 const std::vector<float>& values) {
  for (const auto& [n, t] : params_) {
    if (n == name) throw Error(fmt::format("Module: parameter '{}' registered twice", name));
  }
  Tensor p = Tensor::fromHost(values, shape, true);
  p.setName(name);
  params_.emplace_back(name, p);
  return p;
}

void Module::collect(const std::string& prefix, std::vector<std::pair<std::string, Tensor>>& out) const {
  for (const auto& [n, t] : params_) out.emplace_back(prefix + n, t);
  for (const auto& [n, child] : children_) child->collect(prefix + n + ".", out);
}

std::vector<std::pair<std::string, Tensor>> Module::namedParameters() const {
  std::vector<std::pair<std::string, Tensor>> out;
  collect("", out);
  return out;
}

std::vector<Tensor> Module::parameters() const {
  std::vector<Tensor> out;
  for (auto& [n, t] : namedParameters()) out.push_back(t);
  return out;
}

std::int64_t Module::parameterCount() const {
  std::int64_t n = 0;
  for (const auto& [name, t] : namedParameters()) n += t.numel();
  return n;
}

void Module::train(bool on) {
  training_ = on;
  onTrainChanged();
  for (auto& [n, child] : children_) child->train(on);
}

std::map<std::string, Tensor> Module::stateDict() const {
  std::map<std::string, Tensor> out;
  for (auto& [n, t] : namedParameters()) out.emplace(n, t);
  return out;
}

void Module::loadStateDict(const SafetensorsFile& file) {
  const auto params = stateDict();
  std::vector<std::string> missing, unexpected, misshaped;
  for (const auto& [name, p] : params) {
    auto it = file.tensors.find(name);
    if (it == file.tensors.end()) {
      missing.push_back(name);
    } else if (it->second.shape != p.shape()) {
      misshaped.push_back(
          fmt::format("{} (file {}, model {})", name, shapeString(it->second.shape), p.shapeStr()));
    }
  }
  for (const auto& [name, t] : file.tensors) {
    if (!params.count(name) && !isReservedName(name)) unexpected.push_back(name);
  }
  if (!missing.empty() || !unexpected.empty() || !misshaped.empty()) {
    std::string msg =
        fmt::format("{}: the weights do not fit the model:", file.path.empty() ? "weights" : file.path);
    auto list = [&](const char* what, const std::vector<std::string>& names) {
      if (names.empty()) return;
      msg += fmt::format("\n  {} ({}):", what, names.size());
      for (std::size_t i = 0; i < names.size() && i < 20; ++i) msg += "\n    " + names[i];
      if (names.size() > 20) msg += fmt::format("\n    ... and {} more", names.size() - 20);
    };
    list("missing", missing);
    list("unexpected", unexpected);
    list("wrong shape", misshaped);
    throw Error(msg);
  }
  const std::string what = file.path.empty() ? "weights" : file.path;
  auto content = file.metadata.find("content");
  if (content != file.metadata.end() && content->second != "weights") {
    throw Error(fmt::format("{}: holds {} (metadata content={}), not weights", what, content->second,
                            content->second));
  }
  // Every value is converted and checked before any parameter changes: a refused file leaves the module as it was.
  std::vector<std::vector<float>> values;
  for (const auto& [name, p] : params) {
    const HostTensor& h = file.tensors.at(name);
    try {
      values.push_back(h.toFloat());
    } catch (const Error& e) {
      throw Error(fmt::format("{}: tensor '{}': {}", what, name, e.what()));
    }
    // A NaN or Inf weight makes every prediction NaN: refuse the file instead of running on it.
    const std::vector<float>& v = values.back();
    const auto bad = std::find_if(v.begin(), v.end(), [](float x) { return !std::isfinite(x); });
    if (bad != v.end()) {
      throw Error(
          fmt::format("{}: tensor '{}' holds a non-finite value ({} at element {}); the weights are "
                      "corrupt or come from a diverged run",
                      what, name, *bad, bad - v.begin()));
    }
  }
  std::size_t i = 0;
  for (const auto& [name, p] : params) p.copyFromHost(values[i++]);
}

void Module::zeroGrad() const {
  for (auto& [n, t] : namedParameters()) t.zeroGrad();
}

void saveWeights(const Module& module, const std::filesystem::path& path,
                 const std::map<std::string, std::string>& metadata) {
  SafetensorsFile f;
  f.metadata = metadata;
  for (const auto& [name, t] : module.namedParameters()) f.tensors.emplace(name, toHostTensor(t));
  writeSafetensors(path, f);
}

void loadWeights(Module& module, const std::filesystem::path& path) {
  module.loadStateDict(readSafetensors(path));
}

std::vector<float> Initializer::uniform(std::int64_t n, float bound) {
  std::uniform_real_distribution<float> d(-bound, bound);
  std::vector<float> v(static_cast<std::size_t>(n));
  for (auto& x : v) x = d(rng_);
  return v;
}

std::vector<float> Initializer::kaimingUniformDefault(std::int64_t n, std::int64_t fan_in) {
  return uniform(n, fan_in > 0 ? 1.0f / std::sqrt(static_cast<float>(fan_in)) : 0.0f);
}

std::vector<float> Initializer::constant(std::int64_t n, float value) const {
  return std::vector<float>(static_cast<std::size_t>(n), value);
}

}  // namespace endodepth::nets
