// Batching with background prefetch: N worker threads build whole batches ahead of the trainer
// into a bounded window, so decoding and augmentation overlap the training step.
//
//   DataLoader loader(dataset, {.batch_size = 4, .workers = 2, .seed = 7});
//   for (int64_t epoch = 0; ...; ++epoch) {
//     loader.start_epoch(epoch);
//     for (Batch b; loader.next(b);) train_step(b);
//   }
//
// Deterministic: the order of epoch e is a shuffle seeded by (seed, e), and sample i's
// augmentation generator is seeded by (seed, e, i), so the batches are the same whatever the number
// of workers or their timing; next() hands them out in order.
// Bounded: at most `prefetch` batches are built or waiting beyond the one the trainer holds.
// Errors: an exception in a worker (a file that became unreadable) is rethrown by next().
// Threads: the workers use plain loops and OpenCV only, never the engine's OpenMP ops, so they do
// not start OpenMP teams that would fight the training step for the two cores, and they run at
// the idle scheduling priority (SCHED_IDLE), so that they fill the step's idle moments rather
// than take a core from its OpenMP team.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <exception>
#include <map>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#include "dynamicdepth/data/dataset.h"
#include "dynamicdepth/data/sample.h"

namespace dd::data {

struct LoaderOptions {
  int64_t batch_size = 4;
  bool shuffle = true;
  bool drop_last = true;  // drop the last incomplete batch (training); false keeps it (evaluation)
  int workers = 2;        // 0: load in next() on the calling thread
  int prefetch = 4;       // batches built ahead of the consumer (>= 1)
  uint64_t seed = 0;
};

class DataLoader {
 public:
  DataLoader(std::shared_ptr<const Dataset> dataset, const LoaderOptions& options);
  ~DataLoader();
  DataLoader(const DataLoader&) = delete;
  DataLoader& operator=(const DataLoader&) = delete;

  // Starts (or restarts) epoch e: the workers drop what they built for the previous one.
  void start_epoch(int64_t epoch);
  // The next batch of the epoch; false when the epoch is over.
  bool next(Batch& batch);

  int64_t batches_per_epoch() const { return num_batches_; }
  const std::vector<int64_t>& order() const { return order_; }  // sample indices of this epoch
  const Dataset& dataset() const { return *dataset_; }

  // The batch k of epoch e, built on the calling thread (what a worker builds, for checks).
  Batch build(int64_t epoch, int64_t k) const;
  // Seed of sample i's augmentation generator in epoch e.
  static uint64_t sample_seed(uint64_t seed, int64_t epoch, int64_t index);

 private:
  struct Slot {
    Batch batch;
    std::exception_ptr error;  // rethrown by next() when the trainer reaches this batch
  };
  void worker_loop();
  std::vector<int64_t> epoch_order(int64_t epoch) const;
  std::vector<int64_t> batch_indices(const std::vector<int64_t>& order, int64_t k) const;
  Batch build_indices(const std::vector<int64_t>& indices, int64_t epoch) const;

  std::shared_ptr<const Dataset> dataset_;
  LoaderOptions options_;
  int64_t num_batches_ = 0;

  std::mutex mutex_;
  std::condition_variable work_cv_, ready_cv_;
  bool stop_ = false;
  int64_t generation_ = 0;  // bumped by start_epoch; stale results are dropped
  int64_t epoch_ = 0;
  std::vector<int64_t> order_;
  int64_t next_to_build_ = 0, next_to_return_ = 0;
  std::map<int64_t, Slot> ready_;
  std::vector<std::thread> workers_;
};

}  // namespace dd::data
