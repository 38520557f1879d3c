// 2-d convolution: im2col tiles + GEMM micro-kernels (AVX-512, or portable vectors on other
// CPUs: simd.h). See conv.h for the method.
//
// Reading order: the micro-kernel (the only place flops happen; panel_runner.h covers a panel of
// C with it, gemm_bf16.* holds the bfloat16 one); the layout helpers of the drivers; then the
// three drivers. The column matrix's tiles (im2col / col2im) are in conv_im2col.*.
//
// Vocabulary: every GEMM here is C [M, width] (+)= A [M, R] * B [R, width], R the reduction.
//   A is read in place (never packed) and broadcast one scalar at a time: W, W^T, dy or a tile of
//     the column matrix.
//   B is packed into panels of kPanel = 64 columns: row r of a panel is 64 contiguous floats that
//     the micro-kernel loads as 4 vectors. im2col writes this layout directly.
// Why packing B and not A: per reduction step the micro-kernel reads 4 vectors of B but only 6
// scalars of A, so B is the side whose layout matters; A streams from each row in order.
#include "core/kernels/conv.h"

#include <omp.h>

#include <algorithm>
#include <cstring>

#include "core/error.h"
#include "core/kernels/conv_few_outputs.h"
#include "core/kernels/conv_im2col.h"
#include "core/kernels/gemm_bf16.h"
#include "core/kernels/panel_runner.h"
#include "core/kernels/simd.h"
#include "core/storage.h"

namespace dd {
namespace {
using namespace conv_detail;  // the column matrix's tiles: conv_im2col.h

// Tiling (kPanel and kTileCols: conv_im2col.h).
constexpr int64_t kRowsChunk = 256;  // backward: rows of the column matrix handled per pass

int64_t round_up(int64_t a, int64_t b) {
  return (a + b - 1) / b * b;
}

// Even split of [0, n) into T parts; part t is [lo, hi). The cut points are multiples of `align`.
void split(int64_t n, int t, int T, int64_t align, int64_t& lo, int64_t& hi) {
  const int64_t units = ceil_div(n, align);
  lo = std::min(n, units * t / T * align);
  hi = std::min(n, units * (t + 1) / T * align);
}

void copy_floats(float* dst, const float* src, int64_t n) {
  int64_t j = 0;
  for (; j + 16 <= n; j += 16) simd::store(dst + j, simd::load(src + j));
  if (j < n)
    simd::store_masked(dst + j, simd::lanes(n - j), simd::load_masked(simd::lanes(n - j), src + j));
}

// ---------------------------------------------------------------------------------------------
// Micro-kernel: C [MR, 16*NV] (+)= sum_r A[i, r] * B[r, :]
//   A (i, r) at a[i*lda + r] (AT = false, A row-major) or a[r*lda + i] (AT = true, A^T stored).
//   B row r at b + r*kPanel (a packed panel; lanes past the valid width must be finite).
//   C row-major with ldc; the last of the NV vectors stores only the lanes in `mask`.
#if DD_SIMD_AVX512
// The MR x NV accumulators (24 of the 32 zmm registers for 6 x 4) stay in registers for the whole
// reduction: per step NV vector loads and MR broadcasts feed MR*NV FMAs, which keeps both FMA
// ports busy (230 GFLOP/s on one core, its peak, for every MR >= 3 with NV = 4).
template <int MR, int NV, bool AT>
__attribute__((noinline)) void micro_kernel(int64_t R, const float* a, int64_t lda, const float* b,
                                            float* c, int64_t ldc, simd::mask16 mask,
                                            bool accumulate, const float* bias) {
  simd::f32x16 acc[MR][NV];
#pragma GCC unroll 16
  for (int i = 0; i < MR; ++i)
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) acc[i][v] = simd::zero();
  for (int64_t r = 0; r < R; ++r) {
    simd::f32x16 bv[NV];
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) {
      bv[v] = simd::load(b + r * kPanel + 16 * v);
      // Keep B in a register: folded into the FMAs as memory operands (GCC does that for small
      // MR) it would be loaded MR times per step and the kernel would become load-bound.
      asm("" : "+v"(bv[v]));
    }
#pragma GCC unroll 16
    for (int i = 0; i < MR; ++i) {
      const simd::f32x16 ai = simd::set1(AT ? a[r * lda + i] : a[i * lda + r]);
#pragma GCC unroll 4
      for (int v = 0; v < NV; ++v) acc[i][v] = simd::fmadd(ai, bv[v], acc[i][v]);
    }
  }
  panel_runner::store_block<MR, NV>(acc, c, ldc, mask, accumulate, bias);
}
#else
// Without AVX-512 there are no 32 registers of 16 floats to hold a 6 x 64 block of C, so a call
// covers its MR x 16*NV block in chunks of at most 32 columns (4 vectors of 8 floats), with at
// most 3 rows (panel_runner.h): 12 accumulators, what the 16 registers of AVX2 hold beside a
// broadcast and a B vector. The block is summed in a local buffer, then stored as store_block
// does (acc, + bias, + old C), the last vector only in the lanes of `mask`.

