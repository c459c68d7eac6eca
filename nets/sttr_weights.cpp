// STTR-light weights: the reproducible official-style initialisation, safetensors loading/saving with the
// official BatchNorm buffers, and input normalisation (nets/sttr.h).
#include <fmt/format.h>

#include <cmath>
#include <cstring>
#include <set>

#include "nets/checkpoint.h"
#include "nets/sttr.h"
#include "runtime/error.h"
#include "runtime/kernel_source.h"
#include "runtime/safetensors.h"

namespace endodepth::nets {
namespace {

std::uint64_t splitmix64(std::uint64_t z) {
  z += 0x9E3779B97F4A7C15ull;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

std::uint64_t streamKey(std::uint64_t seed, const std::string& name) {
  std::uint64_t h = 0xcbf29ce484222325ull;  // FNV-1a
  for (unsigned char c : name) {
    h ^= c;
    h *= 0x100000001b3ull;
  }
  return splitmix64(h ^ splitmix64(seed));
}

double toUnit(std::uint64_t r) {
  return static_cast<double>(r >> 11) * (1.0 / 9007199254740992.0);
}

bool endsWith(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

}  // namespace

double sttrInitUniform(std::uint64_t seed, const std::string& name, std::uint64_t index) {
  return toUnit(splitmix64(streamKey(seed, name) + index));
}

double sttrInitNormal(std::uint64_t seed, const std::string& name, std::uint64_t index) {
  const std::uint64_t key = streamKey(seed, name);
  const double u1 = toUnit(splitmix64(key + 2 * index));
  const double u2 = toUnit(splitmix64(key + 2 * index + 1));
  return std::sqrt(-2.0 * std::log(1.0 - u1)) * std::cos(6.283185307179586 * u2);
}

void initSttrWeights(SttrLight& model, std::uint64_t seed) {
  const auto params = model.namedParameters();
  std::map<std::string, std::vector<float>> values;
  auto uniform = [&](const std::string& name, std::int64_t n, double bound) {
    std::vector<float> v(static_cast<std::size_t>(n));
    for (std::int64_t i = 0; i < n; ++i) {
      v[i] = static_cast<float>((2.0 * sttrInitUniform(seed, name, i) - 1.0) * bound);
    }
    return v;
  };
  for (const auto& [name, t] : params) {
    const Shape& s = t.shape();
    const std::int64_t n = t.numel();
    std::vector<float> v;
    if (endsWith(name, ".weight_g")) {
      continue;  // after its weight_v
    } else if (endsWith(name, ".weight_v")) {
      v = uniform(name, n, 1.0 / std::sqrt(static_cast<double>(n / s[0])));
    } else if (name.find(".convTrans.") != std::string::npos) {
      // nn.ConvTranspose2d default init: fan_in = weight.size(1) * k * k for weight and bias
      const Shape& ws = model.stateDict().at(name.substr(0, name.rfind('.')) + ".weight").shape();
      v = uniform(name, n, 1.0 / std::sqrt(static_cast<double>(ws[1] * ws[2] * ws[3])));
    } else if (endsWith(name, "in_proj_weight")) {
      v = uniform(name, n, std::sqrt(6.0 / static_cast<double>(s[0] + s[1])));  // xavier_uniform
    } else if (endsWith(name, "out_proj.weight")) {
      v = uniform(name, n, 1.0 / std::sqrt(static_cast<double>(s[1])));
    } else if (s.size() == 4 && endsWith(name, ".weight")) {
      // kaiming_normal_(mode='fan_out', nonlinearity='relu')
      const double sd = std::sqrt(2.0 / static_cast<double>(s[0] * s[2] * s[3]));
      v.resize(static_cast<std::size_t>(n));
      for (std::int64_t i = 0; i < n; ++i) v[i] = static_cast<float>(sttrInitNormal(seed, name, i) * sd);
    } else if (s.size() == 1 && endsWith(name, ".weight")) {
      v.assign(static_cast<std::size_t>(n), 1.0f);  // BatchNorm / LayerNorm
    } else {
      v.assign(static_cast<std::size_t>(n), 0.0f);  // biases, phi
    }
    values[name] = std::move(v);
  }
  for (const auto& [name, t] : params) {
    if (!endsWith(name, ".weight_g")) continue;
    const std::string vname = name.substr(0, name.size() - 2) + "_v";
    const std::vector<float>& v = values.at(vname);
    const std::int64_t o = t.numel(), k = static_cast<std::int64_t>(v.size()) / o;
    std::vector<float> g(static_cast<std::size_t>(o));
    for (std::int64_t i = 0; i < o; ++i) {
      double acc = 0;
      for (std::int64_t j = 0; j < k; ++j) acc += static_cast<double>(v[i * k + j]) * v[i * k + j];
      g[i] = static_cast<float>(std::sqrt(acc));
    }
    values[name] = std::move(g);
  }
  for (const auto& [name, t] : params) t.copyFromHost(values.at(name));
}

void loadSttrWeights(SttrLight& model, const std::filesystem::path& path) {
  SafetensorsFile f = readSafetensors(path);  // verifies the checksum when the file has one
  if (looksLikeGradientFile(f.metadata)) {
    throw Error(fmt::format("{}: a gradient file (written by `endodepth grad`), not weights", path.string()));
  }
  for (const std::string& bn : model.batchNormNames()) f.tensors.erase(bn + ".num_batches_tracked");
  model.loadStateDict(f);
}

std::unique_ptr<SttrLight> loadSttrModel(const std::filesystem::path& path) {
  Initializer init(0);
  auto model = std::make_unique<SttrLight>(init);
  loadSttrWeights(*model, path);
  return model;
}

void saveSttrWeights(const SttrLight& model, const std::filesystem::path& path,
                     const std::map<std::string, std::string>& metadata) {
  SafetensorsFile f;
  f.metadata = metadata;
  f.metadata.emplace("format", "pt");
  f.metadata.emplace("model", "sttr-light");
  for (const auto& [name, t] : model.namedParameters()) f.tensors.emplace(name, toHostTensor(t));
  for (const std::string& bn : model.batchNormNames()) {
    HostTensor h;
    h.dtype = "I64";
    h.shape = {};
    h.data.assign(8, 0);
    f.tensors.emplace(bn + ".num_batches_tracked", std::move(h));
  }
  writeSafetensors(path, f);
}

Tensor sttrNormalizeImages(const std::vector<std::vector<std::uint8_t>>& rgb, int height, int width) {
  // albumentations' normalize, as the official data loader: (v - 255 mean) * (1 / (255 std)) in float32
  const float mean[3] = {0.485f, 0.456f, 0.406f}, stdv[3] = {0.229f, 0.224f, 0.225f};
  const std::size_t plane = static_cast<std::size_t>(height) * width;
  std::vector<float> out(rgb.size() * 3 * plane);
  for (std::size_t n = 0; n < rgb.size(); ++n) {
    if (rgb[n].size() != 3 * plane) {
      throw Error(fmt::format("sttrNormalizeImages: image {} has {} bytes, expected {}x{}x3", n,
                              rgb[n].size(), width, height));
    }
    for (int c = 0; c < 3; ++c) {
      const float m = mean[c] * 255.0f, inv = 1.0f / (stdv[c] * 255.0f);
      float* dst = out.data() + (n * 3 + c) * plane;
      for (std::size_t i = 0; i < plane; ++i) dst[i] = (static_cast<float>(rgb[n][3 * i + c]) - m) * inv;
    }
  }
  return Tensor::fromHost(out, {static_cast<std::int64_t>(rgb.size()), 3, height, width});
}

std::filesystem::path shippedSttrWeights() {
  try {
    return findShippedModel(kShippedSttrWeights);
  } catch (const Error& e) {
    throw Error(
        fmt::format("{}\npass --weights FILE, or train the model with tools/train-endo-model.sh", e.what()));
  }
}

}  // namespace endodepth::nets
