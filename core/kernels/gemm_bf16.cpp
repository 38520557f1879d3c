// bfloat16 pair packing and the VDPBF16PS micro-kernel. See gemm_bf16.h for the layout.
#include "core/kernels/gemm_bf16.h"

#include <cmath>
#include <cstring>

#include "core/error.h"
#include "core/kernels/panel_runner.h"
#include "core/kernels/simd.h"

namespace dd {
namespace bf16 {

float round(float v) {
  if (std::isnan(v)) return v;
  uint32_t bits;
  std::memcpy(&bits, &v, sizeof bits);
  // The hardware conversion treats denormal inputs as zero (keeping the sign).
  if ((bits & 0x7F800000u) == 0) bits &= 0x80000000u;
  bits = (bits + 0x7FFFu + ((bits >> 16) & 1u)) & 0xFFFF0000u;
  std::memcpy(&v, &bits, sizeof v);
  return v;
}

#ifdef __AVX512BF16__

bool available() {
  return __builtin_cpu_supports("avx512bf16");
}

namespace {

int64_t ceil_div(int64_t a, int64_t b) {
  return (a + b - 1) / b;
}

}  // namespace

void pack_pairs_along_rows(const float* src, int64_t rows, int64_t R, int64_t lds, uint32_t* dst,
                           int64_t ldd) {
  for (int64_t i = 0; i < rows; ++i) {
    const float* s = src + i * lds;
    uint32_t* d = dst + i * ldd;
    for (int64_t r = 0; r < R; r += 32) {
      // Masked loads read zeros past R: an odd R's last pair gets its zero high half here.
      const __m512 lo = _mm512_maskz_loadu_ps(simd::lanes(R - r), s + r);
      const __m512 hi = _mm512_maskz_loadu_ps(simd::lanes(R - r - 16), s + r + 16);
      // In order: bfloat16 r .. r + 31 are already the pairs of r / 2 .. r / 2 + 15.
      const __m512i in_order = reinterpret_cast<__m512i>(_mm512_cvtne2ps_pbh(hi, lo));
      _mm512_mask_storeu_epi32(d + r / 2, simd::lanes(ceil_div(R - r, 2)), in_order);
    }
  }
}

void pack_pairs_across_rows(const float* src, int64_t R, int64_t cols, int64_t lds, uint32_t* dst,
                            int64_t ldd) {
  for (int64_t q = 0; 2 * q < R; ++q) {
    const float* even = src + 2 * q * lds;
    const float* odd = 2 * q + 1 < R ? even + lds : nullptr;
    uint32_t* d = dst + q * ldd;
    for (int64_t j = 0; j < cols; j += 16) {
      const __mmask16 m = simd::lanes(cols - j);
      const __m512 a = _mm512_maskz_loadu_ps(m, even + j);
      const __m512 b = odd ? _mm512_maskz_loadu_ps(m, odd + j) : _mm512_setzero_ps();
      _mm512_mask_storeu_epi32(d + j, m, pairs_of(a, b));
    }
  }
}

namespace {

// C [MR, 16*NV] (+)= A [MR, pairs] * B [pairs, 16*NV]: conv.cpp's micro-kernel with one
// VDPBF16PS (two multiply-adds a lane) where that one has an FMA.
template <int MR, int NV, bool AT>
__attribute__((noinline)) void micro_kernel(int64_t R2, const uint32_t* a, int64_t lda,
                                            const uint32_t* b, float* c, int64_t ldc,
                                            __mmask16 mask, bool accumulate, const float* bias) {
  __m512 acc[MR][NV];
#pragma GCC unroll 16
  for (int i = 0; i < MR; ++i)
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) acc[i][v] = _mm512_setzero_ps();
  for (int64_t q = 0; q < R2; ++q) {
    __m512i bv[NV];
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) {
      bv[v] = _mm512_loadu_si512(b + q * 64 + 16 * v);
      asm("" : "+v"(bv[v]));  // keep B in a register (see conv.cpp)
    }
#pragma GCC unroll 16
    for (int i = 0; i < MR; ++i) {
      const __m512i ai = _mm512_set1_epi32(static_cast<int>(AT ? a[q * lda + i] : a[i * lda + q]));
#pragma GCC unroll 4
      for (int v = 0; v < NV; ++v)
        acc[i][v] = _mm512_dpbf16_ps(acc[i][v], reinterpret_cast<__m512bh>(ai),
                                     reinterpret_cast<__m512bh>(bv[v]));
    }
  }
  panel_runner::store_block<MR, NV>(acc, c, ldc, mask, accumulate, bias);
}

// The micro-kernel as panel_runner.h calls it.
struct Bf16Kernel {
  template <int MR, int NV, bool AT>
  static void run(int64_t R2, const uint32_t* a, int64_t lda, const uint32_t* b, float* c,
                  int64_t ldc, __mmask16 mask, bool accumulate, const float* bias) {
    micro_kernel<MR, NV, AT>(R2, a, lda, b, c, ldc, mask, accumulate, bias);
  }
};

}  // namespace

void gemm_panel(bool a_transposed, int64_t m, int64_t width, int64_t R2, const uint32_t* a,
                int64_t lda, const uint32_t* b, float* c, int64_t ldc, bool accumulate,
                const float* bias) {
  if (a_transposed) {
    panel_runner::run<Bf16Kernel, true>(m, width, R2, a, lda, b, c, ldc, accumulate, bias);
  } else {
    panel_runner::run<Bf16Kernel, false>(m, width, R2, a, lda, b, c, ldc, accumulate, bias);
  }
}

#else  // no AVX512-BF16 in this build: conv2d refuses ConvPrecision::bf16 before reaching here

bool available() {
  return false;
}
namespace {
[[noreturn]] void unavailable() {
  throw_error("bf16 convolution: this build has no AVX512-BF16 kernels");
}
}  // namespace
void pack_pairs_along_rows(const float*, int64_t, int64_t, int64_t, uint32_t*, int64_t) {
  unavailable();
}
void pack_pairs_across_rows(const float*, int64_t, int64_t, int64_t, uint32_t*, int64_t) {
  unavailable();
}
void gemm_panel(bool, int64_t, int64_t, int64_t, const uint32_t*, int64_t, const uint32_t*, float*,
                int64_t, bool, const float*) {
  unavailable();
}

#endif

}  // namespace bf16
}  // namespace dd