// out [MR, kPanel] columns [0, 8*NC) = A [MR, R] * B[R, 0 .. 8*NC), B rows kPanel apart.
template <int MR, int NC, bool AT>
__attribute__((always_inline)) inline void micro_chunk(int64_t R, const float* a, int64_t lda,
                                                       const float* b, float* out) {
  simd::f32x8 acc[MR][NC];
#pragma GCC unroll 4
  for (int i = 0; i < MR; ++i)
#pragma GCC unroll 4
    for (int v = 0; v < NC; ++v) acc[i][v] = simd::f32x8{};
  for (int64_t r = 0; r < R; ++r) {
    const float* br = b + r * kPanel;
#pragma GCC unroll 4
    for (int i = 0; i < MR; ++i) {
      const simd::f32x8 ai = simd::set1x8(AT ? a[r * lda + i] : a[i * lda + r]);
#pragma GCC unroll 4
      for (int v = 0; v < NC; ++v) {
        simd::f32x8 bv;
        std::memcpy(&bv, br + 8 * v, sizeof bv);
        acc[i][v] = simd::fmadd8(ai, bv, acc[i][v]);
      }
    }
  }
  for (int i = 0; i < MR; ++i)
    for (int v = 0; v < NC; ++v)
      std::memcpy(out + i * kPanel + 8 * v, &acc[i][v], sizeof(simd::f32x8));
}

template <int MR, int NV, bool AT>
__attribute__((noinline)) void micro_kernel(int64_t R, const float* a, int64_t lda, const float* b,
                                            float* c, int64_t ldc, simd::mask16 mask,
                                            bool accumulate, const float* bias) {
  static_assert(MR <= 3, "the portable micro-kernel holds 3 rows (panel_runner::max_rows)");
  alignas(64) float block[MR * kPanel];
  constexpr int width = 16 * NV;  // columns computed; those past the mask are dropped below
  micro_chunk<MR, (width >= 32 ? 4 : 2), AT>(R, a, lda, b, block);
  if constexpr (width > 32) micro_chunk<MR, (width - 32) / 8, AT>(R, a, lda, b + 32, block + 32);
  const int valid = 16 * (NV - 1) + __builtin_popcount(mask);
  for (int i = 0; i < MR; ++i) {
    const float bi = bias ? bias[i] : 0.f;
    float* ci = c + i * ldc;
    for (int j = 0; j < valid; ++j) {
      float x = block[i * kPanel + j] + bi;
      if (accumulate) x += ci[j];
      ci[j] = x;
    }
  }
}
#endif

// The micro-kernel as panel_runner.h calls it.
struct Fp32Kernel {
  template <int MR, int NV, bool AT>
  static void run(int64_t R, const float* a, int64_t lda, const float* b, float* c, int64_t ldc,
                  simd::mask16 mask, bool accumulate, const float* bias) {
    micro_kernel<MR, NV, AT>(R, a, lda, b, c, ldc, mask, accumulate, bias);
  }
};

// C [m, width] (+)= A [m, R] * Bpanel [R, width], width in 1..64: one packed panel, all rows.
template <bool AT>
void gemm_panel(int64_t m, int64_t width, int64_t R, const float* a, int64_t lda, const float* b,
                float* c, int64_t ldc, bool accumulate, const float* bias) {
  panel_runner::run<Fp32Kernel, AT>(m, width, R, a, lda, b, c, ldc, accumulate, bias);
}

// ---------------------------------------------------------------------------------------------
// Layout helpers of the drivers: transposes into panels, tiles of dy and y gathered from and
// scattered to the batch's planes, bfloat16 packing.

// dst [16, ldd] = the transpose of src [16, lds]: with AVX-512 the classic rounds of 32-bit,
// 64-bit and 128-bit lane shuffles (the maskz forms only avoid GCC 12's false "uninitialised"
// warning); without it, plain loops.
#if DD_SIMD_AVX512
void transpose16(const float* src, int64_t lds, float* dst, int64_t ldd) {
  simd::f32x16 r[16], t[16];
  for (int i = 0; i < 16; ++i) r[i] = simd::load(src + i * lds);
  for (int i = 0; i < 8; ++i) {
    t[2 * i] = _mm512_maskz_unpacklo_ps(0xFFFF, r[2 * i], r[2 * i + 1]);
    t[2 * i + 1] = _mm512_maskz_unpackhi_ps(0xFFFF, r[2 * i], r[2 * i + 1]);
  }
  for (int i = 0; i < 4; ++i) {
    r[4 * i] = _mm512_maskz_shuffle_ps(0xFFFF, t[4 * i], t[4 * i + 2], _MM_SHUFFLE(1, 0, 1, 0));
    r[4 * i + 1] = _mm512_maskz_shuffle_ps(0xFFFF, t[4 * i], t[4 * i + 2], _MM_SHUFFLE(3, 2, 3, 2));
    r[4 * i + 2] =
        _mm512_maskz_shuffle_ps(0xFFFF, t[4 * i + 1], t[4 * i + 3], _MM_SHUFFLE(1, 0, 1, 0));
    r[4 * i + 3] =
        _mm512_maskz_shuffle_ps(0xFFFF, t[4 * i + 1], t[4 * i + 3], _MM_SHUFFLE(3, 2, 3, 2));
  }
  for (int h = 0; h < 2; ++h) {
    for (int i = 0; i < 4; ++i) {
      t[8 * h + i] = _mm512_maskz_shuffle_f32x4(0xFFFF, r[8 * h + i], r[8 * h + 4 + i], 0x88);
      t[8 * h + 4 + i] = _mm512_maskz_shuffle_f32x4(0xFFFF, r[8 * h + i], r[8 * h + 4 + i], 0xdd);
    }
  }
  for (int i = 0; i < 8; ++i) {
    r[i] = _mm512_maskz_shuffle_f32x4(0xFFFF, t[i], t[8 + i], 0x88);
    r[8 + i] = _mm512_maskz_shuffle_f32x4(0xFFFF, t[i], t[8 + i], 0xdd);
  }
  for (int i = 0; i < 16; ++i) simd::store(dst + i * ldd, r[i]);
}
#else
void transpose16(const float* src, int64_t lds, float* dst, int64_t ldd) {
  for (int i = 0; i < 16; ++i)
    for (int j = 0; j < 16; ++j) dst[j * ldd + i] = src[i * lds + j];
}
#endif

