#include "runtime/buffer_pool.h"

#include <fmt/format.h>

#include "runtime/error.h"

namespace endodepth {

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
  const std::size_t cls = sizeClass(bytes == 0 ? 1 : bytes);
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = free_.find(cls);
  if (it != free_.end()) {
    cl::Buffer b = std::move(it->second);
    free_.erase(it);
    stats_.bytes_cached -= cls;
    stats_.bytes_in_use += cls;
    stats_.peak_bytes_in_use = std::max(stats_.peak_bytes_in_use, stats_.bytes_in_use);
    ++stats_.reuses;
    *capacity = cls;
    return b;
  }
  cl_int err = CL_SUCCESS;
  cl::Buffer b;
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
  stats_.bytes_in_use += cls;
  stats_.peak_bytes_in_use = std::max(stats_.peak_bytes_in_use, stats_.bytes_in_use);
  *capacity = cls;
  return b;
}

void BufferPool::release(cl::Buffer buffer, std::size_t capacity) {
  std::lock_guard<std::mutex> lock(mutex_);
  stats_.bytes_in_use -= capacity;
  stats_.bytes_cached += capacity;
  free_.emplace(capacity, std::move(buffer));
}

void BufferPool::trim() {
  std::lock_guard<std::mutex> lock(mutex_);
  free_.clear();
  stats_.bytes_cached = 0;
}

void BufferPool::resetPeak() {
  std::lock_guard<std::mutex> lock(mutex_);
  stats_.peak_bytes_in_use = stats_.bytes_in_use;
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
  if (pool_) pool_->release(std::move(buffer_), capacity_);
}

}  // namespace endodepth
