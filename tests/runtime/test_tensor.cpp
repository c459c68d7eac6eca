// Tensors: host transfers, shape checks that name the op, the buffer pool.
#include <gtest/gtest.h>

#include "runtime/context.h"
#include "runtime/error.h"
#include "runtime/ops.h"
#include "tests/support/compare.h"

namespace endodepth {
namespace {

template <typename F>
std::string errorOf(F&& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

TEST(Tensor, HostRoundTripAndShape) {
  std::vector<float> v(2 * 3 * 5);
  for (std::size_t i = 0; i < v.size(); ++i) v[i] = static_cast<float>(i) - 7.5f;
  const Tensor t = Tensor::fromHost(v, {2, 3, 5});
  EXPECT_EQ(t.numel(), 30);
  EXPECT_EQ(t.ndim(), 3);
  EXPECT_EQ(t.size(-1), 5);
  EXPECT_EQ(t.size(0), 2);
  EXPECT_EQ(t.shapeStr(), "[2,3,5]");
  EXPECT_TRUE(testing::bitwiseEqual(t.toHost(), v));
  EXPECT_THROW(t.size(3), Error);
  EXPECT_EQ(Tensor::full({}, 3.5f).item(), 3.5f);
  EXPECT_TRUE(testing::bitwiseEqual(Tensor::zeros({4}).toHost(), std::vector<float>(4, 0.0f)));
  const Tensor c = t.clone();
  EXPECT_NE(c.impl(), t.impl());
  EXPECT_TRUE(testing::bitwiseEqual(c.toHost(), v));
}

TEST(Tensor, BadConstructionIsAnError) {
  EXPECT_NE(errorOf([] { Tensor::fromHost({1, 2, 3}, {2, 2}); }).find("Tensor::fromHost"), std::string::npos);
  EXPECT_NE(errorOf([] { Tensor::empty({2, -1}); }).find("negative"), std::string::npos);
  EXPECT_NE(errorOf([] { Tensor::zeros({3}).item(); }).find("Tensor::item"), std::string::npos);
  EXPECT_NE(errorOf([] { Tensor().shape(); }).find("undefined"), std::string::npos);
}

TEST(Tensor, EveryOpChecksShapesAndNamesItself) {
  const Tensor a = Tensor::zeros({2, 3}), b = Tensor::zeros({3, 2}), c3 = Tensor::zeros({4, 3, 2});
  EXPECT_NE(errorOf([&] { add(a, b); }).find("add: operands have different shapes [2,3] and [3,2]"),
            std::string::npos);
  EXPECT_NE(errorOf([&] { mul(a, b); }).find("mul:"), std::string::npos);
  EXPECT_NE(errorOf([&] { matmul(a, a); }).find("matmul: inner dimensions differ"), std::string::npos);
  EXPECT_NE(errorOf([&] { matmul(Tensor::zeros({5}), a); }).find("matmul: operands must be 2-D or 3-D"),
            std::string::npos);
  EXPECT_NE(errorOf([&] {
              matmul(c3, Tensor::zeros({5, 2, 3}));
            }).find("matmul: batch sizes differ"),
            std::string::npos);
  EXPECT_NE(errorOf([&] { relu(Tensor()); }).find("relu:"), std::string::npos);
  EXPECT_NE(errorOf([&] { mean(Tensor::zeros({0})); }).find("mean: the tensor is empty"), std::string::npos);
  EXPECT_EQ(errorOf([&] { matmul(a, b); }), "");
}

TEST(Tensor, EmptyTensorsWork) {
  const Tensor e = Tensor::zeros({0, 3});
  EXPECT_EQ(e.numel(), 0);
  EXPECT_TRUE(e.toHost().empty());
  EXPECT_EQ(add(e, e).numel(), 0);
  EXPECT_EQ(sum(e).item(), 0.0f);
  const Tensor m = matmul(Tensor::zeros({2, 0}), Tensor::zeros({0, 3}));
  EXPECT_TRUE(testing::bitwiseEqual(m.toHost(), std::vector<float>(6, 0.0f)));
}

TEST(BufferPool, SizeClassesBoundSlack) {
  for (std::size_t bytes : {1ul, 255ul, 256ul, 257ul, 1000ul, 4096ul, 4097ul, 123457ul, 1ul << 30}) {
    const std::size_t c = BufferPool::sizeClass(bytes);
    EXPECT_GE(c, bytes);
    if (bytes > 256) {
      EXPECT_LE(static_cast<double>(c), 1.25 * static_cast<double>(bytes) + 1) << bytes;
    }
  }
  EXPECT_EQ(BufferPool::sizeClass(1000), BufferPool::sizeClass(1001));
}

TEST(BufferPool, FreedBuffersAreReused) {
  auto pool = Context::global().pool();
  { Tensor warm = Tensor::empty({1000, 7}); }
  const PoolStats before = pool->stats();
  for (int i = 0; i < 10; ++i) {
    Tensor t = Tensor::empty({1000, 7});
  }
  const PoolStats after = pool->stats();
  EXPECT_EQ(after.driver_allocations, before.driver_allocations) << "all ten came from the free list";
  EXPECT_EQ(after.reuses, before.reuses + 10);
  EXPECT_EQ(after.bytes_in_use, before.bytes_in_use);
  pool->resetPeak();
  {
    Tensor big = Tensor::empty({1 << 20});
    EXPECT_GE(pool->stats().peak_bytes_in_use, before.bytes_in_use + (4u << 20));
  }
  pool->trim();
  EXPECT_EQ(pool->stats().bytes_cached, 0u);
}

TEST(Tensor, QueuedOpsNeedNoFinishBetweenThem) {
  // A chain of 200 dependent ops is queued without any host synchronisation; the in-order queue orders them
  // and the pool recycles intermediates safely.
  Tensor x = Tensor::full({4097}, 1.0f);
  for (int i = 0; i < 200; ++i) x = add(x, scale(x, 0.0f));  // x stays 1
  x = scale(x, 3.0f);
  EXPECT_TRUE(testing::bitwiseEqual(x.toHost(), std::vector<float>(4097, 3.0f)));
}

}  // namespace
}  // namespace endodepth
