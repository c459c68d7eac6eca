// A pool of device buffers. Freed buffers go back to a free list keyed by a size class and are handed out
// again, so a training loop allocates from the driver only during its first step. Reuse is safe without host
// synchronisation because the runtime uses one in-order command queue: a kernel queued after the buffer is
// recycled runs after every kernel that used it before.
#pragma once

#include <cstddef>
#include <map>
#include <memory>
#include <mutex>
#include <vector>

#include "runtime/cl.h"

namespace endodepth {

struct PoolStats {
  std::size_t bytes_in_use = 0;        // capacity of buffers handed out and not yet returned
  std::size_t peak_bytes_in_use = 0;   // maximum of bytes_in_use since creation or resetPeak()
  std::size_t bytes_cached = 0;        // capacity of buffers sitting in free lists
  std::size_t driver_allocations = 0;  // clCreateBuffer calls
  std::size_t reuses = 0;              // requests served from a free list
};

class BufferPool : public std::enable_shared_from_this<BufferPool> {
 public:
  explicit BufferPool(cl::Context context) : context_(std::move(context)) {}

  // Size classes: 256 B minimum, then (4 + k) * 2^e for k in 0..3, so at most 25% of a buffer is slack.
  static std::size_t sizeClass(std::size_t bytes);

  // A buffer of at least `bytes` bytes (contents undefined). Throws endodepth::Error when the device is out
  // of memory.
  cl::Buffer acquire(std::size_t bytes, std::size_t* capacity);
  // Returns a buffer obtained from acquire() with its capacity.
  void release(cl::Buffer buffer, std::size_t capacity);
  // Drops every cached (free) buffer.
  void trim();
  void resetPeak();
  PoolStats stats() const;

 private:
  cl::Context context_;
  mutable std::mutex mutex_;
  std::multimap<std::size_t, cl::Buffer> free_;
  PoolStats stats_;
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
