// What every benchmark program shares: seeded input vectors, the registration every benchmark
// uses (real time, milliseconds, a minimum time per benchmark) and the main loop.
#pragma once

#include <benchmark/benchmark.h>

#include <random>
#include <string>
#include <vector>

#include "core/kernels/simd.h"

namespace dd::bench {

using Vec = std::vector<float>;

// n values uniform in [lo, hi).
inline Vec uniform(size_t n, std::mt19937_64& rng, float lo = -1.f, float hi = 1.f) {
  std::uniform_real_distribution<float> u(lo, hi);
  Vec v(n);
  for (float& f : v) f = u(rng);
  return v;
}

// n values from a normal distribution.
inline Vec normal(size_t n, std::mt19937_64& rng, float mean, float std) {
  std::normal_distribution<float> d(mean, std);
  Vec v(n);
  for (float& f : v) f = d(rng);
  return v;
}

// Registers `fn` under `name` ("<family>/<fwd|fwdbwd>/<shape>", the names compare_torch.py parses),
// timed in real time (both cores count), reported in milliseconds.
template <typename Fn>
benchmark::internal::Benchmark* add(const std::string& name, Fn fn, double min_time = 0.3) {
  return benchmark::RegisterBenchmark(name.c_str(), fn)
      ->UseRealTime()
      ->MinTime(min_time)
      ->Unit(benchmark::kMillisecond);
}

// Google Benchmark's main, after the benchmarks are registered.
// The context names the kernels' instruction set (dd_kernels), which compare_torch.py reports.
inline int run(int argc, char** argv) {
  benchmark::AddCustomContext("dd_kernels", dd::simd::instruction_set());
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}

}  // namespace dd::bench
