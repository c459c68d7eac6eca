// A pool of device buffers. Freed buffers go back to a free list keyed by a size class and are handed out
// again, so a training loop's steps reuse what the first one allocated. Optionally (setCacheSlack, which
// training sets) what the pool holds from the driver (in use + cached) stays within a slack of the most it ever
// had in use: cached buffers of classes the current phase does not ask for are dropped rather than kept next to
// new ones. Reuse is safe without host synchronisation because the runtime uses one in-order command queue: a
// kernel queued after the buffer is recycled runs after every kernel that used it before.
//
// Guard zones (ENDODEPTH_POOL_GUARD=1, set on every test by tests/CMakeLists.txt; off otherwise): every
// allocation gets kGuardBytes more, filled with a known pattern right after the requested bytes (not after the
// size-class capacity). On release the guard is read back without blocking, on the same in-order queue, and
// checked once the read has completed; an overwritten guard is reported on stderr at once, thrown by
// checkGuards(), and aborts the process when the pool is destroyed with it unreported.
#pragma once

#include <array>
#include <cstddef>
#include <deque>
#include <limits>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "runtime/cl.h"

namespace endodepth {

struct PoolStats {
  std::size_t bytes_in_use = 0;       // capacity of buffers handed out and not yet returned
  std::size_t peak_bytes_in_use = 0;  // maximum of bytes_in_use since creation or resetPeak()
  std::size_t bytes_cached = 0;       // capacity of buffers sitting in free lists
  std::size_t peak_bytes_held = 0;  // maximum of bytes_in_use + bytes_cached (what the driver has handed out)
  std::size_t high_water = 0;       // maximum of bytes_in_use since creation (resetPeak leaves it)
  std::size_t driver_allocations = 0;  // clCreateBuffer calls
  std::size_t reuses = 0;              // requests served from a free list
};

class BufferPool : public std::enable_shared_from_this<BufferPool> {
 public:
  // Bytes of the guard zone after each allocation (a 64-wide work-group of floats overrunning by all but one).
  static constexpr std::size_t kGuardBytes = 256;

  // `queue`: the context's in-order queue, which writes and reads the guards. guard: the guard zones are on.
  BufferPool(cl::Context context, cl::CommandQueue queue, bool guard);
  ~BufferPool();
  BufferPool(const BufferPool&) = delete;
  BufferPool& operator=(const BufferPool&) = delete;

  // Whether ENDODEPTH_POOL_GUARD asks for guard zones ("1").
  static bool guardRequested();

  // Size classes: 256 B minimum, then (4 + k) * 2^e for k in 0..3, so at most 25% of a buffer is slack.
  static std::size_t sizeClass(std::size_t bytes);

  // A buffer of at least `bytes` bytes (contents undefined). Throws endodepth::Error when the device is out
  // of memory.
  cl::Buffer acquire(std::size_t bytes, std::size_t* capacity);
  // Returns a buffer obtained from acquire(`bytes`) with its capacity; checks its guard (never throws).
  void release(cl::Buffer buffer, std::size_t capacity, std::size_t bytes);
  // Drops every cached (free) buffer.
  void trim();
  // Caps what the pool holds from the driver: bytes in use + cached stay at or below max(`bytes`, bytes in use).
  // Before a driver allocation, and after a release, cached buffers are dropped, largest first, until the total
  // fits or none is left (buffers in use are never touched, so a request larger than the cap still succeeds).
  // Default: no cap. Setting it applies it at once.
  void setCacheLimit(std::size_t bytes);
  std::size_t cacheLimit() const;
  // The slack above the high water of bytes in use: before a driver allocation, cached buffers are dropped,
  // largest first, until in use + cached + the request <= max(high water, in use + request) + slack, where
  // slack = max(`min_bytes`, high water / `divisor`) (`divisor` 0: no such bound, everything freed stays cached).
  // Default: off (divisor 0). Training sets 32 MiB and 1/16 (train::TrainingPoolBound): a 256x512 step
  // then holds 1.57 GB for a 1.49 GB peak in use instead of 1.77 GB (docs/performance.md), for a few dozen more
  // driver allocations per step; an inference step, whose buffers have more sizes, would reallocate ~90 per call.
  void setCacheSlack(std::size_t min_bytes, std::size_t divisor);
  void resetPeak();
  PoolStats stats() const;

  bool guarded() const { return guard_; }
  // Waits for every pending guard read-back; throws endodepth::Error listing the overwritten guards found since
  // the last call (they count as reported). Returns quietly when none was.
  void checkGuards();

 private:
  struct PendingGuard {
    cl::Event read;
    std::size_t bytes = 0, capacity = 0;
    std::array<unsigned char, kGuardBytes> seen{};
  };
  // Checks the completed read-backs, waiting for the oldest while more than max_pending are left; mutex_ held.
  void resolveGuards(std::size_t max_pending);
  // Drops cached buffers, largest first, until bytes in use + cached + `extra` <= the limit: cache_limit_ and,
  // when `new_allocation`, the slack above the high water; mutex_ held.
  void dropCachedAbove(std::size_t extra, bool new_allocation = false);
  void recordGuardFailure(std::string message);

  cl::Context context_;
  cl::CommandQueue queue_;
  bool guard_ = false;
  mutable std::mutex mutex_;
  std::multimap<std::size_t, cl::Buffer> free_;
  std::size_t cache_limit_ = std::numeric_limits<std::size_t>::max();
  std::size_t slack_min_ = std::size_t{32} << 20, slack_divisor_ = 0;
  PoolStats stats_;
  std::deque<PendingGuard> pending_;  // a deque: the read targets stay put while it grows
  std::vector<std::string> guard_failures_;
};

// A device allocation owned by tensors; returns itself to its pool when the last owner goes away.
class Storage {
 public:
  Storage(std::shared_ptr<BufferPool> pool, std::size_t bytes);
  ~Storage();
  Storage(const Storage&) = delete;
  Storage& operator=(const Storage&) = delete;

  const cl::Buffer& buffer() const { return buffer_; }
  std::size_t bytes() const { return bytes_; }

 private:
  std::shared_ptr<BufferPool> pool_;
  cl::Buffer buffer_;
  std::size_t bytes_ = 0;
  std::size_t capacity_ = 0;
};

}  // namespace endodepth
