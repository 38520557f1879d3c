// Sixteen floats at a time on any CPU: the vector operations the convolution kernels are written
// in (conv.cpp, conv_im2col.cpp, conv_few_outputs.cpp, panel_runner.h).
//
// Where the build has AVX-512 (-march=native on this project's machines) every function is one
// intrinsic and the kernels compile to exactly the instructions they had when they were written
// in intrinsics. With AVX2 f32x16 is a pair of 8-float registers and each function two AVX2
// intrinsics (masked lanes take AVX2's masked moves). Elsewhere (SSE, NEON) it is a GCC vector
// extension of 64 bytes, which the compiler splits into the registers the target has, and masked
// lanes go one by one (a full mask takes the plain load or store). Masked loads read only the
// lanes of their mask, on every path: the kernels rely on it at the ends of rows.
//
//   f32x16 v = simd::load_masked(simd::lanes(n), p);   // p[0 .. n), zeros after
//   simd::store_masked(q, simd::lanes(n), simd::fmadd(a, v, c));
#pragma once

#include <algorithm>
#include <cstdint>
#include <cstring>

#if defined(__AVX512F__) || defined(__AVX2__) || defined(__FMA__)
#include <immintrin.h>
#endif
#if defined(__AVX512F__)
#define DD_SIMD_AVX512 1
#else
#define DD_SIMD_AVX512 0
#endif

// Without AVX-512 a 16-float vector passed or returned by value through a call is a trip through
// memory, so there these functions, and the kernels' helpers that take or return vectors
// (DD_SIMD_HELPER), are forced inline. With AVX-512 the compiler decides, as it did before this
// header existed.
#if DD_SIMD_AVX512
#define DD_SIMD_INLINE inline
#define DD_SIMD_HELPER
#else
#define DD_SIMD_INLINE inline __attribute__((always_inline))
#define DD_SIMD_HELPER inline __attribute__((always_inline))
#endif

