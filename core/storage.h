// Storage: one 64-byte aligned float buffer, returned to a caching pool when the last tensor
// using it goes away. The pool keeps freed blocks by size class, so a training step that repeats
// the shapes of the previous one is served entirely from the pool (no malloc, no page faults).
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>

namespace dd {

class Storage {
 public:
  // numel floats, uninitialised. Throws dd::Error if the system is out of memory.
  static std::shared_ptr<Storage> allocate(int64_t numel);
  ~Storage();
  Storage(const Storage&) = delete;
  Storage& operator=(const Storage&) = delete;

  float* data() const { return data_; }
  int64_t numel() const { return numel_; }
  // Counts the in-place writes (Tensor::fill_, copy_, add_, mul_) into this buffer, through any
  // view of it, so that backward can tell a saved tensor that was overwritten after its op used it
  // (PyTorch's version counter). Raw writes through data() are not counted.
  uint64_t version() const { return version_; }
  void bump_version() { ++version_; }

 private:
  Storage(float* data, int64_t numel, size_t block_bytes)
      : data_(data), numel_(numel), block_bytes_(block_bytes) {}
  float* data_;
  int64_t numel_;
  size_t block_bytes_;  // size class of the block in the pool
  uint64_t version_ = 0;
};

// Counters of the pool, for tests and benchmarks of allocation churn.
struct PoolStats {
  int64_t system_allocs = 0;  // blocks obtained from the system (aligned_alloc) so far
  int64_t pool_hits = 0;      // allocations served from cached blocks so far
  int64_t bytes_in_use = 0;   // bytes of live blocks now
  int64_t bytes_cached = 0;   // bytes of free blocks kept for reuse now
  int64_t peak_bytes_in_use = 0;
};
PoolStats pool_stats();
void pool_empty_cache();  // returns every cached free block to the system

// Scratch memory for kernels (im2col columns, per-thread gradient buffers): a pooled block that
// lives for one scope. Scratch s(n); float* p = s.data();
class Scratch {
 public:
  explicit Scratch(int64_t numel) : storage_(Storage::allocate(numel)) {}
  float* data() const { return storage_->data(); }

 private:
  std::shared_ptr<Storage> storage_;
};

}  // namespace dd
