#include "runtime/buffer_pool.h"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>

#include "runtime/error.h"

#if defined(__SANITIZE_ADDRESS__)
#define ENDODEPTH_LSAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define ENDODEPTH_LSAN 1
#endif
#endif
#ifdef ENDODEPTH_LSAN
#include <sanitizer/lsan_interface.h>
#endif

namespace endodepth {
namespace {

// Read-backs left pending before release() waits for the oldest.
constexpr std::size_t kMaxPendingGuards = 1024;
constexpr std::size_t kNoWait = std::numeric_limits<std::size_t>::max();

// Set by an atexit handler registered with the first guarded pool, so before the global context goes: from then
// on a pool does not wait for its queue (PoCL, compiling a kernel still queued, crashes once LLVM's statics are gone).
std::atomic<bool> g_exiting{false};

// The guard pattern: the float 0x7fc0dead (a quiet NaN, so a kernel reading past the end also shows) repeated.
const std::array<unsigned char, BufferPool::kGuardBytes>& guardPattern() {
  static const auto pattern = [] {
    std::array<unsigned char, BufferPool::kGuardBytes> p{};
    const std::uint32_t word = 0x7fc0deadu;
    for (std::size_t i = 0; i < p.size(); i += sizeof word) std::memcpy(p.data() + i, &word, sizeof word);
    return p;
  }();
  return pattern;
}

}  // namespace

BufferPool::BufferPool(cl::Context context, cl::CommandQueue queue, bool guard)
    : context_(std::move(context)), queue_(std::move(queue)), guard_(guard) {
  if (guard_) {
    static const int registered = std::atexit([] { g_exiting = true; });
    static_cast<void>(registered);
  }
}

BufferPool::~BufferPool() {
  if (!guard_) return;
  std::lock_guard<std::mutex> lock(mutex_);
  // At exit only the read-backs already done are checked; the others keep their targets (leaked on purpose).
  resolveGuards(g_exiting ? kNoWait : 0);
  if (!pending_.empty()) {
    [[maybe_unused]] const auto* leaked = new std::deque<PendingGuard>(std::move(pending_));
#ifdef ENDODEPTH_LSAN
    __lsan_ignore_object(leaked);  // not a leak for LeakSanitizer (ENDODEPTH_SANITIZE builds)
#endif
  }
  if (!guard_failures_.empty()) {
    std::fprintf(stderr,
                 "endodepth: %zu overwritten pool guard(s) never reported by checkGuards(); aborting\n",
                 guard_failures_.size());
    std::abort();
  }
}

bool BufferPool::guardRequested() {
  const char* env = std::getenv("ENDODEPTH_POOL_GUARD");
  return env != nullptr && std::string(env) == "1";
}

std::size_t BufferPool::sizeClass(std::size_t bytes) {
  constexpr std::size_t kMin = 256;
  if (bytes <= kMin) return kMin;
  std::size_t e = 1;
  while ((e << 3) < bytes) e <<= 1;  // e: largest power of two with 8e >= bytes ... search (4+k)e
  for (;;) {
    for (std::size_t k = 4; k < 8; ++k) {
      if (k * e >= bytes) return k * e;
    }
    e <<= 1;
  }
}

cl::Buffer BufferPool::acquire(std::size_t bytes, std::size_t* capacity) {
  std::size_t cls = sizeClass((bytes == 0 ? 1 : bytes) + (guard_ ? kGuardBytes : 0));
  std::lock_guard<std::mutex> lock(mutex_);
  cl::Buffer b;
  auto it = free_.find(cls);
  if (it == free_.end() && cache_limit_ != std::numeric_limits<std::size_t>::max()) {
    // Under a cap, a cached buffer of up to twice the size class serves the request too (best fit), so that
    // stages with different shapes share buffers instead of the cap trading one set for another.
    it = free_.lower_bound(cls);
    if (it != free_.end() && it->first > 2 * cls) it = free_.end();
  }
  if (it != free_.end()) {
    cls = it->first;
    b = std::move(it->second);
    free_.erase(it);
    stats_.bytes_cached -= cls;
    ++stats_.reuses;
  } else {
    dropCachedAbove(cls, true);
    cl_int err = CL_SUCCESS;
    for (int attempt = 0; attempt < 2; ++attempt) {
      try {
        b = cl::Buffer(context_, CL_MEM_READ_WRITE, cls);
        err = CL_SUCCESS;
        break;
      } catch (const cl::Error& e) {
        err = e.err();
        free_.clear();  // give cached memory back to the driver and try once more
        stats_.bytes_cached = 0;
      }
    }
    if (err != CL_SUCCESS) {
      throw Error(fmt::format("device memory allocation of {} bytes failed ({}); {} bytes in use", cls,
                              clErrorName(err), stats_.bytes_in_use));
    }
    ++stats_.driver_allocations;
  }
  if (guard_) {
    try {  // the pattern is static, so the write need not block
      queue_.enqueueWriteBuffer(b, CL_FALSE, bytes, kGuardBytes, guardPattern().data());
    } catch (const cl::Error& e) {
      free_.emplace(cls, std::move(b));
      stats_.bytes_cached += cls;
      throw ClError(fmt::format("writing the pool guard after {} bytes", bytes), e.err());
    }
  }
  stats_.bytes_in_use += cls;
  stats_.peak_bytes_in_use = std::max(stats_.peak_bytes_in_use, stats_.bytes_in_use);
  stats_.high_water = std::max(stats_.high_water, stats_.bytes_in_use);
  stats_.peak_bytes_held = std::max(stats_.peak_bytes_held, stats_.bytes_in_use + stats_.bytes_cached);
  *capacity = cls;
  return b;
}

void BufferPool::release(cl::Buffer buffer, std::size_t capacity, std::size_t bytes) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (guard_) {
    // Queued behind every kernel that used the buffer and ahead of every later user: no synchronisation.
    PendingGuard& g = pending_.emplace_back();
    g.bytes = bytes;
    g.capacity = capacity;
    try {
      queue_.enqueueReadBuffer(buffer, CL_FALSE, bytes, kGuardBytes, g.seen.data(), nullptr, &g.read);
    } catch (const cl::Error& e) {
      pending_.pop_back();
      recordGuardFailure(
          fmt::format("reading the pool guard after {} bytes failed ({})", bytes, clErrorName(e.err())));
    }
    resolveGuards(kMaxPendingGuards);
  }
  stats_.bytes_in_use -= capacity;
  stats_.bytes_cached += capacity;
  free_.emplace(capacity, std::move(buffer));
  dropCachedAbove(0);
}

