// Modules: parameter naming, state dicts, weight files and their errors.
#include <gtest/gtest.h>

#include <filesystem>

#include "nets/module.h"
#include "runtime/error.h"
#include "runtime/ops.h"
#include "tests/support/compare.h"

namespace endodepth::nets {
namespace {

class Leaf : public Module {
 public:
  explicit Leaf(Initializer& init) {
    weight = registerParameter("weight", {3, 2}, init.kaimingUniformDefault(6, 2));
    bias = registerParameter("bias", {3}, init.constant(3, 0.5f));
  }
  Tensor weight, bias;
  int train_changes = 0;

 protected:
  void onTrainChanged() override { ++train_changes; }
};

class Tree : public Module {
 public:
  explicit Tree(Initializer& init) {
    scale = registerParameter("scale", {}, {2.0f});
    a = &registerModule("0", std::make_unique<Leaf>(init));
    b = &registerModule("head", std::make_unique<Leaf>(init));
  }
  Tensor scale;
  Leaf* a;
  Leaf* b;
};

std::filesystem::path tmp(const std::string& n) {
  return std::filesystem::temp_directory_path() / ("endodepth_nets_" + std::to_string(::getpid()) + n);
}

TEST(Module, NamesFollowTheTreeInRegistrationOrder) {
  Initializer init(1);
  Tree t(init);
  std::vector<std::string> names;
  for (const auto& [n, p] : t.namedParameters()) names.push_back(n);
  EXPECT_EQ(names, (std::vector<std::string>{"scale", "0.weight", "0.bias", "head.weight", "head.bias"}));
  EXPECT_EQ(t.parameterCount(), 1 + 2 * (6 + 3));
  for (const auto& p : t.parameters()) {
    EXPECT_TRUE(p.requiresGrad());
    EXPECT_TRUE(p.isLeaf());
  }
  EXPECT_EQ(t.a->weight.name(), "weight");
}

TEST(Module, TrainModePropagates) {
  Initializer init(1);
  Tree t(init);
  EXPECT_TRUE(t.training());
  t.eval();
  EXPECT_FALSE(t.training());
  EXPECT_FALSE(t.b->training());
  EXPECT_EQ(t.b->train_changes, 1);
}

TEST(Module, InitializerIsSeededAndBounded) {
  Initializer i1(7), i2(7), i3(8);
  const auto a = i1.kaimingUniformDefault(1000, 16), b = i2.kaimingUniformDefault(1000, 16);
  EXPECT_EQ(a, b);
  EXPECT_NE(a, i3.kaimingUniformDefault(1000, 16));
  for (float v : a) EXPECT_LE(std::abs(v), 0.25f);
}

TEST(Weights, SaveAndLoadRoundTrip) {
  Initializer i1(1), i2(2);
  Tree src(i1), dst(i2);
  const auto p = tmp("roundtrip.safetensors");
  saveWeights(src, p, {{"model", "tree"}});
  loadWeights(dst, p);
  for (const auto& [name, t] : src.stateDict()) {
    EXPECT_TRUE(testing::bitwiseEqual(t.toHost(), dst.stateDict().at(name).toHost(), name));
  }
  EXPECT_EQ(readSafetensors(p).metadata.at("model"), "tree");
  std::filesystem::remove(p);
}

TEST(Weights, MismatchNamesEveryProblem) {
  Initializer init(1);
  Tree t(init);
  SafetensorsFile f;
  f.path = "ckpt.safetensors";
  for (const auto& [name, p] : t.stateDict()) f.tensors[name] = toHostTensor(p);
  f.tensors.erase("0.bias");
  f.tensors.erase("head.weight");
  f.tensors["extra.thing"] = HostTensor::fromFloat({1.0f}, {1});
  f.tensors["scale"] = HostTensor::fromFloat({1.0f, 2.0f}, {2});
  try {
    t.loadStateDict(f);
    FAIL();
  } catch (const Error& e) {
    const std::string msg = e.what();
    for (const char* needle : {"ckpt.safetensors", "missing (2)", "0.bias", "head.weight", "unexpected (1)",
                               "extra.thing", "wrong shape (1)", "scale (file [2], model [])"}) {
      EXPECT_NE(msg.find(needle), std::string::npos) << needle << "\n" << msg;
    }
  }
  EXPECT_THROW(loadWeights(t, tmp("missing.safetensors")), Error);
}

TEST(Module, ParametersTrainWithAutograd) {
  Initializer init(3);
  Leaf leaf(init);
  const Tensor x = Tensor::fromHost({1.0f, 2.0f}, {2, 1});
  sum(matmul(leaf.weight, x)).backward();  // d/dW = 1 * x^T per row
  EXPECT_TRUE(testing::allClose(leaf.weight.grad(), {1, 2, 1, 2, 1, 2}, 0, 0, "dW"));
  leaf.zeroGrad();
  EXPECT_FALSE(leaf.weight.grad().defined());
}

}  // namespace
}  // namespace endodepth::nets

#include "nets/layers.h"
#include "runtime/ops_conv.h"

namespace endodepth::nets {
namespace {

TEST(Layers, NamesShapesAndForwardMatchTheOps) {
  Initializer init(5);
  Conv2d conv(init, 3, 4, 3, 2, 1, false);
  EXPECT_EQ(conv.weight.shape(), (Shape{4, 3, 3, 3}));
  EXPECT_FALSE(conv.bias.defined());
  EXPECT_EQ(conv.namedParameters().size(), 1u);
  ConvTranspose2d up(init, 4, 2, 3, 2, 0);
  EXPECT_EQ(up.weight.shape(), (Shape{4, 2, 3, 3}));
  BatchNorm2d bn(init, 4);
  Linear lin(init, 6, 5);
  EXPECT_EQ(lin.weight.shape(), (Shape{5, 6}));
  LayerNorm ln(init, 5);
  std::vector<float> xv(2 * 3 * 9 * 11);
  for (std::size_t i = 0; i < xv.size(); ++i) xv[i] = static_cast<float>((i * 37) % 17) / 17.0f - 0.5f;
  const Tensor x = Tensor::fromHost(xv, {2, 3, 9, 11});
  const Tensor y = bn.forward(conv.forward(x));
  EXPECT_EQ(y.shape(), (Shape{2, 4, 5, 6}));
  EXPECT_TRUE(testing::bitwiseEqual(conv.forward(x).toHost(), conv2d(x, conv.weight, {}, 2, 1).toHost()));
  EXPECT_EQ(up.forward(y).shape(), (Shape{2, 2, 11, 13}));
  EXPECT_EQ(ln.forward(lin.forward(Tensor::zeros({7, 6}))).shape(), (Shape{7, 5}));
}

}  // namespace
}  // namespace endodepth::nets
