// The bfloat16 GEMM of the convolutions (Conv2dShape::precision == ConvPrecision::bf16): the
// same panel layout and register blocking as the float32 micro-kernel of conv.cpp, with the
// operands rounded to bfloat16 and multiplied by AVX512-BF16's dot product, which on this
// machine does twice the float32 FMA's multiply-adds per cycle (bench/bench_peak: 417 against
// 211 GFLOP/s on one core, docs/BENCHMARKS.md section 6). Accumulation stays float32.
//
// Vocabulary (as in conv.cpp): C [M, width] (+)= A [M, R] * B [R, width]. VDPBF16PS multiplies
// pairs along the reduction, so both operands are stored as "pairs": a uint32 holding the
// bfloat16 of reduction index 2q in its low half and of 2q + 1 in its high half (an odd R is
// padded with a zero). A pair matrix has ceil(R/2) reduction steps:
//   A pairs  row-major, A(i, q) at a[i*lda + q] (from A row-major: pack_pairs_along_rows), or
//            transposed, A(i, q) at a[q*lda + i] (from A^T stored: pack_pairs_across_rows);
//   B pairs  a panel of 64 columns, step q at b + q*64 (pack_pairs_across_rows of a float panel).
// Rounding is to nearest even, as the hardware's VCVTNE2PS2BF16 does.
#pragma once

#include <cstdint>

#ifdef __AVX512BF16__
#include <immintrin.h>
#endif

namespace dd {
namespace bf16 {

// True if this build has the bf16 kernels and this CPU can run them.
bool available();

// The nearest bfloat16 of v, returned as the float it represents (ties to even; NaN stays NaN).
float round(float v);

// src [rows, R] row-major (row stride lds) -> dst [rows, ceil(R/2)] pairs (row stride ldd):
// pairs along each row.
void pack_pairs_along_rows(const float* src, int64_t rows, int64_t R, int64_t lds, uint32_t* dst,
                           int64_t ldd);

// src [R, cols] (row stride lds) -> dst [ceil(R/2), cols] pairs (row stride ldd): pair (q, j)
// holds src[2q][j] and src[2q + 1][j].
void pack_pairs_across_rows(const float* src, int64_t R, int64_t cols, int64_t lds, uint32_t* dst,
                            int64_t ldd);

#ifdef __AVX512BF16__
// 16 pairs (even[j], odd[j]) from two float vectors: what a pair row holds for 16 columns.
inline __m512i pairs_of(__m512 even, __m512 odd) {
  // cvtne2ps gives [even 0..15 | odd 0..15] as 32 bfloat16; the permutation interleaves them.
  const __m512i order = _mm512_set_epi16(31, 15, 30, 14, 29, 13, 28, 12, 27, 11, 26, 10, 25, 9, 24,
                                         8, 23, 7, 22, 6, 21, 5, 20, 4, 19, 3, 18, 2, 17, 1, 16, 0);
  return _mm512_permutexvar_epi16(order, reinterpret_cast<__m512i>(_mm512_cvtne2ps_pbh(odd, even)));
}
#endif

// C [m, width] (+)= A [m, R] * B [R, width] over R2 = ceil(R/2) pair steps, width in 1..64, B one
// pair panel; A read as `a_transposed` says. bias [m] (or nullptr) is added to every column;
// `accumulate` adds C's old value.
void gemm_panel(bool a_transposed, int64_t m, int64_t width, int64_t R2, const uint32_t* a,
                int64_t lda, const uint32_t* b, float* c, int64_t ldc, bool accumulate,
                const float* bias);

}  // namespace bf16
}  // namespace dd
