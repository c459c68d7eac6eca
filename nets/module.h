// Modules: named parameters in a tree, as PyTorch's nn.Module, so that weights are saved and loaded by the
// official state_dict names ("backbone.in_conv.0.weight").
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "runtime/safetensors.h"
#include "runtime/tensor.h"

namespace endodepth::nets {

class Module {
 public:
  Module() = default;
  Module(const Module&) = delete;
  Module& operator=(const Module&) = delete;
  virtual ~Module() = default;

  // Parameters of this module and its children, depth first in registration order, with dotted names.
  std::vector<std::pair<std::string, Tensor>> namedParameters() const;
  std::vector<Tensor> parameters() const;
  std::int64_t parameterCount() const;

  // Training mode (affects layers whose behaviour differs, e.g. the regression head); propagates to children.
  void train(bool on = true);
  void eval() { train(false); }
  bool training() const { return training_; }

  // name -> parameter, for loading and saving.
  std::map<std::string, Tensor> stateDict() const;

  // Copies every tensor of `file` into the parameter of the same name. Throws endodepth::Error naming every
  // missing, unexpected or mis-shaped tensor (all of them, not only the first) and the file. Names starting with
  // "__" are reserved for non-parameter content (a checkpoint's optimizer state) and ignored.
  // A tensor holding NaN or Inf is refused (naming it) before any parameter changes.
  void loadStateDict(const SafetensorsFile& file);

  void zeroGrad() const;

 protected:
  // Registers a parameter (a leaf requiring grad) of the given shape, initialised with `values` (size must
  // match).
  Tensor registerParameter(const std::string& name, const Shape& shape, const std::vector<float>& values);
  // Registers a child module; the caller keeps ownership (usually a member).
  template <typename M>
  M& registerModule(const std::string& name, std::unique_ptr<M> child) {
    M& ref = *child;
    children_.emplace_back(name, std::move(child));
    return ref;
  }
  virtual void onTrainChanged() {}

 private:
  void collect(const std::string& prefix, std::vector<std::pair<std::string, Tensor>>& out) const;

  std::vector<std::pair<std::string, Tensor>> params_;
  std::vector<std::pair<std::string, std::unique_ptr<Module>>> children_;
  bool training_ = true;
};

// Saves every parameter (F32) plus metadata, atomically (temporary file + rename).
void saveWeights(const Module& module, const std::filesystem::path& path,
                 const std::map<std::string, std::string>& metadata = {});
// True for names reserved for non-parameter content of weight files ("__optim__/...").
bool isReservedName(const std::string& name);

// Loads a safetensors weight file into the module (see Module::loadStateDict).
void loadWeights(Module& module, const std::filesystem::path& path);

// Host-side initialisers with a seeded generator, matching PyTorch's default schemes in distribution.
class Initializer {
 public:
  explicit Initializer(std::uint64_t seed) : rng_(seed) {}
  // U(-bound, bound)
  std::vector<float> uniform(std::int64_t n, float bound);
  // PyTorch's default for Conv/Linear weights: kaiming_uniform_(a = sqrt(5)) = U(-1/sqrt(fan_in),
  // 1/sqrt(fan_in)).
  std::vector<float> kaimingUniformDefault(std::int64_t n, std::int64_t fan_in);
  std::vector<float> constant(std::int64_t n, float value) const;

 private:
  std::mt19937_64 rng_;
};

}  // namespace endodepth::nets
