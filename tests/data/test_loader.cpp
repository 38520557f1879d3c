// Batching and the background prefetch workers: shapes, order, determinism whatever the worker
// count, epochs, errors from workers; and (hidden, [.bench]) the loading speed.
#include <sched.h>
#include <catch2/catch.hpp>

#include <chrono>
#include <cstdio>
#include <ctime>
#include <set>

#include "data_test_util.h"
#include "dynamicdepth/data/kitti.h"
#include "dynamicdepth/data/loader.h"
#include "dynamicdepth/data/synthetic.h"
#include "dynamicdepth/synth/synth.h"
#include "synthetic_layout.h"

using namespace dd::data;
using dd_test::TempDir;
namespace fs = std::filesystem;

namespace {

std::shared_ptr<const Dataset> layout_dataset(const TempDir& dir, bool augment = true) {
  SyntheticOptions o;
  o.root = dir.str();
  o.split = "all";
  o.width = 32;
  o.height = 16;
  o.load_depth = true;
  o.load_poses = true;
  if (augment) o.augment = AugmentOptions::training();
  return std::make_shared<SyntheticDataset>(o);
}

std::vector<Batch> epoch_batches(DataLoader& loader, int64_t epoch) {
  loader.start_epoch(epoch);
  std::vector<Batch> out;
  for (Batch b; loader.next(b);) out.push_back(b);
  return out;
}

// LoaderOptions without C++20 designated initialisers.
LoaderOptions opts(int64_t batch, bool shuffle, bool drop_last, int workers, int prefetch,
                   uint64_t seed) {
  LoaderOptions o;
  o.batch_size = batch;
  o.shuffle = shuffle;
  o.drop_last = drop_last;
  o.workers = workers;
  o.prefetch = prefetch;
  o.seed = seed;
  return o;
}

bool same(const dd::Tensor& a, const dd::Tensor& b) {
  return a.shape() == b.shape() && a.to_vector() == b.to_vector();
}

}  // namespace

TEST_CASE("loader: batch shapes and per-sample flags", "[loader]") {
  TempDir tmp;
  dd_test::write_synthetic(tmp.path(), 2, 6, 32, 16);  // 2 x 4 = 8 samples
  DataLoader loader(layout_dataset(tmp), opts(3, true, true, 2, 2, 1));
  CHECK(loader.batches_per_epoch() == 2);  // 8 / 3, the incomplete one dropped
  Batch b;
  REQUIRE(loader.next(b));
  CHECK(b.size == 3);
  CHECK(b.frames.shape() == dd::Shape{3, 3, 3, 16, 32});
  CHECK(b.frames_aug.shape() == dd::Shape{3, 3, 3, 16, 32});
  CHECK(b.masks.shape() == dd::Shape{3, 3, 1, 16, 32});
  CHECK(b.true_V.shape() == dd::Shape{3, 3, 1, 16, 32});
  CHECK(b.gt_poses.shape() == dd::Shape{3, 3, 4, 4});
  for (int s = 0; s < kNumScales; ++s) {
    CHECK(b.K[size_t(s)].shape() == dd::Shape{3, 4, 4});
    CHECK(b.inv_K[size_t(s)].shape() == dd::Shape{3, 4, 4});
  }
  CHECK(b.flipped.shape() == dd::Shape{3});
  CHECK(b.has_depth.to_vector() == std::vector<float>{1, 1, 1});
  CHECK(b.depth_gt.size() == 3);
  CHECK(b.target == 1);
  // Slot b of the batch is sample b: its flip shows in its own K.
  for (int64_t i = 0; i < 3; ++i) {
    const float cx = b.K[0].at({i, 0, 2});
    CHECK(cx == Approx(b.flipped.at({i}) == 1.f ? 15.f : 16.f));
    CHECK(b.intrinsics[size_t(i)].cx * 32 == Approx(cx));
  }
  REQUIRE(loader.next(b));
  CHECK_FALSE(loader.next(b));
  CHECK_FALSE(loader.next(b));  // stays over until the next epoch
}

