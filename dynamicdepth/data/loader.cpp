#include "dynamicdepth/data/loader.h"

#include <pthread.h>
#include <sched.h>

#include <algorithm>
#include <numeric>

#include "core/error.h"

namespace dd::data {

namespace {

uint64_t splitmix64(uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

// The training step keeps every core busy with OpenMP threads that split each op evenly, so a
// loader thread that takes one of those cores makes the whole team wait for the thread it
// displaced. At the idle priority it runs where a core would otherwise idle (serial stretches of
// the step, OpenMP threads asleep between ops), and on a whole core once the trainer blocks
// waiting for its batch. Measured: training steps 4.5 % shorter (docs/BENCHMARKS.md, section 3).
// Best effort: where the policy is refused the worker keeps the normal one.
void lower_priority(std::thread& t) {
  sched_param param{};
  param.sched_priority = 0;
  pthread_setschedparam(t.native_handle(), SCHED_IDLE, &param);
}

}  // namespace

uint64_t DataLoader::sample_seed(uint64_t seed, int64_t epoch, int64_t index) {
  return splitmix64(splitmix64(splitmix64(seed) ^ uint64_t(epoch)) ^ uint64_t(index));
}

DataLoader::DataLoader(std::shared_ptr<const Dataset> dataset, const LoaderOptions& options)
    : dataset_(std::move(dataset)), options_(options) {
  DD_CHECK(dataset_ != nullptr, "DataLoader: needs a data set");
  DD_CHECK(options_.batch_size >= 1, "DataLoader: batch_size must be >= 1, got ",
           options_.batch_size);
  DD_CHECK(options_.workers >= 0 && options_.prefetch >= 1,
           "DataLoader: needs workers >= 0 and prefetch >= 1, got ", options_.workers, " and ",
           options_.prefetch);
  const int64_t n = dataset_->size(), B = options_.batch_size;
  num_batches_ = options_.drop_last ? n / B : (n + B - 1) / B;
  DD_CHECK(num_batches_ > 0, "DataLoader: ", dataset_->name(), " has ", n,
           " samples, fewer than one batch of ", B, " (drop_last)");
  start_epoch(0);
  for (int w = 0; w < options_.workers; ++w) {
    workers_.emplace_back([this] { worker_loop(); });
    lower_priority(workers_.back());
  }
}

DataLoader::~DataLoader() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  work_cv_.notify_all();
  for (std::thread& t : workers_) t.join();
}

std::vector<int64_t> DataLoader::epoch_order(int64_t epoch) const {
  std::vector<int64_t> order(size_t(dataset_->size()));
  std::iota(order.begin(), order.end(), int64_t(0));
  if (options_.shuffle) {
    // Fisher-Yates from the raw generator output (portable across standard libraries).
    Generator rng(sample_seed(options_.seed, epoch, -1));
    for (size_t i = order.size(); i > 1; --i) {
      const size_t j = size_t(uniform01(rng) * double(i));
      std::swap(order[i - 1], order[std::min(j, i - 1)]);
    }
  }
  return order;
}

void DataLoader::start_epoch(int64_t epoch) {
  std::vector<int64_t> order = epoch_order(epoch);
  {
    std::lock_guard<std::mutex> lock(mutex_);
    ++generation_;
    epoch_ = epoch;
    order_ = std::move(order);
    next_to_build_ = next_to_return_ = 0;
    ready_.clear();
  }
  work_cv_.notify_all();
}

std::vector<int64_t> DataLoader::batch_indices(const std::vector<int64_t>& order, int64_t k) const {
  const int64_t B = options_.batch_size, n = int64_t(order.size());
  return std::vector<int64_t>(order.begin() + k * B, order.begin() + std::min(n, (k + 1) * B));
}

Batch DataLoader::build_indices(const std::vector<int64_t>& indices, int64_t epoch) const {
  std::vector<Sample> samples;
  for (int64_t i : indices) {
    Generator rng(sample_seed(options_.seed, epoch, i));
    samples.push_back(dataset_->get(i, rng));
  }
  return collate(samples);
}

Batch DataLoader::build(int64_t epoch, int64_t k) const {
  DD_CHECK(k >= 0 && k < num_batches_, "DataLoader::build: batch ", k, " out of range [0, ",
           num_batches_, ")");
  return build_indices(batch_indices(epoch_order(epoch), k), epoch);
}

void DataLoader::worker_loop() {
  std::unique_lock<std::mutex> lock(mutex_);
  for (;;) {
    work_cv_.wait(lock, [&] {
      return stop_ || (next_to_build_ < num_batches_ &&
                       next_to_build_ < next_to_return_ + options_.prefetch);
    });
    if (stop_) return;
    const int64_t k = next_to_build_++, generation = generation_, epoch = epoch_;
    // Copied while the lock is held: start_epoch may replace order_ once it is released.
    const std::vector<int64_t> indices = batch_indices(order_, k);
    lock.unlock();
    Slot slot;
    try {
      slot.batch = build_indices(indices, epoch);
    } catch (...) {
      slot.error = std::current_exception();
    }
    lock.lock();
    if (generation != generation_) continue;  // built for an epoch that was restarted
    ready_[k] = std::move(slot);
    ready_cv_.notify_all();
  }
}

bool DataLoader::next(Batch& batch) {
  std::unique_lock<std::mutex> lock(mutex_);
  if (next_to_return_ >= num_batches_) return false;
  const int64_t k = next_to_return_;
  if (workers_.empty()) {
    ++next_to_return_;
    const std::vector<int64_t> indices = batch_indices(order_, k);
    const int64_t epoch = epoch_;
    lock.unlock();
    batch = build_indices(indices, epoch);
    return true;
  }
  ready_cv_.wait(lock, [&] { return ready_.count(k) > 0; });
  Slot slot = std::move(ready_[k]);
  ready_.erase(k);
  next_to_return_ = k + 1;
  // After a broken batch the epoch cannot go on: nothing more is built, next() returns false.
  if (slot.error) next_to_return_ = next_to_build_ = num_batches_;
  lock.unlock();
  work_cv_.notify_all();
  if (slot.error) std::rethrow_exception(slot.error);
  batch = std::move(slot.batch);
  return true;
}

}  // namespace dd::data