void BufferPool::resolveGuards(std::size_t max_pending) {
  while (!pending_.empty()) {
    PendingGuard& g = pending_.front();
    try {
      if (pending_.size() <= max_pending &&
          g.read.getInfo<CL_EVENT_COMMAND_EXECUTION_STATUS>() != CL_COMPLETE)
        break;
      g.read.wait();
      const auto& want = guardPattern();
      std::size_t first = kGuardBytes, changed = 0;
      for (std::size_t i = 0; i < kGuardBytes; ++i) {
        if (g.seen[i] == want[i]) continue;
        first = std::min(first, i);
        ++changed;
      }
      if (changed > 0) {
        recordGuardFailure(
            fmt::format("pool guard overwritten after an allocation of {} bytes (size class {}): first bad "
                        "byte at offset "
                        "{} ({} past the end), {} of the {} guard bytes changed",
                        g.bytes, g.capacity, g.bytes + first, first, changed, kGuardBytes));
      }
    } catch (const cl::Error& e) {
      recordGuardFailure(fmt::format("reading back the pool guard after {} bytes failed ({})", g.bytes,
                                     clErrorName(e.err())));
    }
    pending_.pop_front();
  }
}

void BufferPool::recordGuardFailure(std::string message) {
  std::fprintf(stderr, "endodepth: %s\n", message.c_str());  // at once: the failing test's output shows it
  guard_failures_.push_back(std::move(message));
}

void BufferPool::checkGuards() {
  std::vector<std::string> failures;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    resolveGuards(0);
    failures.swap(guard_failures_);
  }
  if (!failures.empty()) {
    throw Error(fmt::format("{} overwritten pool guard(s): {}", failures.size(), fmt::join(failures, "; ")));
  }
}

void BufferPool::trim() {
  std::lock_guard<std::mutex> lock(mutex_);
  free_.clear();
  stats_.bytes_cached = 0;
}

void BufferPool::setCacheLimit(std::size_t bytes) {
  std::lock_guard<std::mutex> lock(mutex_);
  cache_limit_ = bytes;
  dropCachedAbove(0);
}

std::size_t BufferPool::cacheLimit() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return cache_limit_;
}

void BufferPool::setCacheSlack(std::size_t min_bytes, std::size_t divisor) {
  std::lock_guard<std::mutex> lock(mutex_);
  slack_min_ = min_bytes;
  slack_divisor_ = divisor;
}

void BufferPool::dropCachedAbove(std::size_t extra, bool new_allocation) {
  std::size_t limit = cache_limit_;
  if (new_allocation && slack_divisor_ > 0) {
    const std::size_t slack = std::max(slack_min_, stats_.high_water / slack_divisor_);
    limit = std::min(limit, std::max(stats_.high_water, stats_.bytes_in_use + extra) + slack);
  }
  const auto over = [&] {
    const std::size_t held = stats_.bytes_in_use + stats_.bytes_cached;
    return held > limit || extra > limit - held;
  };
  while (!free_.empty() && over()) {
    auto largest = std::prev(free_.end());
    stats_.bytes_cached -= largest->first;
    free_.erase(largest);  // the driver frees it once the queued kernels that use it are done
  }
}

void BufferPool::resetPeak() {
  std::lock_guard<std::mutex> lock(mutex_);
  stats_.peak_bytes_in_use = stats_.bytes_in_use;
  stats_.peak_bytes_held = stats_.bytes_in_use + stats_.bytes_cached;
}

PoolStats BufferPool::stats() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return stats_;
}

Storage::Storage(std::shared_ptr<BufferPool> pool, std::size_t bytes)
    : pool_(std::move(pool)), bytes_(bytes) {
  buffer_ = pool_->acquire(bytes, &capacity_);
}

Storage::~Storage() {
  if (pool_) pool_->release(std::move(buffer_), capacity_, bytes_);
}

}  // namespace endodepth