// Packs the transpose of src [rows, lds] (rows and columns multiples of 16) into panels of 64
// rows of src: element (i, q) to dst[(i / 64) * pstride + q * 64 + i % 64].
void transpose_to_panels(const float* src, int64_t rows, int64_t cols, int64_t lds, float* dst,
                         int64_t pstride) {
  for (int64_t i = 0; i < rows; i += 16) {
    for (int64_t q = 0; q < cols; q += 16) {
      transpose16(src + i * lds + q, lds, dst + (i / kPanel) * pstride + q * kPanel + i % kPanel,
                  kPanel);
    }
  }
}

// Copies columns [g0, g0 + ng) of the batch of planes v [N, C, P] into dst [C, ld] (zero from
// column ng to ld): a tile of dy whose columns may span several images.
void gather_tile(const float* v, int64_t C, int64_t P, int64_t g0, int64_t ng, float* dst,
                 int64_t ld) {
  for (int64_t gg = g0; gg < g0 + ng;) {
    const int64_t n = gg / P, p = gg % P, len = std::min(P - p, g0 + ng - gg);
    for (int64_t c = 0; c < C; ++c)
      copy_floats(dst + c * ld + (gg - g0), v + (n * C + c) * P + p, len);
    gg += len;
  }
  if (ld > ng) {
    for (int64_t c = 0; c < C; ++c) zero_floats(dst + c * ld + ng, ld - ng);
  }
}

// The inverse of gather_tile: columns [g0, g0 + ng) of src [C, ld] back to the planes
// v [N, C_total, P] (rows of src are channels 0..C-1 of v; C_total is their stride).
void scatter_tile(const float* src, int64_t ld, int64_t C, int64_t P, int64_t g0, int64_t ng,
                  float* v, int64_t C_total = -1) {
  if (C_total < 0) C_total = C;
  for (int64_t gg = g0; gg < g0 + ng;) {
    const int64_t n = gg / P, p = gg % P, len = std::min(P - p, g0 + ng - gg);
    for (int64_t c = 0; c < C; ++c)
      copy_floats(v + (n * C_total + c) * P + p, src + c * ld + (gg - g0), len);
    gg += len;
  }
}

// Zeroes lanes [width, 64) of the kr rows of the last, partial panel (width 0: none): the
// micro-kernel reads whole vectors and those lanes must be finite.
void zero_tail(float* panel, int64_t kr, int64_t width) {
  if (width == 0) return;
  for (int64_t k = 0; k < kr; ++k) zero_floats(panel + k * kPanel + width, kPanel - width);
}

// bf16 (see gemm_bf16.h): a float scratch area reused as pairs, 0 floats when unused.
uint32_t* as_pairs(const Scratch& s) {
  return reinterpret_cast<uint32_t*>(s.data());
}

// W [Cout, K] -> pairs [Cout, ceil(K/2)] along K (the forward's A), threads splitting the rows.
void pack_weight_rows(const float* w, int64_t Cout, int64_t K, uint32_t* dst) {
  const int64_t K2 = ceil_div(K, 2);
#pragma omp parallel for schedule(static)
  for (int64_t o = 0; o < Cout; ++o)
    bf16::pack_pairs_along_rows(w + o * K, 1, K, K, dst + o * K2, K2);
}

// Packed float panels [n][R][64] (panel stride `stride`) -> pair panels [n][ceil(R/2)][64]
// (panel stride `pair_stride`).
void pack_panels(const float* src, int64_t n, int64_t R, int64_t stride, uint32_t* dst,
                 int64_t pair_stride) {
  for (int64_t j = 0; j < n; ++j)
    bf16::pack_pairs_across_rows(src + j * stride, R, kPanel, kPanel, dst + j * pair_stride,
                                 kPanel);
}

}  // namespace

// The thresholds come from the demo's step profiled with every pass in bf16 against float32
// (docs/BENCHMARKS.md section 6): the passes that lost were the 1x1 downsampling layers (a
// reduction of 64-256 too short for the conversions), the forward and dx of the deepest layers
// (48-192 columns: W's conversion is not repaid) and the dx and dW of the 16-channel layers.
bool conv2d_bf16_pays(const Conv2dShape& s, ConvPass pass) {
  if (conv2d_few_outputs_applies(s) || s.K() < 256) return false;
  const int64_t columns = s.N * s.P();
  switch (pass) {
    case ConvPass::forward:  // W converted whole, then reused by every column
      return columns >= 256 && s.Cout >= 16;
    case ConvPass::input_grad:  // W^T converted whole, reused by every column of dy
      return columns >= 192 && s.Cin >= 32;
    case ConvPass::weight_grad:  // tiles of the batch converted, reused across Cout and K
      return s.Cout >= 32;
  }
  return false;
}

