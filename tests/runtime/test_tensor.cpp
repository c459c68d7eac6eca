// Tensors: host transfers, shape checks that name the op, the buffer pool and its guard zones.
#include <gtest/gtest.h>

#include <limits>

#include <memory>
#include <string>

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

TEST(BufferPool, CacheLimitDropsCachedBuffersLargestFirstAndNeverThoseInUse) {
  auto& ctx = Context::global();
  const auto pool = std::make_shared<BufferPool>(ctx.clContext(), ctx.queue(), false);
  const std::size_t mb = 1u << 20;
  std::size_t cap = 0;
  const auto take = [&](std::size_t bytes) { return std::make_pair(pool->acquire(bytes, &cap), cap); };
  const auto give = [&](const std::pair<cl::Buffer, std::size_t>& b) { pool->release(b.first, b.second, 1); };
  {
    auto a = take(8 * mb), b = take(4 * mb), c = take(2 * mb);
    give(a);
    give(b);
    give(c);
  }
  EXPECT_EQ(pool->stats().bytes_cached, 14 * mb) << "no cap: everything stays cached";
  pool->setCacheLimit(7 * mb);  // drops the 8 MB buffer only: 6 MB cached fit
  EXPECT_EQ(pool->stats().bytes_cached, 6 * mb);
  EXPECT_EQ(pool->cacheLimit(), 7 * mb);
  // Under a cap a request takes the smallest cached buffer of up to twice its size class: 3 MB gets the 4 MB one.
  const auto d = take(3 * mb);
  EXPECT_EQ(d.second, 4 * mb);
  EXPECT_EQ(pool->stats().reuses, 1u);
  EXPECT_EQ(pool->stats().bytes_cached, 2 * mb);
  // 5 MB: nothing cached fits; 4 + 2 + 5 MB would exceed the cap, so the 2 MB buffer goes first.
  const auto e = take(5 * mb);
  EXPECT_EQ(pool->stats().bytes_cached, 0u);
  EXPECT_EQ(pool->stats().bytes_in_use, 9 * mb);
  // A request above the cap still succeeds: buffers in use are never dropped.
  const auto f = take(16 * mb);
  EXPECT_EQ(pool->stats().bytes_in_use, 25 * mb);
  EXPECT_EQ(pool->stats().peak_bytes_held, 25 * mb);
  // Released buffers stay cached only while the total fits the cap.
  give(e);
  give(d);
  EXPECT_EQ(pool->stats().bytes_cached, 0u) << "16 MB in use: nothing more fits";
  give(f);
  EXPECT_EQ(pool->stats().bytes_cached, 0u) << "16 MB alone exceeds the cap";
  EXPECT_EQ(pool->stats().bytes_in_use, 0u);
  // Below the cap, freed buffers are cached and reused as without one.
  give(take(mb));
  give(take(mb));
  EXPECT_EQ(pool->stats().reuses, 2u);
  EXPECT_EQ(pool->stats().bytes_cached, mb);
  pool->setCacheLimit(std::numeric_limits<std::size_t>::max());
  ctx.finish();
}

TEST(BufferPool, CachedBuffersStayWithinTheSlackAboveTheHighWater) {
  auto& ctx = Context::global();
  const std::size_t mb = 1u << 20;
  std::size_t cap = 0;
  for (const bool bounded : {true, false}) {
    const auto pool = std::make_shared<BufferPool>(ctx.clContext(), ctx.queue(), false);
    pool->setCacheSlack(2 * mb, bounded ? 16 : 0);
    const auto take = [&](std::size_t bytes) { return std::make_pair(pool->acquire(bytes, &cap), cap); };
    const auto give = [&](const std::pair<cl::Buffer, std::size_t>& b) {
      pool->release(b.first, b.second, 1);
    };
    give(take(8 * mb));  // high water 8 MB
    give(take(4 * mb));  // reuses nothing (another class); 8 + 4 <= max(8, 4) + 2? no: the 8 MB buffer goes
    EXPECT_EQ(pool->stats().high_water, 8 * mb);
    EXPECT_EQ(pool->stats().bytes_cached, bounded ? 4 * mb : 12 * mb);
    give(take(mb));  // 4 + 1 <= 8 + 2: both stay cached
    EXPECT_EQ(pool->stats().bytes_cached, bounded ? 5 * mb : 13 * mb);
    const auto a = take(4 * mb);  // reused from the free list: no driver allocation, nothing dropped
    EXPECT_EQ(pool->stats().reuses, 1u);
    const auto b = take(16 * mb);  // the high water rises to 20 MB: 4 + 16 + 1 cached <= 20 + 2
    EXPECT_EQ(pool->stats().high_water, 20 * mb);
    EXPECT_EQ(pool->stats().bytes_cached, bounded ? mb : 9 * mb);
    EXPECT_EQ(pool->stats().peak_bytes_held, bounded ? 21 * mb : 29 * mb);
    give(a);
    give(b);
    EXPECT_EQ(pool->stats().bytes_cached, bounded ? 21 * mb : 29 * mb) << "releasing drops nothing";
    EXPECT_EQ(pool->stats().driver_allocations, 4u);
    pool->resetPeak();
    EXPECT_EQ(pool->stats().high_water, 20 * mb) << "resetPeak keeps the high water";
    ctx.finish();
  }
}