TEST_CASE("loader: the same batches with 0, 1 or 2 workers, and epochs are permutations",
          "[loader]") {
  TempDir tmp;
  dd_test::write_synthetic(tmp.path(), 2, 7, 32, 16);  // 10 samples
  const auto ds = layout_dataset(tmp);
  std::vector<std::vector<Batch>> runs;
  for (int workers : {0, 1, 2}) {
    DataLoader loader(ds, opts(4, true, false, workers, 3, 42));
    CHECK(loader.batches_per_epoch() == 3);  // 4 + 4 + 2
    runs.push_back(epoch_batches(loader, 0));
    auto e1 = epoch_batches(loader, 1);
    runs.back().insert(runs.back().end(), e1.begin(), e1.end());
  }
  for (size_t r = 1; r < runs.size(); ++r) {
    REQUIRE(runs[r].size() == runs[0].size());
    for (size_t k = 0; k < runs[0].size(); ++k) {
      CHECK(runs[r][k].index == runs[0][k].index);
      CHECK(same(runs[r][k].frames_aug, runs[0][k].frames_aug));
      CHECK(same(runs[r][k].flipped, runs[0][k].flipped));
      CHECK(same(runs[r][k].static_camera, runs[0][k].static_camera));
    }
  }
  // Each epoch visits every sample once, in a different order.
  std::vector<int64_t> e0, e1;
  for (size_t k = 0; k < 3; ++k)
    e0.insert(e0.end(), runs[0][k].index.begin(), runs[0][k].index.end());
  for (size_t k = 3; k < 6; ++k)
    e1.insert(e1.end(), runs[0][k].index.begin(), runs[0][k].index.end());
  CHECK(std::set<int64_t>(e0.begin(), e0.end()).size() == 10);
  CHECK(std::set<int64_t>(e1.begin(), e1.end()).size() == 10);
  CHECK(e0 != e1);
  CHECK(runs[0].back().size == 2);
  // build(epoch, k) is what the workers produce.
  DataLoader loader(ds, opts(4, true, false, 0, 4, 42));
  CHECK(same(loader.build(1, 2).frames_aug, runs[0][5].frames_aug));
  // A restart mid-epoch drops what was prefetched and starts over.
  DataLoader l2(ds, opts(4, true, false, 2, 3, 42));
  Batch b;
  REQUIRE(l2.next(b));
  l2.start_epoch(0);
  REQUIRE(l2.next(b));
  CHECK(b.index == runs[0][0].index);
  // No shuffle: the data set's order.
  DataLoader l3(ds, opts(4, false, true, 1, 4, 42));
  REQUIRE(l3.next(b));
  CHECK(b.index == std::vector<int64_t>{0, 1, 2, 3});
}

TEST_CASE("loader: an error in a worker reaches next() with the file named", "[loader][errors]") {
  TempDir tmp;
  dd_test::write_synthetic(tmp.path(), 1, 6, 32, 16);  // 4 samples, frames 1..4
  const auto ds = layout_dataset(tmp, false);
  // The file breaks after the data set was opened (the scan cannot see the future).
  const std::string broken = (tmp.path() / "seq_000/rgb/000005.png").string();
  dd_test::write_text(broken, "gone bad");
  DataLoader loader(ds, opts(1, false, true, 2, 2, 0));
  Batch b;
  for (int k = 0; k < 3; ++k) REQUIRE(loader.next(b));  // targets 1..3 do not use frame 5
  CHECK_THROWS_WITH(loader.next(b), "synthetic: image " + broken + ": cannot decode");
  CHECK_FALSE(loader.next(b));
  CHECK_THROWS_WITH(DataLoader(ds, opts(5, true, true, 2, 4, 0)),
                    "DataLoader: synthetic has 4 samples, fewer than one batch of 5 (drop_last)");
}

