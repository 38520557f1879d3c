// grid_sample's kernels for AVX2 + FMA: sample.cpp's AVX-512 steps at half the width (8 pixels,
// pairs of taps as 8-byte loads), and the pair scatter of the input gradient that both widths use.
// Without them a build for x86-64-v3 took the scalar loops, whose per-pixel tables cost more than
// the channel loop at 3 channels (forward 6.5 times the AVX-512 time; docs/BENCHMARKS.md
// section 10).
#include "core/kernels/grid_sample_tile.h"

#if DD_GRID_FMA_PAIRS
#include <immintrin.h>

#include <algorithm>

#include "core/kernels/simd.h"  // even8, odd8

namespace dd::kernels::grid_tile {

namespace {

// dst[0..1] += w[0..1] * d: one 8-byte load and store, unaligned-typed as load_two_pairs.
inline void add_pair(float* dst, const float* w, __m128 d) {
  const __m128 cur = _mm_castsi128_ps(_mm_loadu_si64(dst));
  const __m128 wv = _mm_castsi128_ps(_mm_loadu_si64(w));
  _mm_storeu_si64(dst, _mm_castps_si128(_mm_fmadd_ps(wv, d, cur)));
}

}  // namespace

// Pixels go in the order 0, 4, 8, .., 1, 5, 9, ..: in a smooth warp the blocks of consecutive
// pixels overlap by one float, and an 8-byte load that partially overlaps a store still in flight
// waits for it (store-to-load forwarding serves exact matches only); pixels 4 apart do not
// overlap. Measured on AVX-512: in pixel order this pass was 2.5 times slower on a smooth warp.
void input_grad_tile_pairs(const Tile& t, int64_t len, int64_t p0, int64_t c0, int64_t c1,
                           const float* dy_n, float* dx_n, int64_t HW, int64_t P, int64_t W) {
  constexpr int64_t kStride = 4;
  for (int64_t c = c0; c < c1; ++c) {
    const float* dyp = dy_n + c * P + p0;
    float* dxp = dx_n + c * HW;
    for (int64_t start = 0; start < kStride; ++start) {
      for (int64_t k = start; k < len; k += kStride) {
        const __m128 d = _mm_set1_ps(dyp[k]);
        add_pair(dxp + t.base[k], t.wt + 2 * k, d);
        add_pair(dxp + t.base[k] + W, t.wb + 2 * k, d);
      }
    }
  }
}

#if DD_GRID_AVX2

namespace {

constexpr int64_t kStep = 8;  // pixels per vector step

// All-ones words in the first n lanes (n clamped to [0, 8]).
inline __m256i first_lanes(int64_t n) {
  const __m256i lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
  return _mm256_cmpgt_epi32(_mm256_set1_epi32(static_cast<int>(std::clamp<int64_t>(n, 0, 8))),
                            lane);
}
// p[0 .. n) and zeros after; the masked load reads only the lanes it keeps.
inline __m256 load_first(const float* p, int64_t n) {
  return n >= kStep ? _mm256_loadu_ps(p) : _mm256_maskload_ps(p, first_lanes(n));
}
inline void store_first(float* p, int64_t n, __m256 v) {
  if (n >= kStep) {
    _mm256_storeu_ps(p, v);
  } else {
    _mm256_maskstore_ps(p, first_lanes(n), v);
  }
}

using simd::even8;
using simd::odd8;

// Stores the interleaving a0 b0 a1 b1 .. a7 b7 at dst[0 .. 2n) (n <= 8 pixels).
inline void store_pairs(float* dst, int64_t n, __m256 a, __m256 b) {
  const __m256 lo = _mm256_unpacklo_ps(a, b);  // a0 b0 a1 b1 | a4 b4 a5 b5
  const __m256 hi = _mm256_unpackhi_ps(a, b);  // a2 b2 a3 b3 | a6 b6 a7 b7
  store_first(dst, 2 * n, _mm256_permute2f128_ps(lo, hi, 0x20));
  store_first(dst + kStep, 2 * n - kStep, _mm256_permute2f128_ps(lo, hi, 0x31));
}

// x[idx[i]], x[idx[i] + 1] for 4 pixels, as 8 lanes.
inline __m256 load_pairs4(const float* xp, const int32_t* idx) {
  return _mm256_castpd_ps(load_four_pairs(xp, idx));
}

// The top and bottom pairs of 8 pixels k.. .
struct Blocks {
  __m256 top_lo, bot_lo, top_hi, bot_hi;  // pixels k..k+3 (lo), k+4..k+7 (hi)
};
inline Blocks load_blocks(const float* xp, const int32_t* idx, int64_t W) {
  return Blocks{load_pairs4(xp, idx), load_pairs4(xp + W, idx), load_pairs4(xp, idx + 4),
                load_pairs4(xp + W, idx + 4)};
}

struct AxisV {
  __m256i b;
  __m256 a0, a1, d0, d1;
};
// sample.cpp's axis_taps for 8 coordinates (size >= 2), lane for lane as its axis_taps16.
inline AxisV axis_taps8(__m256 g, int64_t size, bool border, bool align_corners) {
  const __m256 zero = _mm256_setzero_ps(), one = _mm256_set1_ps(1.f);
  __m256 s = _mm256_set1_ps(0.5f * static_cast<float>(align_corners ? size - 1 : size));
  __m256 pos = _mm256_sub_ps(_mm256_mul_ps(_mm256_add_ps(g, one), s),
                             _mm256_set1_ps(align_corners ? 0.f : 0.5f));
  if (border) {
    const __m256 hi = _mm256_set1_ps(static_cast<float>(size - 1));
    const __m256 lo_clip = _mm256_cmp_ps(pos, zero, _CMP_NGT_UQ);  // <= 0 or NaN
    pos = _mm256_blendv_ps(pos, zero, lo_clip);
    const __m256 hi_clip = _mm256_cmp_ps(pos, hi, _CMP_GE_OQ);
    pos = _mm256_blendv_ps(pos, hi, hi_clip);
    s = _mm256_andnot_ps(_mm256_or_ps(lo_clip, hi_clip), s);
  } else {
    // max returns its second operand for NaN: NaN becomes -2, as in the scalar code.
    pos = _mm256_max_ps(pos, _mm256_set1_ps(-2.f));
    pos = _mm256_min_ps(pos, _mm256_set1_ps(static_cast<float>(size) + 1.f));
  }
  const __m256 f = _mm256_floor_ps(pos);
  const __m256i i0 = _mm256_cvttps_epi32(f);
  const __m256 w0 = _mm256_sub_ps(_mm256_add_ps(f, one), pos), w1 = _mm256_sub_ps(pos, f);
  // The three cases with a tap inside (axis_taps16): 0 <= i0 <= size - 2, i0 = -1, i0 = size - 1.
  const __m256i last = _mm256_set1_epi32(static_cast<int32_t>(size - 1));
  const __m256 inside = _mm256_castsi256_ps(_mm256_and_si256(
      _mm256_cmpgt_epi32(i0, _mm256_set1_epi32(-1)), _mm256_cmpgt_epi32(last, i0)));
  const __m256 left = _mm256_castsi256_ps(_mm256_cmpeq_epi32(i0, _mm256_set1_epi32(-1)));
  const __m256 right = _mm256_castsi256_ps(_mm256_cmpeq_epi32(i0, last));
  const __m256 neg_s = _mm256_sub_ps(zero, s);
  AxisV a;
  a.b = _mm256_min_epi32(_mm256_max_epi32(i0, _mm256_setzero_si256()),
                         _mm256_set1_epi32(static_cast<int32_t>(size - 2)));
  a.a0 = _mm256_blendv_ps(_mm256_and_ps(inside, w0), w1, left);
  a.d0 = _mm256_blendv_ps(_mm256_and_ps(inside, neg_s), s, left);
  a.a1 = _mm256_blendv_ps(_mm256_and_ps(inside, w1), w0, right);
  a.d1 = _mm256_blendv_ps(_mm256_and_ps(inside, s), neg_s, right);
  return a;
}

}  // namespace

void compute_tile_avx2(const float* g, int64_t len, int64_t H, int64_t W, bool border,
                       bool align_corners, bool backward, Tile& t) {
  for (int64_t k = 0; k < len; k += kStep) {
    // Lanes past len read grid 0 (a valid position) and fill the tables to the step's end.
    const int64_t rem = len - k;
    const __m256 g_lo = load_first(g + 2 * k, 2 * rem);
    const __m256 g_hi = load_first(g + 2 * k + kStep, 2 * rem - kStep);
    const AxisV ax = axis_taps8(even8(g_lo, g_hi), W, border, align_corners);
    const AxisV ay = axis_taps8(odd8(g_lo, g_hi), H, border, align_corners);
    const __m256i base = _mm256_add_epi32(
        _mm256_mullo_epi32(ay.b, _mm256_set1_epi32(static_cast<int32_t>(W))), ax.b);
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(t.base + k), base);
    store_pairs(t.wt + 2 * k, kStep, _mm256_mul_ps(ay.a0, ax.a0), _mm256_mul_ps(ay.a0, ax.a1));
    store_pairs(t.wb + 2 * k, kStep, _mm256_mul_ps(ay.a1, ax.a0), _mm256_mul_ps(ay.a1, ax.a1));
    if (backward) {
      _mm256_storeu_ps(t.ax_a0 + k, ax.a0);
      _mm256_storeu_ps(t.ax_a1 + k, ax.a1);
      _mm256_storeu_ps(t.ax_d0 + k, ax.d0);
      _mm256_storeu_ps(t.ax_d1 + k, ax.d1);
      _mm256_storeu_ps(t.ay_a0 + k, ay.a0);
      _mm256_storeu_ps(t.ay_a1 + k, ay.a1);
      _mm256_storeu_ps(t.ay_d0 + k, ay.d0);
      _mm256_storeu_ps(t.ay_d1 + k, ay.d1);
    }
  }
}

