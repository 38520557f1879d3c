// How a register-blocked micro-kernel covers one packed panel: the part of the convolution GEMMs
// that the float32 (conv.cpp) and bfloat16 (gemm_bf16.cpp) kernels share.
//
// A micro-kernel computes C [MR, 16*NV] (+)= A [MR, R] * B [R, 16*NV] for one block of MR rows
// (the last of the NV vectors storing only the lanes of `mask`); the runner picks NV from the
// panel's width, cuts the panel's m rows into blocks of nearly equal size (64 rows: 9 x 6 + 2 x 5,
// not 10 x 6 + 4, so that no block is a thin, slow remainder) and calls the kernel instantiated
// for each block's exact row count.
//   Kernel::run<MR, NV, AT>(R, a, lda, b, c, ldc, mask, accumulate, bias)   (static)
//   A element type T: float, or uint32 bfloat16 pairs; AT: A is stored transposed, so block i
//   starts at a + i instead of a + i*lda.
// store_block is for the AVX-512 kernels, whose accumulators are zmm registers; the portable
// float32 kernel (conv.cpp, builds without AVX-512) stores its block itself.
#pragma once

#include <cstdint>

#include "core/kernels/simd.h"

namespace dd::panel_runner {

#if DD_SIMD_AVX512
// A micro-kernel's last act: C [MR, 16*NV] = acc (+ bias per row) (+ C's old value), the last
// vector of each row only in the lanes of `mask`. Inlined into the kernel, whose accumulators
// must stay in registers.
template <int MR, int NV>
__attribute__((always_inline)) inline void store_block(const __m512 (&acc)[MR][NV], float* c,
                                                       int64_t ldc, simd::mask16 mask,
                                                       bool accumulate, const float* bias) {
#pragma GCC unroll 16
  for (int i = 0; i < MR; ++i) {
    const __m512 bi = bias ? _mm512_set1_ps(bias[i]) : _mm512_setzero_ps();
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) {
      float* p = c + i * ldc + 16 * v;
      __m512 x = _mm512_add_ps(acc[i][v], bi);
      if (v < NV - 1) {
        if (accumulate) x = _mm512_add_ps(x, _mm512_loadu_ps(p));
        _mm512_storeu_ps(p, x);
      } else {
        if (accumulate) x = _mm512_add_ps(x, _mm512_maskz_loadu_ps(mask, p));
        _mm512_mask_storeu_ps(p, mask, x);
      }
    }
  }
}
#endif

// Most rows per micro-kernel for NV vectors: the MR x NV accumulators must leave registers for B.
// Without AVX-512 the portable kernel (conv.cpp) works in 8-float chunks and holds 3 rows.
template <int NV>
constexpr int max_rows() {
#if DD_SIMD_AVX512
  return NV == 4 ? 6 : NV == 3 ? 8 : 12;
#else
  return 3;
#endif
}

// The kernel for exactly m <= Rows rows.
template <class Kernel, int NV, bool AT, int Rows, class T>
void rows(int64_t m, int64_t R, const T* a, int64_t lda, const T* b, float* c, int64_t ldc,
          simd::mask16 mask, bool accumulate, const float* bias) {
  if constexpr (Rows >= 1) {
    if (m == Rows) {
      Kernel::template run<Rows, NV, AT>(R, a, lda, b, c, ldc, mask, accumulate, bias);
    } else {
      rows<Kernel, NV, AT, Rows - 1>(m, R, a, lda, b, c, ldc, mask, accumulate, bias);
    }
  }
}

template <class Kernel, int NV, bool AT, class T>
void blocks(int64_t m, int64_t R, const T* a, int64_t lda, const T* b, float* c, int64_t ldc,
            simd::mask16 mask, bool accumulate, const float* bias) {
  constexpr int MR = max_rows<NV>();
  const int64_t count = (m + MR - 1) / MR, base = m / count, extra = m % count;
  for (int64_t blk = 0, i = 0; blk < count; ++blk) {
    const int64_t n = base + (blk < extra ? 1 : 0);
    rows<Kernel, NV, AT, MR>(n, R, AT ? a + i : a + i * lda, lda, b, c + i * ldc, ldc, mask,
                             accumulate, bias ? bias + i : nullptr);
    i += n;
  }
}

// C [m, width] (+)= A [m, R] * Bpanel [R, width], width in 1..64: one packed panel, all rows.
template <class Kernel, bool AT, class T>
void run(int64_t m, int64_t width, int64_t R, const T* a, int64_t lda, const T* b, float* c,
         int64_t ldc, bool accumulate, const float* bias) {
  if (m <= 0 || width <= 0) return;
  const int nv = static_cast<int>((width + 15) / 16);
  const simd::mask16 mask = simd::lanes(width - 16 * (nv - 1));
  switch (nv) {
    case 4:
      return blocks<Kernel, 4, AT>(m, R, a, lda, b, c, ldc, mask, accumulate, bias);
    case 3:
      return blocks<Kernel, 3, AT>(m, R, a, lda, b, c, ldc, mask, accumulate, bias);
    case 2:
      return blocks<Kernel, 2, AT>(m, R, a, lda, b, c, ldc, mask, accumulate, bias);
    default:
      return blocks<Kernel, 1, AT>(m, R, a, lda, b, c, ldc, mask, accumulate, bias);
  }
}

}  // namespace dd::panel_runner