namespace dd::simd {

#if DD_SIMD_AVX512
using f32x16 = __m512;
using mask16 = __mmask16;
#elif defined(__AVX2__)
// Two AVX2 registers. (A GCC vector of 64 bytes is not kept in registers here: wherever it meets
// an intrinsic it goes through the stack, 16 bytes at a time, which made im2col 2.4x slower
// than with AVX-512 for the same bytes; measured, docs/BENCHMARKS.md section 8.)
struct f32x16 {
  __m256 lo, hi;
};
using mask16 = uint16_t;
#else
typedef float f32x16 __attribute__((vector_size(64)));
using mask16 = uint16_t;
#endif

constexpr mask16 kAll = 0xFFFF;

// The vectors the kernels of this build use: "AVX-512", "AVX2 + FMA" or "generic vectors" (what
// the compiler makes of GCC's vector extensions for the target, e.g. SSE2). Said by ddepth
// --version, the profile and the benchmarks, so that a figure names the path it measured.
const char* instruction_set();
// Whether this build's kernels take the AVX-512 path, for choices that follow the step's speed
// (the demo's default training length, tools/cmd_demo.cpp).
constexpr bool has_avx512() {
  return DD_SIMD_AVX512 != 0;
}

// The first n lanes (n clamped to [0, 16]).
DD_SIMD_INLINE mask16 lanes(int64_t n) {
  const unsigned k = static_cast<unsigned>(std::clamp<int64_t>(n, 0, 16));
#if DD_SIMD_AVX512
  return static_cast<mask16>(_bzhi_u32(0xFFFF, k));
#else
  return static_cast<mask16>((1u << k) - 1u);
#endif
}

// Bit i of the low 8 bits of m moved to bit 2i (the lanes of 8 values spread onto even lanes).
DD_SIMD_INLINE mask16 spread_to_even(unsigned m) {
#if DD_SIMD_AVX512
  return static_cast<mask16>(_pdep_u32(m, 0x5555));
#else
  // Shifts and masks rather than BMI2's PDEP, which some AVX2 CPUs (AMD before Zen 3) microcode.
  unsigned r = m & 0xFFu;
  r = (r | (r << 4)) & 0x0F0Fu;
  r = (r | (r << 2)) & 0x3333u;
  r = (r | (r << 1)) & 0x5555u;
  return static_cast<mask16>(r);
#endif
}

#if DD_SIMD_AVX512

DD_SIMD_INLINE f32x16 zero() {
  return _mm512_setzero_ps();
}
DD_SIMD_INLINE f32x16 set1(float x) {
  return _mm512_set1_ps(x);
}
DD_SIMD_INLINE f32x16 load(const float* p) {
  return _mm512_loadu_ps(p);
}
DD_SIMD_INLINE void store(float* p, f32x16 v) {
  _mm512_storeu_ps(p, v);
}
DD_SIMD_INLINE f32x16 load_masked(mask16 m, const float* p) {
  return _mm512_maskz_loadu_ps(m, p);
}
DD_SIMD_INLINE void store_masked(float* p, mask16 m, f32x16 v) {
  _mm512_mask_storeu_ps(p, m, v);
}
DD_SIMD_INLINE f32x16 add(f32x16 a, f32x16 b) {
  return _mm512_add_ps(a, b);
}
DD_SIMD_INLINE f32x16 fmadd(f32x16 a, f32x16 b, f32x16 c) {
  return _mm512_fmadd_ps(a, b, c);
}
// The lanes of m from b, the others from a.
DD_SIMD_INLINE f32x16 select(f32x16 a, mask16 m, f32x16 b) {
  return _mm512_mask_mov_ps(a, m, b);
}
// Lanes 0, 2, ..., 30 of the 32 lanes of (lo, hi): a stride-2 row deinterleaved.
DD_SIMD_INLINE f32x16 even_lanes(f32x16 lo, f32x16 hi) {
  const __m512i even = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
  return _mm512_permutex2var_ps(lo, even, hi);
}
// Each of lanes 0-7 (low) or 8-15 (high) twice: x0 x0 x1 x1 ... (the adjoint of even_lanes).
// (The maskz forms only avoid GCC 12's false "uninitialised" warning.)
DD_SIMD_INLINE f32x16 twice_low(f32x16 v) {
  const __m512i i = _mm512_setr_epi32(0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6, 6, 7, 7);
  return _mm512_maskz_permutexvar_ps(kAll, i, v);
}
DD_SIMD_INLINE f32x16 twice_high(f32x16 v) {
  const __m512i i = _mm512_setr_epi32(8, 8, 9, 9, 10, 10, 11, 11, 12, 12, 13, 13, 14, 14, 15, 15);
  return _mm512_maskz_permutexvar_ps(kAll, i, v);
}

#elif defined(__AVX2__)

// AVX2 selects lanes by a vector of all-ones or zero words, and its masked moves (VMASKMOVPS)
// read and write only the selected lanes, as AVX-512's do.
DD_SIMD_INLINE __m256i lane_words(unsigned m8) {
  const __m256i bit = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
  return _mm256_cmpeq_epi32(_mm256_and_si256(_mm256_set1_epi32(static_cast<int>(m8)), bit), bit);
}
DD_SIMD_INLINE f32x16 zero() {
  return {_mm256_setzero_ps(), _mm256_setzero_ps()};
}
DD_SIMD_INLINE f32x16 set1(float x) {
  const __m256 v = _mm256_set1_ps(x);
  return {v, v};
}
DD_SIMD_INLINE f32x16 load(const float* p) {
  return {_mm256_loadu_ps(p), _mm256_loadu_ps(p + 8)};
}
DD_SIMD_INLINE void store(float* p, f32x16 v) {
  _mm256_storeu_ps(p, v.lo);
  _mm256_storeu_ps(p + 8, v.hi);
}
DD_SIMD_INLINE f32x16 load_masked(mask16 m, const float* p) {
  if (m == kAll) return load(p);
  return {_mm256_maskload_ps(p, lane_words(m & 0xFFu)),
          _mm256_maskload_ps(p + 8, lane_words(m >> 8))};
}
DD_SIMD_INLINE void store_masked(float* p, mask16 m, f32x16 v) {
  if (m == kAll) return store(p, v);
  _mm256_maskstore_ps(p, lane_words(m & 0xFFu), v.lo);
  _mm256_maskstore_ps(p + 8, lane_words(m >> 8), v.hi);
}
DD_SIMD_INLINE f32x16 select(f32x16 a, mask16 m, f32x16 b) {
  return {_mm256_blendv_ps(a.lo, b.lo, _mm256_castsi256_ps(lane_words(m & 0xFFu))),
          _mm256_blendv_ps(a.hi, b.hi, _mm256_castsi256_ps(lane_words(m >> 8)))};
}
DD_SIMD_INLINE f32x16 add(f32x16 a, f32x16 b) {
  return {_mm256_add_ps(a.lo, b.lo), _mm256_add_ps(a.hi, b.hi)};
}
DD_SIMD_INLINE f32x16 fmadd(f32x16 a, f32x16 b, f32x16 c) {
#if defined(__FMA__)
  return {_mm256_fmadd_ps(a.lo, b.lo, c.lo), _mm256_fmadd_ps(a.hi, b.hi, c.hi)};
#else
  return {_mm256_add_ps(_mm256_mul_ps(a.lo, b.lo), c.lo),
          _mm256_add_ps(_mm256_mul_ps(a.hi, b.hi), c.hi)};
#endif
}
// The even lanes of the 16 floats (a, b): a0 a2 a4 a6 b0 b2 b4 b6.
DD_SIMD_INLINE __m256 even8(__m256 a, __m256 b) {
  const __m256 s = _mm256_shuffle_ps(a, b, _MM_SHUFFLE(2, 0, 2, 0));  // a0 a2 b0 b2 | a4 a6 b4 b6
  return _mm256_castpd_ps(_mm256_permute4x64_pd(_mm256_castps_pd(s), _MM_SHUFFLE(3, 1, 2, 0)));
}
// The odd lanes: a1 a3 a5 a7 b1 b3 b5 b7.
DD_SIMD_INLINE __m256 odd8(__m256 a, __m256 b) {
  const __m256 s = _mm256_shuffle_ps(a, b, _MM_SHUFFLE(3, 1, 3, 1));  // a1 a3 b1 b3 | a5 a7 b5 b7
  return _mm256_castpd_ps(_mm256_permute4x64_pd(_mm256_castps_pd(s), _MM_SHUFFLE(3, 1, 2, 0)));
}
DD_SIMD_INLINE f32x16 even_lanes(f32x16 lo, f32x16 hi) {
  return {even8(lo.lo, lo.hi), even8(hi.lo, hi.hi)};
}
DD_SIMD_INLINE f32x16 twice_low(f32x16 v) {
  return {_mm256_permutevar8x32_ps(v.lo, _mm256_setr_epi32(0, 0, 1, 1, 2, 2, 3, 3)),
          _mm256_permutevar8x32_ps(v.lo, _mm256_setr_epi32(4, 4, 5, 5, 6, 6, 7, 7))};
}
DD_SIMD_INLINE f32x16 twice_high(f32x16 v) {
  return {_mm256_permutevar8x32_ps(v.hi, _mm256_setr_epi32(0, 0, 1, 1, 2, 2, 3, 3)),
          _mm256_permutevar8x32_ps(v.hi, _mm256_setr_epi32(4, 4, 5, 5, 6, 6, 7, 7))};
}

#else

typedef int32_t i32x16 __attribute__((vector_size(64)));

DD_SIMD_INLINE f32x16 zero() {
  return f32x16{};
}
// (Not f32x16{} + x: GCC cannot drop the addition of +0, which would turn -0 into +0.)
DD_SIMD_INLINE f32x16 set1(float x) {
  return f32x16{x, x, x, x, x, x, x, x, x, x, x, x, x, x, x, x};
}
DD_SIMD_INLINE f32x16 load(const float* p) {
  f32x16 v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
DD_SIMD_INLINE void store(float* p, f32x16 v) {
  std::memcpy(p, &v, sizeof v);
}
DD_SIMD_INLINE f32x16 load_masked(mask16 m, const float* p) {
  if (m == kAll) return load(p);
  f32x16 v{};
  for (int i = 0; i < 16; ++i)
    if ((m >> i) & 1) v[i] = p[i];
  return v;
}
DD_SIMD_INLINE void store_masked(float* p, mask16 m, f32x16 v) {
  if (m == kAll) return store(p, v);
  for (int i = 0; i < 16; ++i)
    if ((m >> i) & 1) p[i] = v[i];
}
DD_SIMD_INLINE f32x16 select(f32x16 a, mask16 m, f32x16 b) {
  for (int i = 0; i < 16; ++i)
    if ((m >> i) & 1) a[i] = b[i];
  return a;
}
DD_SIMD_INLINE f32x16 add(f32x16 a, f32x16 b) {
  return a + b;
}
DD_SIMD_INLINE f32x16 fmadd(f32x16 a, f32x16 b, f32x16 c) {
  return a * b + c;
}
DD_SIMD_INLINE f32x16 even_lanes(f32x16 lo, f32x16 hi) {
  return __builtin_shuffle(lo, hi,
                           i32x16{0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30});
}
DD_SIMD_INLINE f32x16 twice_low(f32x16 v) {
  return __builtin_shuffle(v, i32x16{0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6, 6, 7, 7});
}
DD_SIMD_INLINE f32x16 twice_high(f32x16 v) {
  return __builtin_shuffle(v, i32x16{8, 8, 9, 9, 10, 10, 11, 11, 12, 12, 13, 13, 14, 14, 15, 15});
}

#endif

#if !DD_SIMD_AVX512
// Eight floats, for the portable GEMM micro-kernel (conv.cpp): one AVX2 register.
typedef float f32x8 __attribute__((vector_size(32)));
DD_SIMD_INLINE f32x8 set1x8(float x) {
  return f32x8{x, x, x, x, x, x, x, x};
}
DD_SIMD_INLINE f32x8 fmadd8(f32x8 a, f32x8 b, f32x8 c) {
#if defined(__FMA__)
  return _mm256_fmadd_ps(a, b, c);
#else
  return a * b + c;
#endif
}

#endif

}  // namespace dd::simd