// A pool with guard zones on the global context's queue, whatever ENDODEPTH_POOL_GUARD says.
std::shared_ptr<BufferPool> guardedPool() {
  auto& ctx = Context::global();
  return std::make_shared<BufferPool>(ctx.clContext(), ctx.queue(), true);
}

TEST(BufferPoolGuard, CatchesAKernelWritingPastTheEnd) {
  const auto pool = guardedPool();
  const int n = 1000;  // 4000 bytes, not a multiple of the fill kernel's 64-wide work-groups
  {
    const Storage s(pool, n * sizeof(float));
    // One element too many: the float right after the requested bytes, well inside the size class.
    launch1d({"elementwise.cl", "fill"}, n + 1, 64, s.buffer(), n + 1, 1.0f);
  }
  const std::string msg = errorOf([&] { pool->checkGuards(); });
  EXPECT_NE(msg.find("1 overwritten pool guard"), std::string::npos) << msg;
  EXPECT_NE(msg.find("allocation of 4000 bytes"), std::string::npos) << msg;
  EXPECT_NE(msg.find("first bad byte at offset 4000 (0 past the end), 4 of the"), std::string::npos) << msg;
  EXPECT_EQ(errorOf([&] { pool->checkGuards(); }), "") << "a failure is reported once";
}

TEST(BufferPoolGuard, SitsRightAfterTheRequestedBytes) {
  const auto pool = guardedPool();
  auto& queue = Context::global().queue();
  const float one = 1.0f;
  const std::size_t bytes = 1000;
  {
    const Storage s(pool, bytes);
    ASSERT_GE(BufferPool::sizeClass(bytes + BufferPool::kGuardBytes), bytes + 100 + sizeof one);
    queue.enqueueWriteBuffer(s.buffer(), CL_TRUE, bytes - sizeof one, sizeof one,
                             &one);  // the last float: fine
  }
  EXPECT_EQ(errorOf([&] { pool->checkGuards(); }), "");
  {
    const Storage s(pool, bytes);  // the same buffer again, its guard written anew
    queue.enqueueWriteBuffer(s.buffer(), CL_TRUE, bytes + 100, sizeof one, &one);  // past the end
  }
  const std::string msg = errorOf([&] { pool->checkGuards(); });
  EXPECT_NE(msg.find("allocation of 1000 bytes"), std::string::npos) << msg;
  EXPECT_NE(msg.find("first bad byte at offset 1100 (100 past the end)"), std::string::npos) << msg;
  EXPECT_EQ(pool->stats().reuses, 1u);
}

TEST(BufferPoolGuard, TheSuiteRunsWithItAndNormalOpsPass) {
  if (!BufferPool::guardRequested())
    GTEST_SKIP() << "ENDODEPTH_POOL_GUARD=1 is not set (tests/CMakeLists.txt sets it)";
  const auto pool = Context::global().pool();
  EXPECT_TRUE(pool->guarded());
  Tensor x = Tensor::full({4097}, 1.0f);
  for (int i = 0; i < 50; ++i) x = add(x, scale(x, 0.0f));
  EXPECT_TRUE(testing::bitwiseEqual(x.toHost(), std::vector<float>(4097, 1.0f)));
  EXPECT_EQ(errorOf([&] { pool->checkGuards(); }), "");
}

// An overwritten guard nobody asked about still fails the process: the pool aborts when it goes.
TEST(BufferPoolGuardDeathTest, AnUnreportedOverwriteAbortsWhenThePoolGoes) {
  GTEST_FLAG_SET(death_test_style,
                 "threadsafe");  // the child starts afresh instead of forking an OpenCL process
  EXPECT_DEATH(
      {
        auto pool = guardedPool();
        {
          const Storage s(pool, 64);
          const float one = 1.0f;
          Context::global().queue().enqueueWriteBuffer(s.buffer(), CL_TRUE, 64, sizeof one, &one);
        }
        pool.reset();
      },
      "never reported by checkGuards");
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
