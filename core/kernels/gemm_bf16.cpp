// bfloat16 pair packing and the VDPBF16PS micro-kernel. See gemm_bf16.h for the layout.
#include "core/kernels/gemm_bf16.h"

#include <immintrin.h>

#include <cmath>
#include <cstring>

#include "core/error.h"
#include "core/kernels/lanes.h"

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
      const __m512 lo = _mm512_maskz_loadu_ps(lanes(R - r), s + r);
      const __m512 hi = _mm512_maskz_loadu_ps(lanes(R - r - 16), s + r + 16);
      // In order: bfloat16 r .. r + 31 are already the pairs of r / 2 .. r / 2 + 15.
      const __m512i in_order = reinterpret_cast<__m512i>(_mm512_cvtne2ps_pbh(hi, lo));
      _mm512_mask_storeu_epi32(d + r / 2, lanes(ceil_div(R - r, 2)), in_order);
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
      const __mmask16 m = lanes(cols - j);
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
#pragma GCC unroll 16
  for (int i = 0; i < MR; ++i) {
    const __m512 bi = bias ? _mm512_set1_ps(bias[i]) : _mm512_setzero_ps();
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) {
      float* p = c + i * ldc + 16 * v;
      const __mmask16 m = v < NV - 1 ? __mmask16(0xFFFF) : mask;
      __m512 x = _mm512_add_ps(acc[i][v], bi);
      if (accumulate) x = _mm512_add_ps(x, _mm512_maskz_loadu_ps(m, p));
      _mm512_mask_storeu_ps(p, m, x);
    }
  }
}

template <int NV>
constexpr int max_rows() {
  return NV == 4 ? 6 : NV == 3 ? 8 : 12;
}

template <int NV, bool AT, int Rows>
void rows_kernel(int64_t m, int64_t R2, const uint32_t* a, int64_t lda, const uint32_t* b, float* c,
                 int64_t ldc, __mmask16 mask, bool accumulate, const float* bias) {
  if constexpr (Rows >= 1) {
    if (m == Rows) {
      micro_kernel<Rows, NV, AT>(R2, a, lda, b, c, ldc, mask, accumulate, bias);
    } else {
      rows_kernel<NV, AT, Rows - 1>(m, R2, a, lda, b, c, ldc, mask, accumulate, bias);
    }
  }
}

// All m rows in blocks of nearly equal size, as conv.cpp's panel_rows.
template <int NV, bool AT>
void panel_rows(int64_t m, int64_t R2, const uint32_t* a, int64_t lda, const uint32_t* b, float* c,
                int64_t ldc, __mmask16 mask, bool accumulate, const float* bias) {
  constexpr int MR = max_rows<NV>();
  const int64_t blocks = ceil_div(m, MR), base = m / blocks, extra = m % blocks;
  for (int64_t blk = 0, i = 0; blk < blocks; ++blk) {
    const int64_t rows = base + (blk < extra ? 1 : 0);
    rows_kernel<NV, AT, MR>(rows, R2, AT ? a + i : a + i * lda, lda, b, c + i * ldc, ldc, mask,
                            accumulate, bias ? bias + i : nullptr);
    i += rows;
  }
}

template <bool AT>
void panel(int64_t m, int64_t width, int64_t R2, const uint32_t* a, int64_t lda, const uint32_t* b,
           float* c, int64_t ldc, bool accumulate, const float* bias) {
  const int nv = static_cast<int>(ceil_div(width, 16));
  const __mmask16 mask = lanes(width - 16 * (nv - 1));
  switch (nv) {
    case 4:
      return panel_rows<4, AT>(m, R2, a, lda, b, c, ldc, mask, accumulate, bias);
    case 3:
      return panel_rows<3, AT>(m, R2, a, lda, b, c, ldc, mask, accumulate, bias);
    case 2:
      return panel_rows<2, AT>(m, R2, a, lda, b, c, ldc, mask, accumulate, bias);
    default:
      return panel_rows<1, AT>(m, R2, a, lda, b, c, ldc, mask, accumulate, bias);
  }
}

}  // namespace

void gemm_panel(bool a_transposed, int64_t m, int64_t width, int64_t R2, const uint32_t* a,
                int64_t lda, const uint32_t* b, float* c, int64_t ldc, bool accumulate,
                const float* bias) {
  if (m <= 0 || width <= 0) return;
  if (a_transposed) {
    panel<true>(m, width, R2, a, lda, b, c, ldc, accumulate, bias);
  } else {
    panel<false>(m, width, R2, a, lda, b, c, ldc, accumulate, bias);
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
