// The machine's arithmetic peak, to read the GFLOP/s of the other benchmarks against:
//   peak/fma_fp32/T<threads>   float32 FMAs of the widest vectors the build has (what conv2d's
//                              float32 micro-kernel issues): AVX-512, else AVX2
//   peak/dpbf16/T<threads>     AVX512-BF16 VDPBF16PS (the bf16 micro-kernel's instruction),
//                              which multiplies and adds pairs: 64 flops per instruction
// Each thread runs independent accumulators in registers, as the micro-kernels do (24 of 16
// floats, or 12 of 8 without AVX-512), so nothing but the arithmetic ports is measured. No
// PyTorch counterpart (compare_torch.py skips these).
#include <immintrin.h>
#include <omp.h>

#include <cstring>
#include <string>

#include "bench/bench_util.h"

namespace {

constexpr int64_t kSteps = 2000000;  // per thread and benchmark iteration

// A value that depends on every accumulator, so that none is optimised away. (Stored and added
// in scalars: GCC 12 warns falsely inside _mm512_reduce_add_ps.)
template <class V, int N>
float lane_sum(const V (&acc)[N]) {
  V total = acc[0];
  for (int i = 1; i < N; ++i) total += acc[i];
  float lane[sizeof(V) / sizeof(float)];
  std::memcpy(lane, &total, sizeof lane);
  float s = 0;
  for (float v : lane) s += v;
  return s;
}

#if defined(__AVX512F__)
constexpr int kAcc = 24;
constexpr double kFmaFlops = 32;  // 16 lanes x (multiply + add)
float fma_loop() {
  __m512 acc[kAcc];
  for (int i = 0; i < kAcc; ++i) acc[i] = _mm512_setzero_ps();
  __m512 b = _mm512_set1_ps(1e-9f);
  for (int64_t r = 0; r < kSteps; ++r) {
    const __m512 a = _mm512_set1_ps(1.f + float(r & 1));
#pragma GCC unroll 24
    for (int i = 0; i < kAcc; ++i) acc[i] = _mm512_fmadd_ps(a, b, acc[i]);
    asm("" : "+v"(b));  // b stays in a register and is not folded into a constant
  }
  return lane_sum(acc);
}
#elif defined(__FMA__)
constexpr int kAcc = 12;
constexpr double kFmaFlops = 16;  // 8 lanes x (multiply + add)
float fma_loop() {
  __m256 acc[kAcc];
  for (int i = 0; i < kAcc; ++i) acc[i] = _mm256_setzero_ps();
  __m256 b = _mm256_set1_ps(1e-9f);
  for (int64_t r = 0; r < kSteps; ++r) {
    const __m256 a = _mm256_set1_ps(1.f + float(r & 1));
#pragma GCC unroll 12
    for (int i = 0; i < kAcc; ++i) acc[i] = _mm256_fmadd_ps(a, b, acc[i]);
    asm("" : "+x"(b));
  }
  return lane_sum(acc);
}
#endif

#ifdef __AVX512BF16__
constexpr int kPairAcc = 24;
float dpbf16_loop() {
  __m512 acc[kPairAcc];
  for (int i = 0; i < kPairAcc; ++i) acc[i] = _mm512_setzero_ps();
  __m512i b = _mm512_set1_epi32(0x3f803f80);  // the bfloat16 pair (1, 1)
  for (int64_t r = 0; r < kSteps; ++r) {
    const __m512i a = _mm512_set1_epi32(0x3f80 + int(r & 1));
#pragma GCC unroll 24
    for (int i = 0; i < kPairAcc; ++i)
      acc[i] =
          _mm512_dpbf16_ps(acc[i], reinterpret_cast<__m512bh>(a), reinterpret_cast<__m512bh>(b));
    asm("" : "+v"(b));
  }
  return lane_sum(acc);
}
#endif

template <typename Loop>
void run(benchmark::State& state, int threads, Loop loop, double flops_per_step) {
  for (auto _ : state) {
    float sink = 0;
#pragma omp parallel num_threads(threads) reduction(+ : sink)
    sink += loop();
    benchmark::DoNotOptimize(sink);
  }
  const double flops =
      flops_per_step * double(kSteps) * threads * static_cast<double>(state.iterations());
  state.counters["GFLOPs"] = benchmark::Counter(flops * 1e-9, benchmark::Counter::kIsRate);
}

void register_all() {
  const int all = omp_get_max_threads();
  for (int threads : {1, all}) {
    const std::string t = "/T" + std::to_string(threads);
#if defined(__AVX512F__) || defined(__FMA__)
    dd::bench::add("peak/fma_fp32" + t, [threads](benchmark::State& st) {
      run(st, threads, fma_loop, kFmaFlops * kAcc);
    });
#endif
#ifdef __AVX512BF16__
    dd::bench::add("peak/dpbf16" + t, [threads](benchmark::State& st) {
      run(st, threads, dpbf16_loop, 64 * kPairAcc);  // 16 lanes x 2 pairs x (multiply + add)
    });
#endif
    if (all == 1) break;
  }
}

}  // namespace

int main(int argc, char** argv) {
  register_all();
  return dd::bench::run(argc, argv);
}
