// The machine's arithmetic peak, to read the GFLOP/s of the other benchmarks against:
//   peak/fma_fp32/T<threads>   AVX-512 float32 FMAs (what conv2d's float32 micro-kernel issues)
//   peak/dpbf16/T<threads>     AVX512-BF16 VDPBF16PS (the bf16 micro-kernel's instruction),
//                              which multiplies and adds pairs: 64 flops per instruction
// Each thread runs 24 independent accumulators in registers, as the 6 x 4 micro-kernels do, so
// nothing but the arithmetic ports is measured. No PyTorch counterpart (compare_torch.py skips
// these).
#include <immintrin.h>
#include <omp.h>

#include <string>

#include "bench/bench_util.h"

namespace {

constexpr int kAcc = 24;
constexpr int64_t kSteps = 2000000;  // per thread and benchmark iteration

// A value that depends on every accumulator, so that none is optimised away. (Stored and added
// in scalars: GCC 12 warns falsely inside _mm512_reduce_add_ps.)
float lane_sum(const __m512 (&acc)[kAcc]) {
  __m512 total = acc[0];
  for (int i = 1; i < kAcc; ++i) total = _mm512_add_ps(total, acc[i]);
  alignas(64) float lane[16];
  _mm512_store_ps(lane, total);
  float s = 0;
  for (float v : lane) s += v;
  return s;
}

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

#ifdef __AVX512BF16__
float dpbf16_loop() {
  __m512 acc[kAcc];
  for (int i = 0; i < kAcc; ++i) acc[i] = _mm512_setzero_ps();
  __m512i b = _mm512_set1_epi32(0x3f803f80);  // the bfloat16 pair (1, 1)
  for (int64_t r = 0; r < kSteps; ++r) {
    const __m512i a = _mm512_set1_epi32(0x3f80 + int(r & 1));
#pragma GCC unroll 24
    for (int i = 0; i < kAcc; ++i)
      acc[i] =
          _mm512_dpbf16_ps(acc[i], reinterpret_cast<__m512bh>(a), reinterpret_cast<__m512bh>(b));
    asm("" : "+v"(b));
  }
  return lane_sum(acc);
}
#endif

template <typename Loop>
void run(benchmark::State& state, int threads, Loop loop, double flops_per_instruction) {
  for (auto _ : state) {
    float sink = 0;
#pragma omp parallel num_threads(threads) reduction(+ : sink)
    sink += loop();
    benchmark::DoNotOptimize(sink);
  }
  const double flops = flops_per_instruction * kAcc * double(kSteps) * threads *
                       static_cast<double>(state.iterations());
  state.counters["GFLOPs"] = benchmark::Counter(flops * 1e-9, benchmark::Counter::kIsRate);
}

void register_all() {
  const int all = omp_get_max_threads();
  for (int threads : {1, all}) {
    const std::string t = "/T" + std::to_string(threads);
    dd::bench::add("peak/fma_fp32" + t, [threads](benchmark::State& st) {
      run(st, threads, fma_loop, 32);  // 16 lanes x (multiply + add)
    });
#ifdef __AVX512BF16__
    dd::bench::add("peak/dpbf16" + t, [threads](benchmark::State& st) {
      run(st, threads, dpbf16_loop, 64);  // 16 lanes x 2 pairs x (multiply + add)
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