// ---------------------------------------------------------------------------------------------
// Forward: y [Cout, N*P] = W [Cout, K] * cols [K, N*P] (+ bias), the columns of the whole batch
// side by side (column g = n*P + p), so that the 64-column panels are full even when one image
// has few columns (deep layers). Two ways to share the work, both with every thread busy:
//   by columns (the usual case): each thread owns a range of panels and packs only its own
//     columns, a tile (4 panels) and a block of kc rows of K at a time;
//   by output channels (fewer than 4 panels per thread): the whole column matrix is packed once
//     by all threads together, then each thread multiplies its own rows of W.
// A tile that spans two images is computed into a scratch tile and scattered to y.
// bf16: W is packed into pairs once per call; the columns are written as pairs by im2col under a
// vector plan, else packed into pairs after it. kc is even unless it is all of K, so a block of
// K starts on a pair.
void conv2d_forward(const float* x, const float* w, const float* bias, float* y,
                    const Conv2dShape& s) {
  if (conv2d_few_outputs_applies(s)) return conv2d_few_outputs_forward(x, w, bias, y, s);
  const Geo g(s);
  const int64_t N = s.N, Cout = s.Cout, K = s.K(), P = s.P(), G = N * P;
  const int64_t panels = ceil_div(G, kPanel);
  const int T = omp_get_max_threads();
  // A block of W [Cout, kc] (256 KiB) should stay in L2 while the panels of a tile stream past
  // it; kc <= 1024 bounds the packed tile (1 MiB) for layers with few output channels.
  const int64_t kc = std::min(K, std::clamp<int64_t>(round_up(65536 / Cout, 16), 128, 1024));
  const bool by_columns = panels >= 4 * T || T == 1;
  const bool half = s.precision == ConvPrecision::bf16;
  const int64_t K2 = ceil_div(K, 2);
  const Scratch w_pairs(half ? Cout * K2 : 0);
  const uint32_t* wp = as_pairs(w_pairs);  // W as pairs [Cout][K2]
  if (half) pack_weight_rows(w, Cout, K, as_pairs(w_pairs));

  if (by_columns) {
    const int64_t b_size = kc * kTileCols, per_thread = b_size + Cout * kTileCols;
    const int64_t pairs_size = half ? ceil_div(kc, 2) * kTileCols : 0;
    Scratch scratch((per_thread + pairs_size) * T);
#pragma omp parallel num_threads(T)
    {
      const int t = omp_get_thread_num(), nt = omp_get_num_threads();
      float* bt = scratch.data() + per_thread * t;  // packed columns [4][kc][64]
      float* ct = bt + b_size;                      // output tile [Cout][256], if it spans images
      uint32_t* bp = reinterpret_cast<uint32_t*>(scratch.data() + per_thread * T) +
                     pairs_size * t;  // bf16: the packed columns as pairs [4][kc/2][64]
      Tile tile;
      int64_t lo, hi;
      split(panels, t, nt, 1, lo, hi);
      for (int64_t j0 = lo; j0 < hi; j0 += kTileCols / kPanel) {
        const int64_t j1 = std::min(hi, j0 + kTileCols / kPanel);
        const int64_t g0 = j0 * kPanel, ng = std::min(G, j1 * kPanel) - g0;
        const int64_t n = g0 / P;
        const bool direct = (g0 + ng - 1) / P == n;
        float* c = direct ? y + n * Cout * P + (g0 - n * P) : ct;
        const int64_t ldc = direct ? P : kTileCols;
        for (int64_t k0 = 0; k0 < K; k0 += kc) {
          const int64_t kr = std::min(kc, K - k0), kr2 = ceil_div(kr, 2);
          if (half && vector_plan(g)) {  // straight into pair panels
            plan_tile(g, g0, ng, true, kr2 * kPanel, tile);
            im2col_pairs(x, g, tile, k0, k0 + kr, bp);
          } else {
            plan_tile(g, g0, ng, true, kr * kPanel, tile);
            im2col(x, g, tile, k0, k0 + kr, bt, kPanel);
            zero_tail(bt + (ng / kPanel) * kr * kPanel, kr, ng % kPanel);
            if (half) pack_panels(bt, j1 - j0, kr, kr * kPanel, bp, kr2 * kPanel);
          }
          for (int64_t j = 0; j < j1 - j0; ++j) {
            const int64_t width = std::min(kPanel, ng - j * kPanel);
            const float* b_k = k0 + kr == K ? bias : nullptr;
            if (half) {
              bf16::gemm_panel(false, Cout, width, kr2, wp + k0 / 2, K2, bp + j * kr2 * kPanel,
                               c + j * kPanel, ldc, k0 > 0, b_k);
            } else {
              gemm_panel<false>(Cout, width, kr, w + k0, K, bt + j * kr * kPanel, c + j * kPanel,
                                ldc, k0 > 0, b_k);
            }
          }
        }
        if (!direct) scatter_tile(ct, kTileCols, Cout, P, g0, ng, y);
      }
    }
  } else {
    const int64_t ldc = panels * kPanel, b_size = panels * K * kPanel;
    const int64_t pairs_size = half ? panels * K2 * kPanel : 0;
    Scratch scratch(b_size + Cout * ldc + pairs_size);
    float* bt = scratch.data();  // all columns, packed: panel j at bt + j*K*64
    float* ct = bt + b_size;     // y as [Cout][columns of the batch]
    uint32_t* bp = reinterpret_cast<uint32_t*>(ct + Cout * ldc);  // bf16: panel j at bp + j*K2*64
#pragma omp parallel num_threads(T)
    {
      const int t = omp_get_thread_num(), nt = omp_get_num_threads();
      Tile tile;
      int64_t klo, khi, olo, ohi;
      split(K, t, nt, 1, klo, khi);
      split(Cout, t, nt, 6, olo, ohi);
      for (int64_t g0 = 0; g0 < G && khi > klo; g0 += kTileCols) {
        const int64_t ng = std::min(kTileCols, G - g0);
        plan_tile(g, g0, ng, true, K * kPanel, tile);
        im2col(x, g, tile, klo, khi, bt + (g0 / kPanel) * K * kPanel + klo * kPanel, kPanel);
      }
      if (khi > klo)
        zero_tail(bt + (G / kPanel) * K * kPanel + klo * kPanel, khi - klo, G % kPanel);
#pragma omp barrier
      if (half) {  // the threads split the panels (their K split need not fall on pairs)
        int64_t plo, phi;
        split(panels, t, nt, 1, plo, phi);
        pack_panels(bt + plo * K * kPanel, phi - plo, K, K * kPanel, bp + plo * K2 * kPanel,
                    K2 * kPanel);
#pragma omp barrier
      }
      for (int64_t k0 = 0; k0 < K && ohi > olo; k0 += kc) {
        const int64_t kr = std::min(kc, K - k0);
        for (int64_t j = 0; j < panels; ++j) {
          const int64_t width = std::min(kPanel, G - j * kPanel);
          float* c = ct + olo * ldc + j * kPanel;
          const float* b_k = k0 + kr == K && bias ? bias + olo : nullptr;
          if (half) {
            bf16::gemm_panel(false, ohi - olo, width, ceil_div(kr, 2), wp + olo * K2 + k0 / 2, K2,
                             bp + j * K2 * kPanel + k0 / 2 * kPanel, c, ldc, k0 > 0, b_k);
          } else {
            gemm_panel<false>(ohi - olo, width, kr, w + olo * K + k0, K,
                              bt + j * K * kPanel + k0 * kPanel, c, ldc, k0 > 0, b_k);
          }
        }
      }
      if (ohi > olo) scatter_tile(ct + olo * ldc, ldc, ohi - olo, P, 0, G, y + olo * P, Cout);
    }
  }
}