void forward_tile_avx2(const Tile& t, int64_t len, int64_t p0, int64_t C, const float* x_n,
                       float* y_n, int64_t HW, int64_t P, int64_t W) {
  for (int64_t k = 0; k < len; k += kStep) {
    const __m256 wt_lo = _mm256_loadu_ps(t.wt + 2 * k), wt_hi = _mm256_loadu_ps(t.wt + 2 * k + 8);
    const __m256 wb_lo = _mm256_loadu_ps(t.wb + 2 * k), wb_hi = _mm256_loadu_ps(t.wb + 2 * k + 8);
    for (int64_t c = 0; c < C; ++c) {
      const Blocks v = load_blocks(x_n + c * HW, t.base + k, W);
      const __m256 lo = _mm256_fmadd_ps(wb_lo, v.bot_lo, _mm256_mul_ps(wt_lo, v.top_lo));
      const __m256 hi = _mm256_fmadd_ps(wb_hi, v.bot_hi, _mm256_mul_ps(wt_hi, v.top_hi));
      // hadd: pixels 0 1 4 5 | 2 3 6 7; the 64-bit permutation puts them in order.
      const __m256 sums = _mm256_hadd_ps(lo, hi);
      const __m256 y =
          _mm256_castpd_ps(_mm256_permute4x64_pd(_mm256_castps_pd(sums), _MM_SHUFFLE(3, 1, 2, 0)));
      store_first(y_n + c * P + p0 + k, len - k, y);
    }
  }
}