// The workers run at the idle scheduling priority so that they do not take a core from the
// training step's OpenMP team (loader.h); the calling thread keeps its own policy.
TEST_CASE("loader: worker threads run at the idle scheduling priority", "[loader]") {
  TempDir tmp;
  dd_test::write_synthetic(tmp.path(), 1, 6, 32, 16);
  const auto ds = layout_dataset(tmp, false);
  // The threads of this process by policy, from /proc/self/task.
  auto count_policy = [](int policy) {
    int n = 0;
    for (const auto& task : fs::directory_iterator("/proc/self/task")) {
      const pid_t tid = pid_t(std::stol(task.path().filename().string()));
      if (sched_getscheduler(tid) == policy) ++n;
    }
    return n;
  };
  REQUIRE(count_policy(SCHED_IDLE) == 0);
  for (int workers : {1, 2}) {
    DataLoader loader(ds, opts(1, false, true, workers, 1, 0));
    CHECK(count_policy(SCHED_IDLE) == workers);  // set by the constructor, before any work
    Batch b;
    REQUIRE(loader.next(b));
    CHECK(sched_getscheduler(0) == SCHED_OTHER);
  }
  CHECK(count_policy(SCHED_IDLE) == 0);  // the workers are gone with their loader
}

// Loading speed at 416x128, batch 4, training augmentation (a [slow] test: tools/run.sh test-slow,
// or test_data "[bench]").
TEST_CASE("loader: samples per second", "[.][slow][bench]") {
  auto measure = [](const std::shared_ptr<const Dataset>& ds, int workers, int batches) {
    DataLoader loader(ds, opts(4, true, true, workers, 4, 1));
    Batch b;
    int64_t n = 0;
    REQUIRE(loader.next(b));  // warm-up (and the workers' head start) outside the clock
    const auto t0 = std::chrono::steady_clock::now();
    const std::clock_t c0 = std::clock();
    for (int e = 0; n < batches; ++e) {
      if (e > 0) loader.start_epoch(e);
      while (n < batches && loader.next(b)) ++n;
    }
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const double cpu = double(std::clock() - c0) / CLOCKS_PER_SEC;
    std::printf("  %-9s workers %d: %6.1f samples/s, %5.1f ms of CPU per sample\n",
                ds->name().c_str(), workers, double(n * 4) / s, 1e3 * cpu / double(n * 4));
    return double(n * 4) / s;
  };
  // KITTI: the fixture's one sample (3 full 1242x375 PNG frames) listed 64 times.
  TempDir tmp;
  std::string lines;
  for (int i = 0; i < 64; ++i) lines += "2011_09_26/2011_09_26_drive_0023_sync 1 l\n";
  dd_test::write_text(tmp.path() / "split.txt", lines);
  KittiOptions ko;
  ko.root = std::string(DD_TEST_DATA_DIR) + "/kitti_raw";
  ko.split_file = (tmp.path() / "split.txt").string();
  ko.augment = AugmentOptions::training();
  const auto kitti = std::make_shared<KittiRawDataset>(ko);
  // Synthetic at its native 416x128 (2 sequences x 34 frames rendered here).
  dd::synth::SynthOptions so;
  so.out_dir = (tmp.path() / "synth").string();
  so.sequences = 2;
  so.frames = 34;
  dd::synth::render_dataset(so);
  SyntheticOptions sy;
  sy.root = so.out_dir;
  sy.split = "all";
  sy.load_depth = true;
  sy.augment = AugmentOptions::training();
  const auto t0 = std::chrono::steady_clock::now();
  const auto synth = std::make_shared<SyntheticDataset>(sy);
  const double open_ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  std::printf("synthetic open (scan of %lld samples' files): %.1f ms\n",
              static_cast<long long>(synth->size()), open_ms);
  // KITTI frames are decoded at 1242x375 and resized to 416x128; synthetic ones are 416x128 and
  // come with their semantic, depth and V/O PNGs. CPU time per sample is the figure that does not
  // depend on how busy the machine is.
  for (int workers : {0, 1, 2}) {
    measure(kitti, workers, 12);
    measure(synth, workers, 24);
  }
}