// ---------------------------------------------------------------------------------------------
// Backward input. Two methods:
//   stride 1 (most layers): dx is itself a stride-1 convolution of dy, with the weights flipped
//     in space and transposed in channels, W'[c][o][kh][kw] = W[o][c][kH-1-kh][kW-1-kw], and
//     padding d*(k-1) - pad. It runs as conv2d_forward: no col2im, a long reduction (Cout*k*k)
//     and the column split of the forward. Flipping W costs Cin*Cout*k*k, so it is used when
//     there are many columns to share that cost (deep layers at batch 1 keep the other method).
//   otherwise, darknet's: dcols [K, N*P] = W^T [K, Cout] * dy [Cout, N*P], dx = col2im(dcols).
//     Rows (c, kh, kw) of dcols scatter only into dx[c], so threads that own disjoint input
//     channels never write the same element: each thread computes the dcols rows of its
//     channels, a tile of columns and a chunk of rows at a time, and folds them into dx at once
//     (while they are in cache). With too few channels for that split to balance (the RGB
//     stem), threads own columns instead and fold into private copies of dx summed at the end.
void conv2d_backward_input(const float* dy, const float* w, float* dx, const Conv2dShape& s) {
  if (conv2d_few_outputs_applies(s)) return conv2d_few_outputs_backward_input(dy, w, dx, s);
  const int64_t flip_pad = s.dilation * (s.kH - 1) - s.padding;
  if (s.stride == 1 && s.kH == s.kW && flip_pad >= 0 && s.N * s.P() >= 512) {
    const int64_t Cin = s.Cin, Cout = s.Cout, kk = s.kH * s.kW;
    Scratch flipped(Cin * Cout * kk);
    float* wf = flipped.data();
#pragma omp parallel for schedule(static)
    for (int64_t c = 0; c < Cin; ++c) {
      for (int64_t o = 0; o < Cout; ++o) {
        const float* src = w + (o * Cin + c) * kk;
        float* dst = wf + (c * Cout + o) * kk;
        for (int64_t t = 0; t < kk; ++t) dst[t] = src[kk - 1 - t];
      }
    }
    Conv2dShape t;
    t.N = s.N, t.Cin = Cout, t.H = s.Ho(), t.W = s.Wo(), t.Cout = Cin, t.kH = s.kH, t.kW = s.kW;
    t.stride = 1, t.padding = flip_pad, t.dilation = s.dilation, t.precision = s.precision;
    conv2d_forward(dy, wf, nullptr, dx, t);
    return;
  }
  const Geo g(s);
  const int64_t N = s.N, Cin = s.Cin, Cout = s.Cout, K = s.K(), P = s.P(), HW = s.H * s.W;
  const int64_t G = N * P, kk = g.kk, panels = ceil_div(G, kPanel);
  const int T = omp_get_max_threads();
  const bool identity = kk == 1 && s.stride == 1 && s.padding == 0;  // dcols is dx itself
  const bool by_channels = Cin >= 8 * T || T == 1;
  const int64_t chunk_ch = std::max<int64_t>(1, kRowsChunk / kk);  // channels per dcols chunk
  const int64_t dyt_size = kTileCols * Cout, dcols_size = chunk_ch * kk * kTileCols;
  const int64_t private_dx = by_channels ? 0 : N * Cin * HW;
  const int64_t per_thread = dyt_size + dcols_size + private_dx;
  // bf16: W^T as pairs along Cout, [Cout2][K] (A read transposed), and per thread the dy tile
  // as pair panels [j][Cout2][64].
  const bool half = s.precision == ConvPrecision::bf16;
  const int64_t Cout2 = ceil_div(Cout, 2), dyt_pairs = half ? kTileCols * Cout2 : 0;
  Scratch scratch(per_thread * T), pairs(half ? Cout2 * K + dyt_pairs * T : 0);
  const uint32_t* wtp = as_pairs(pairs);
  if (half) {
#pragma omp parallel for schedule(static)
    for (int64_t q = 0; q < Cout2; ++q) {
      bf16::pack_pairs_across_rows(w + 2 * q * K, std::min<int64_t>(2, Cout - 2 * q), K, K,
                                   as_pairs(pairs) + q * K, K);
    }
  }

#pragma omp parallel num_threads(T)
  {
    const int t = omp_get_thread_num(), nt = omp_get_num_threads();
    float* dyt = scratch.data() + per_thread * t;  // dy tile, panels [j][Cout][64]
    float* dcols = dyt + dyt_size;                 // dcols chunk [rows][kTileCols]
    // Thread 0 of the column split writes dx itself; the others their private copy.
    float* dx_mine = by_channels || t == 0 ? dx : dcols + dcols_size;
    uint32_t* dyp = as_pairs(pairs) + Cout2 * K + dyt_pairs * t;  // bf16: dyt as pairs
    Tile tile;
    int64_t clo = 0, chi = Cin, plo = 0, phi = panels;
    if (by_channels) {
      split(Cin, t, nt, 1, clo, chi);
      for (int64_t n = 0; n < N; ++n) zero_floats(dx + (n * Cin + clo) * HW, (chi - clo) * HW);
    } else {
      split(panels, t, nt, 1, plo, phi);
      zero_floats(dx_mine, N * Cin * HW);
    }

    for (int64_t j0 = plo; j0 < phi && chi > clo; j0 += kTileCols / kPanel) {
      const int64_t j1 = std::min(phi, j0 + kTileCols / kPanel);
      const int64_t g0 = j0 * kPanel, ng = std::min(G, j1 * kPanel) - g0;
      const int64_t n = g0 / P;
      // A 1x1 convolution's dcols is dx itself: write it there when the tile is in one image.
      const bool direct = identity && (g0 + ng - 1) / P == n;
      for (int64_t j = 0; j < j1 - j0; ++j) {  // dy [Cout, columns] into panels [j][Cout][64]
        gather_tile(dy, Cout, P, g0 + j * kPanel, std::min(kPanel, ng - j * kPanel),
                    dyt + j * Cout * kPanel, kPanel);
      }
      if (half) pack_panels(dyt, j1 - j0, Cout, Cout * kPanel, dyp, Cout2 * kPanel);
      if (!direct) plan_tile(g, g0, ng, false, 0, tile);
      for (int64_t c0 = clo; c0 < chi; c0 += chunk_ch) {
        const int64_t c1 = std::min(chi, c0 + chunk_ch), rows = (c1 - c0) * kk;
        // dcols rows of channels [c0, c1): A(i, r) = W[r][c0*kk + i], read transposed in place.
        float* out = direct ? dx_mine + (n * Cin + c0) * HW + (g0 - n * P) : dcols;
        const int64_t ldo = direct ? P : kTileCols;
        for (int64_t j = 0; j < j1 - j0; ++j) {
          const int64_t width = std::min(kPanel, ng - j * kPanel);
          if (half) {
            bf16::gemm_panel(true, rows, width, Cout2, wtp + c0 * kk, K, dyp + j * Cout2 * kPanel,
                             out + j * kPanel, ldo, false, nullptr);
          } else {
            gemm_panel<true>(rows, width, Cout, w + c0 * kk, K, dyt + j * Cout * kPanel,
                             out + j * kPanel, ldo, false, nullptr);
          }
        }
        if (!direct) col2im(dx_mine, g, tile, c0 * kk, c1 * kk, dcols, kTileCols);
      }
    }

    if (!by_channels) {
      // dx += the other threads' private copies, split by elements.
#pragma omp barrier
      int64_t lo, hi;
      split(N * Cin * HW, t, nt, 16, lo, hi);
      for (int u = 1; u < nt; ++u) {
        const float* other = scratch.data() + per_thread * u + dyt_size + dcols_size;
        for (int64_t i = lo; i < hi; ++i) dx[i] += other[i];
      }
    }
  }
}