void grid_grad_tile_avx2(const Tile& t, int64_t len, int64_t p0, int64_t c0, int64_t c1,
                         const float* dy_n, const float* x_n, float* dg, int64_t HW, int64_t P,
                         int64_t W) {
  const __m256i dup_lo = _mm256_setr_epi32(0, 0, 1, 1, 2, 2, 3, 3);
  const __m256i dup_hi = _mm256_setr_epi32(4, 4, 5, 5, 6, 6, 7, 7);
  for (int64_t k = 0; k < len; k += kStep) {
    const int64_t rem = len - k;
    // Sums over channels of dy * (top pair, bottom pair), pixels k..k+3 (lo) and k+4.. (hi).
    __m256 st_lo = _mm256_setzero_ps(), sb_lo = st_lo, st_hi = st_lo, sb_hi = st_lo;
    for (int64_t c = c0; c < c1; ++c) {
      const __m256 d = load_first(dy_n + c * P + p0 + k, rem);  // 0 past len
      const __m256 d_lo = _mm256_permutevar8x32_ps(d, dup_lo);
      const __m256 d_hi = _mm256_permutevar8x32_ps(d, dup_hi);
      const Blocks v = load_blocks(x_n + c * HW, t.base + k, W);
      st_lo = _mm256_fmadd_ps(d_lo, v.top_lo, st_lo);
      sb_lo = _mm256_fmadd_ps(d_lo, v.bot_lo, sb_lo);
      st_hi = _mm256_fmadd_ps(d_hi, v.top_hi, st_hi);
      sb_hi = _mm256_fmadd_ps(d_hi, v.bot_hi, sb_hi);
    }
    // Per pixel: s00, s01 (top left, right), s10, s11 (bottom).
    const __m256 s00 = even8(st_lo, st_hi), s01 = odd8(st_lo, st_hi);
    const __m256 s10 = even8(sb_lo, sb_hi), s11 = odd8(sb_lo, sb_hi);
    const __m256 ax_a0 = _mm256_loadu_ps(t.ax_a0 + k), ax_a1 = _mm256_loadu_ps(t.ax_a1 + k);
    const __m256 ax_d0 = _mm256_loadu_ps(t.ax_d0 + k), ax_d1 = _mm256_loadu_ps(t.ax_d1 + k);
    const __m256 ay_a0 = _mm256_loadu_ps(t.ay_a0 + k), ay_a1 = _mm256_loadu_ps(t.ay_a1 + k);
    const __m256 ay_d0 = _mm256_loadu_ps(t.ay_d0 + k), ay_d1 = _mm256_loadu_ps(t.ay_d1 + k);
    const __m256 gx = _mm256_fmadd_ps(
        ay_a0, _mm256_fmadd_ps(ax_d0, s00, _mm256_mul_ps(ax_d1, s01)),
        _mm256_mul_ps(ay_a1, _mm256_fmadd_ps(ax_d0, s10, _mm256_mul_ps(ax_d1, s11))));
    const __m256 gy = _mm256_fmadd_ps(
        ay_d0, _mm256_fmadd_ps(ax_a0, s00, _mm256_mul_ps(ax_a1, s01)),
        _mm256_mul_ps(ay_d1, _mm256_fmadd_ps(ax_a0, s10, _mm256_mul_ps(ax_a1, s11))));
    store_pairs(dg + 2 * k, std::min(rem, kStep), gx, gy);
  }
}

#endif  // DD_GRID_AVX2

}  // namespace dd::kernels::grid_tile

#endif  // DD_GRID_FMA_PAIRS