// ---------------------------------------------------------------------------------------------
// Backward weight: dW [Cout, K] = sum over the batch of dy_n [Cout, P] * cols_n^T [P, K].
// The reduction runs over all N*P columns of the batch in tiles that may span images, and the
// threads own disjoint ranges of K: each packs only its own rows of the column matrix and writes
// only its own part of dW, so there is no per-thread dW to sum.
// Both operands have the reduction (p) contiguous, so one of them must be transposed to become
// a B panel; we transpose whichever is cheaper:
//   vector along Cout (few output channels or many columns): B = dy^T tiles (Cout x columns per
//     tile), A = the column-matrix tile as is, C = dW^T [K, Cout], transposed into dW at the end
//     (K x Cout once);
//   vector along K (deep layers, few columns): B = the column-matrix tile transposed (K x
//     columns), A = the dy tile as is, C = dW directly.
void conv2d_backward_weight(const float* dy, const float* x, float* dw, float* db,
                            const Conv2dShape& s) {
  if (conv2d_few_outputs_applies(s)) return conv2d_few_outputs_backward_weight(dy, x, dw, db, s);
  const Geo g(s);
  const int64_t N = s.N, Cout = s.Cout, K = s.K(), P = s.P();
  const int64_t G = N * P;  // reduction length: every column of the batch
  if (G == 0) {             // an empty batch: the gradients are zero
    zero_floats(dw, Cout * K);
    if (db) zero_floats(db, Cout);
    return;
  }
  const int T = omp_get_max_threads();
  const int64_t ntile = std::min(round_up(G, 16), kTileCols);  // reduction columns per tile
  const int64_t G16 = round_up(G, 16), cout16 = round_up(Cout, 16);
  const bool vec_cout = Cout * G + K * Cout < K * G;  // elements transposed either way
  // Per thread: the dy tile, the column-matrix tile and (along K) its transpose. Shared (along
  // Cout): dW^T [K, Cout16] and dy^T of the whole batch, panels [Cout/64][G16][64].
  const int64_t dyt_size = cout16 * ntile, cols_size = kRowsChunk * ntile;
  const int64_t tr_size = vec_cout ? 0 : kRowsChunk * ntile;
  const int64_t per_thread = dyt_size + cols_size + tr_size;
  const int64_t dwt_size = vec_cout ? K * cout16 : 0;
  const int64_t dyT_size = vec_cout ? ceil_div(Cout, kPanel) * G16 * kPanel : 0;
  Scratch scratch(per_thread * T + dwt_size + dyT_size);
  float* dwt = scratch.data() + per_thread * T;
  float* dyT = dwt + dwt_size;
  // bf16, pairs along the reduction (the batch's columns; ntile and g0 are even): along Cout,
  // dy^T shared [Cout/64][G16/2][64] and per thread the column tile [kRowsChunk][ntile/2]; along
  // K, per thread the dy tile [Cout][ntile/2] and the transposed panels [4][ntile/2][64].
  const bool half = s.precision == ConvPrecision::bf16;
  const int64_t nt2 = ntile / 2;
  const int64_t a_pairs = vec_cout ? kRowsChunk * nt2 : Cout * nt2;
  const int64_t b_pairs = vec_cout ? 0 : kRowsChunk * nt2;
  const int64_t dyT_pairs = vec_cout ? ceil_div(Cout, kPanel) * (G16 / 2) * kPanel : 0;
  Scratch pairs(half ? (a_pairs + b_pairs) * T + dyT_pairs : 0);
  uint32_t* dyTp = as_pairs(pairs) + (a_pairs + b_pairs) * T;

#pragma omp parallel num_threads(T)
  {
    const int t = omp_get_thread_num(), nt = omp_get_num_threads();
    float* dyt = scratch.data() + per_thread * t;  // dy tile [Cout16][ntile]
    float* cols = dyt + dyt_size;                  // column-matrix rows [kRowsChunk][ntile]
    float* tr = cols + cols_size;                  // cols transposed, in panels (along K)
    uint32_t* ap = as_pairs(pairs) + (a_pairs + b_pairs) * t;  // bf16: A as pairs
    uint32_t* bp = ap + a_pairs;                               // bf16: tr as pairs (along K)
    Tile tile;
    if (vec_cout) {
      // B = dy^T for the whole batch, once, the tiles split between the threads: panel j holds
      // output channels [64j, 64j + 64), row g = column g of the batch.
      int64_t lo, hi;
      split(ceil_div(G, ntile), t, nt, 1, lo, hi);
      for (int64_t g0 = lo * ntile; g0 < std::min(G, hi * ntile); g0 += ntile) {
        const int64_t ng = std::min(ntile, G - g0), ng16 = round_up(ng, 16), n = g0 / P;
        if (Cout % 16 == 0 && (g0 + ng16 - 1) / P == n) {  // inside one image: from dy itself
          transpose_to_panels(dy + n * Cout * P + (g0 - n * P), Cout, ng16, P, dyT + g0 * kPanel,
                              G16 * kPanel);
        } else {
          gather_tile(dy, Cout, P, g0, ng, dyt, ntile);
          for (int64_t o = Cout; o < cout16; ++o) zero_floats(dyt + o * ntile, ntile);
          transpose_to_panels(dyt, cout16, ng16, ntile, dyT + g0 * kPanel, G16 * kPanel);
        }
        if (half) {
          pack_panels(dyT + g0 * kPanel, ceil_div(Cout, kPanel), ng16, G16 * kPanel,
                      dyTp + g0 / 2 * kPanel, G16 / 2 * kPanel);
        }
      }
#pragma omp barrier
    }
    int64_t klo, khi;
    split(K, t, nt, 8, klo, khi);

    for (int64_t g0 = 0; g0 < G && khi > klo; g0 += ntile) {
      const int64_t ng = std::min(ntile, G - g0), ng16 = round_up(ng, 16);
      plan_tile(g, g0, ng, false, 0, tile);
      // Along K, A is the dy tile: dy itself when the tile is inside one image.
      const int64_t n = g0 / P;
      const bool dy_direct = (g0 + ng - 1) / P == n;
      const float* a = dy_direct ? dy + n * Cout * P + (g0 - n * P) : dyt;
      const int64_t lda = dy_direct ? P : ntile;
      if (!vec_cout && !dy_direct) gather_tile(dy, Cout, P, g0, ng, dyt, ntile);
      const int64_t ng2 = ceil_div(ng, 2);
      if (half && !vec_cout) bf16::pack_pairs_along_rows(a, Cout, ng, lda, ap, nt2);
      for (int64_t k0 = klo; k0 < khi; k0 += kRowsChunk) {
        const int64_t k1 = std::min(khi, k0 + kRowsChunk), kr = k1 - k0;
        if (half && vec_cout && tile.vec) {  // A straight into pairs: no float rows needed
          im2col_row_pairs(x, g, tile, k0, k1, ng, ap, nt2);
        } else {
          im2col(x, g, tile, k0, k1, cols, ntile);
          if (half && vec_cout) bf16::pack_pairs_along_rows(cols, kr, ng, ntile, ap, nt2);
        }
        if (vec_cout) {
          // dW^T rows [k0, k1) (+)= cols [kr, ng] * dy^T [ng, Cout]
          for (int64_t j = 0; j * kPanel < Cout; ++j) {
            const int64_t width = std::min(kPanel, Cout - j * kPanel);
            float* c = dwt + k0 * cout16 + j * kPanel;
            if (half) {
              bf16::gemm_panel(false, kr, width, ng2, ap, nt2,
                               dyTp + (j * G16 / 2 + g0 / 2) * kPanel, c, cout16, g0 > 0, nullptr);
            } else {
              gemm_panel<false>(kr, width, ng, cols, ntile, dyT + (j * G16 + g0) * kPanel, c,
                                cout16, g0 > 0, nullptr);
            }
          }
        } else {
          // dW [:, k0 : k1] (+)= dy tile [Cout, ng] * cols^T [ng, kr]
          const int64_t kr16 = round_up(kr, 16);
          for (int64_t k = 0; k < kr16; ++k) {
            float* row = cols + k * ntile;
            if (k >= kr) {
              zero_floats(row, ntile);
            } else if (ng < ng16) {
              zero_floats(row + ng, ng16 - ng);
            }
          }
          transpose_to_panels(cols, kr16, ng16, ntile, tr, ntile * kPanel);
          if (half) pack_panels(tr, ceil_div(kr, kPanel), ng, ntile * kPanel, bp, nt2 * kPanel);
          for (int64_t j = 0; j * kPanel < kr; ++j) {
            const int64_t width = std::min(kPanel, kr - j * kPanel);
            if (half) {
              bf16::gemm_panel(false, Cout, width, ng2, ap, nt2, bp + j * nt2 * kPanel,
                               dw + k0 + j * kPanel, K, g0 > 0, nullptr);
            } else {
              gemm_panel<false>(Cout, width, ng, a, lda, tr + j * ntile * kPanel,
                                dw + k0 + j * kPanel, K, g0 > 0, nullptr);
            }
          }
        }
      }
    }
    if (vec_cout) {
      // dW [o][k] = dW^T [k][o] for this thread's k: 16 x 16 blocks, a scalar edge.
      const int64_t kfull = klo + (khi - klo) / 16 * 16, ofull = Cout / 16 * 16;
      for (int64_t k = klo; k < kfull; k += 16) {
        for (int64_t o = 0; o < ofull; o += 16)
          transpose16(dwt + k * cout16 + o, cout16, dw + o * K + k, K);
      }
      for (int64_t k = klo; k < khi; ++k) {
        for (int64_t o = k < kfull ? ofull : 0; o < Cout; ++o) dw[o * K + k] = dwt[k * cout16 + o];
      }
    }
  }
  if (db) conv2d_backward_bias(dy, db, s);
}

// Each output channel's sum, in float vectors (each lane adds P/16 values) folded into double,
// so that the rounding error does not grow with N*P. Threads split the channels.
void conv2d_backward_bias(const float* dy, float* db, const Conv2dShape& s) {
  const int64_t N = s.N, Cout = s.Cout, P = s.P();
#pragma omp parallel for schedule(static)
  for (int64_t o = 0; o < Cout; ++o) {
    double sum = 0.0;
    for (int64_t n = 0; n < N; ++n) {
      const float* r = dy + (n * Cout + o) * P;
      simd::f32x16 acc = simd::zero();
      int64_t p = 0;
      for (; p + 16 <= P; p += 16) acc = simd::add(acc, simd::load(r + p));
      acc = simd::add(acc, simd::load_masked(simd::lanes(P - p), r + p));
      alignas(64) float lane[16];
      simd::store(lane, acc);
      for (float v : lane) sum += v;
    }
    db[o] = static_cast<float>(sum);
  }
}

}  // namespace dd
