// Resampling kernels: see sample.h for the semantics and the threading scheme.
#include "core/kernels/sample.h"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <optional>

#include "core/kernels/grid_sample_tile.h"
#include "core/storage.h"

// Forced inlining of the small per-pixel helpers: left out of line, GCC returned axis_taps' struct
// through the stack and reloaded its floats in pairs, an 8-byte load of two 4-byte stores that
// stalls on store forwarding (the scalar forward was 3 times slower).
#if defined(__GNUC__)
#define DD_INLINE inline __attribute__((always_inline))
#else
#define DD_INLINE inline
#endif

#if defined(__AVX512F__)
#include <immintrin.h>
#define DD_SAMPLE_AVX512 1
#else
#define DD_SAMPLE_AVX512 0
#endif

namespace dd {
namespace kernels {

namespace testing {
namespace {
bool g_scalar_only = false;
}
void set_sample_scalar_only(bool on) {
  g_scalar_only = on;
}
}  // namespace testing

namespace {

// ---------------------------------------------------------------------------------------------
// grid_sample
//
// Each output pixel reads a 2x2 block of its plane: rows by, by + 1 and columns bx, bx + 1. The
// block is clamped into the image (bx in [0, W - 2]) so that all four reads are in bounds, and a
// tap of PyTorch's (floor(ix), floor(ix) + 1) that falls outside the image is given weight 0;
// when the clamp moved the block, the one inside tap lands on the other column of the block.
// With the four weights laid out per pixel as two pairs (top row, bottom row), each row of the
// block is one 8-byte load (x[b], x[b + 1]) in the forward and one 8-byte read-modify-write in
// the scatter of the backward: half the memory operations of four single taps.
// ---------------------------------------------------------------------------------------------

using grid_tile::kTile;
using grid_tile::Tile;

// PyTorch's unnormalisation (and border clip) of one coordinate g along an axis of `size` pixels.
// Returns the source position; *dpos = d(position)/d(g), 0 where the border clip is active.
DD_INLINE float source_position(float g, int64_t size, bool border, bool align_corners,
                                float* dpos) {
  float scale = 0.5f * static_cast<float>(align_corners ? size - 1 : size);
  float pos = (g + 1.f) * scale - (align_corners ? 0.f : 0.5f);
  if (border) {
    // As clip_coordinates_set_grad: the border itself counts as clipped (gradient 0).
    const float hi = static_cast<float>(size - 1);
    if (!(pos > 0.f)) {  // also catches NaN
      pos = 0.f;
      scale = 0.f;
    } else if (pos >= hi) {
      pos = hi;
      scale = 0.f;
    }
  } else {
    // Beyond one pixel outside, every tap has weight 0 anyway; clamping there changes no result
    // and keeps the conversion to an integer defined for huge or NaN coordinates.
    pos = std::min(std::max(pos, -2.f), static_cast<float>(size) + 1.f);
    if (std::isnan(pos)) pos = -2.f;
  }
  *dpos = scale;
  return pos;
}

// The two reads of one axis: positions b and b + 1 (b clamped to [0, size - 2]; b + 1 unused
// when size = 1) with weights a0, a1 and their derivatives d0, d1 w.r.t. the grid coordinate.
struct Axis {
  int32_t b;
  float a0, a1, d0, d1;
};
DD_INLINE Axis axis_taps(float g, int64_t size, bool border, bool align_corners) {
  float s;
  const float pos = source_position(g, size, border, align_corners, &s);
  const float f = std::floor(pos);
  const int32_t i0 = static_cast<int32_t>(f), i1 = i0 + 1;
  const float w0 = (f + 1.f) - pos, w1 = pos - f;  // PyTorch's: distance to the opposite tap
  const bool v0 = i0 >= 0 && i0 < size, v1 = i1 >= 0 && i1 < size;
  Axis a{std::min(std::max(i0, 0), static_cast<int32_t>(std::max<int64_t>(size - 2, 0))), 0.f, 0.f,
         0.f, 0.f};
  // Which of PyTorch's taps i0 (weight w0, derivative -s) and i1 (w1, +s) each read is.
  if (v0 && a.b == i0) {
    a.a0 = w0;
    a.d0 = -s;
  } else if (v1 && a.b == i1) {
    a.a0 = w1;
    a.d0 = s;
  }
  if (size >= 2 && v0 && a.b + 1 == i0) {
    a.a1 = w0;
    a.d1 = -s;
  } else if (size >= 2 && v1 && a.b + 1 == i1) {
    a.a1 = w1;
    a.d1 = s;
  }
  return a;
}

// Portable tables of pixels [0, len) from grid points g [len, 2]. Kept from GCC's SLP
// vectoriser for the same store-forwarding reason as DD_INLINE: it packed ax.a0, ax.a1 into a pair
// through the stack.
#if defined(__GNUC__) && !defined(__clang__)
__attribute__((optimize("no-tree-slp-vectorize")))
#endif
void compute_tile_scalar(const float* g, int64_t len, int64_t H, int64_t W, bool border,
                         bool align_corners, Tile& t) {
  for (int64_t k = 0; k < len; ++k) {
    const Axis ax = axis_taps(g[2 * k], W, border, align_corners);
    const Axis ay = axis_taps(g[2 * k + 1], H, border, align_corners);
    t.base[k] = ay.b * static_cast<int32_t>(W) + ax.b;
    t.wt[2 * k] = ay.a0 * ax.a0;
    t.wt[2 * k + 1] = ay.a0 * ax.a1;
    t.wb[2 * k] = ay.a1 * ax.a0;
    t.wb[2 * k + 1] = ay.a1 * ax.a1;
    t.ax_a0[k] = ax.a0;
    t.ax_a1[k] = ax.a1;
    t.ax_d0[k] = ax.d0;
    t.ax_d1[k] = ax.d1;
    t.ay_a0[k] = ay.a0;
    t.ay_a1[k] = ay.a1;
    t.ay_d0[k] = ay.d0;
    t.ay_d1[k] = ay.d1;
  }
}

// Portable forward of one tile: pixels p0 .. p0 + len of the image whose planes are x_n, y_n.
// cs, rs: offsets of the block's second column and second row (1 and W; 0 for a 1-pixel axis).
void forward_tile_scalar(const Tile& t, int64_t len, int64_t p0, int64_t C, const float* x_n,
                         float* y_n, int64_t HW, int64_t P, int64_t cs, int64_t rs) {
  for (int64_t c = 0; c < C; ++c) {
    const float* xp = x_n + c * HW;
    float* yp = y_n + c * P + p0;
    for (int64_t k = 0; k < len; ++k) {
      const float* q = xp + t.base[k];
      yp[k] = (t.wt[2 * k] * q[0] + t.wt[2 * k + 1] * q[cs]) +
              (t.wb[2 * k] * q[rs] + t.wb[2 * k + 1] * q[rs + cs]);
    }
  }
}

// Portable backward of one tile over channels [c0, c1): scatters into dx_n (if not null) and
// writes this channel range's grid gradient of the tile to dg [len, 2] (if not null).
void backward_tile_scalar(const Tile& t, int64_t len, int64_t p0, int64_t c0, int64_t c1,
                          const float* dy_n, const float* x_n, float* dx_n, float* dg, int64_t HW,
                          int64_t P, int64_t cs, int64_t rs) {
  for (int64_t k = 0; k < len; ++k) {
    const int64_t b = t.base[k];
    float s[4] = {0.f, 0.f, 0.f, 0.f};  // sum over channels of dy * x[tap]
    for (int64_t c = c0; c < c1; ++c) {
      const float d = dy_n[c * P + p0 + k];
      if (dg) {
        const float* q = x_n + c * HW + b;
        s[0] += d * q[0];
        s[1] += d * q[cs];
        s[2] += d * q[rs];
        s[3] += d * q[rs + cs];
      }
      if (dx_n) {
        float* q = dx_n + c * HW + b;
        q[0] += t.wt[2 * k] * d;
        q[cs] += t.wt[2 * k + 1] * d;
        q[rs] += t.wb[2 * k] * d;
        q[rs + cs] += t.wb[2 * k + 1] * d;
      }
    }
    if (dg) {
      // s = (top-left, top-right, bottom-left, bottom-right).
      dg[2 * k] = t.ay_a0[k] * (t.ax_d0[k] * s[0] + t.ax_d1[k] * s[1]) +
                  t.ay_a1[k] * (t.ax_d0[k] * s[2] + t.ax_d1[k] * s[3]);
      dg[2 * k + 1] = t.ay_d0[k] * (t.ax_a0[k] * s[0] + t.ax_a1[k] * s[1]) +
                      t.ay_d1[k] * (t.ax_a0[k] * s[2] + t.ax_a1[k] * s[3]);
    }
  }
}

#if DD_SAMPLE_AVX512
// GCC 12 warns "may be used uninitialized" inside its own AVX-512 intrinsics (their
// _mm512_undefined_ps() placeholder, GCC bug 105593); the warning says nothing about this code.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif
// ---- the same three steps, 16 pixels at a time (requires H >= 2 and W >= 2) ----

inline __mmask16 first_n(int64_t n) {  // mask of the first min(n, 16) lanes
  return n >= 16 ? __mmask16(0xFFFF) : static_cast<__mmask16>((1u << std::max<int64_t>(n, 0)) - 1);
}

struct Perm {
  __m512i even, odd;       // lanes 0, 2, .. 30 / 1, 3, .. 31 of two registers
  __m512i ilv_lo, ilv_hi;  // interleave a and b: a0 b0 a1 b1 .. a7 b7 / a8 b8 .. a15 b15
  __m512i dup_lo, dup_hi;  // each of lanes 0..7 (8..15) twice
  Perm() {
    alignas(64) int32_t e[16], o[16], il[16], ih[16], dl[16], dh[16];
    for (int i = 0; i < 16; ++i) {
      e[i] = 2 * i;
      o[i] = 2 * i + 1;
      il[i] = (i % 2 ? 16 : 0) + i / 2;
      ih[i] = (i % 2 ? 16 : 0) + 8 + i / 2;
      dl[i] = i / 2;
      dh[i] = 8 + i / 2;
    }
    even = _mm512_load_si512(e);
    odd = _mm512_load_si512(o);
    ilv_lo = _mm512_load_si512(il);
    ilv_hi = _mm512_load_si512(ih);
    dup_lo = _mm512_load_si512(dl);
    dup_hi = _mm512_load_si512(dh);
  }
};

// Sum of the lane pairs of (lo, hi): pixel k's value from its two interleaved lanes.
inline __m512 pair_sums(const Perm& pm, __m512 lo, __m512 hi) {
  return _mm512_add_ps(_mm512_permutex2var_ps(lo, pm.even, hi),
                       _mm512_permutex2var_ps(lo, pm.odd, hi));
}

struct AxisV {
  __m512i b;
  __m512 a0, a1, d0, d1;
};
// axis_taps for 16 coordinates (size >= 2).
inline AxisV axis_taps16(__m512 g, int64_t size, bool border, bool align_corners) {
  const __m512 zero = _mm512_setzero_ps(), one = _mm512_set1_ps(1.f);
  __m512 s = _mm512_set1_ps(0.5f * static_cast<float>(align_corners ? size - 1 : size));
  __m512 pos = _mm512_sub_ps(_mm512_mul_ps(_mm512_add_ps(g, one), s),
                             _mm512_set1_ps(align_corners ? 0.f : 0.5f));
  if (border) {
    const __m512 hi = _mm512_set1_ps(static_cast<float>(size - 1));
    const __mmask16 lo_clip = _mm512_cmp_ps_mask(pos, zero, _CMP_NGT_UQ);  // <= 0 or NaN
    pos = _mm512_mask_blend_ps(lo_clip, pos, zero);
    const __mmask16 hi_clip = _mm512_cmp_ps_mask(pos, hi, _CMP_GE_OQ);
    pos = _mm512_mask_blend_ps(hi_clip, pos, hi);
    s = _mm512_maskz_mov_ps(static_cast<__mmask16>(~(lo_clip | hi_clip)), s);
  } else {
    // max returns its second operand for NaN: NaN becomes -2, as in the scalar code.
    pos = _mm512_max_ps(pos, _mm512_set1_ps(-2.f));
    pos = _mm512_min_ps(pos, _mm512_set1_ps(static_cast<float>(size) + 1.f));
  }
  const __m512 f = _mm512_roundscale_ps(pos, _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC);
  const __m512i i0 = _mm512_cvttps_epi32(f);
  const __m512 w0 = _mm512_sub_ps(_mm512_add_ps(f, one), pos), w1 = _mm512_sub_ps(pos, f);
  // With size >= 2 the clamp b = clamp(i0, 0, size - 2) leaves three cases with a tap inside:
  // inside (0 <= i0 <= size - 2): reads b, b + 1 are taps i0, i1; i0 = -1: read b = 0 is tap i1;
  // i0 = size - 1: read b + 1 = size - 1 is tap i0. Anything else is wholly outside.
  const __mmask16 inside = _mm512_cmple_epu32_mask(i0, _mm512_set1_epi32(int32_t(size - 2)));
  const __mmask16 left = _mm512_cmpeq_epi32_mask(i0, _mm512_set1_epi32(-1));
  const __mmask16 right = _mm512_cmpeq_epi32_mask(i0, _mm512_set1_epi32(int32_t(size - 1)));
  const __m512 neg_s = _mm512_sub_ps(zero, s);
  AxisV a;
  a.b = _mm512_min_epi32(_mm512_max_epi32(i0, _mm512_setzero_si512()),
                         _mm512_set1_epi32(int32_t(size - 2)));
  a.a0 = _mm512_mask_mov_ps(_mm512_maskz_mov_ps(inside, w0), left, w1);
  a.d0 = _mm512_mask_mov_ps(_mm512_maskz_mov_ps(inside, neg_s), left, s);
  a.a1 = _mm512_mask_mov_ps(_mm512_maskz_mov_ps(inside, w1), right, w0);
  a.d1 = _mm512_mask_mov_ps(_mm512_maskz_mov_ps(inside, s), right, neg_s);
  return a;
}

// Stores the interleaving of (a, b) at dst[0 .. 32).
inline void store_pairs(const Perm& pm, float* dst, __m512 a, __m512 b) {
  _mm512_storeu_ps(dst, _mm512_permutex2var_ps(a, pm.ilv_lo, b));
  _mm512_storeu_ps(dst + 16, _mm512_permutex2var_ps(a, pm.ilv_hi, b));
}

void compute_tile_avx512(const Perm& pm, const float* g, int64_t len, int64_t H, int64_t W,
                         bool border, bool align_corners, bool backward, Tile& t) {
  for (int64_t k = 0; k < len; k += 16) {
    // Lanes past len read grid 0 (a valid position); their results are never used.
    const int64_t rem = len - k;
    const __m512 g_lo = _mm512_maskz_loadu_ps(first_n(2 * rem), g + 2 * k);
    const __m512 g_hi = _mm512_maskz_loadu_ps(first_n(2 * rem - 16), g + 2 * k + 16);
    const AxisV ax =
        axis_taps16(_mm512_permutex2var_ps(g_lo, pm.even, g_hi), W, border, align_corners);
    const AxisV ay =
        axis_taps16(_mm512_permutex2var_ps(g_lo, pm.odd, g_hi), H, border, align_corners);
    const __m512i base = _mm512_add_epi32(
        _mm512_mullo_epi32(ay.b, _mm512_set1_epi32(static_cast<int32_t>(W))), ax.b);
    _mm512_storeu_si512(t.base + k, base);
    store_pairs(pm, t.wt + 2 * k, _mm512_mul_ps(ay.a0, ax.a0), _mm512_mul_ps(ay.a0, ax.a1));
    store_pairs(pm, t.wb + 2 * k, _mm512_mul_ps(ay.a1, ax.a0), _mm512_mul_ps(ay.a1, ax.a1));
    if (backward) {
      _mm512_storeu_ps(t.ax_a0 + k, ax.a0);
      _mm512_storeu_ps(t.ax_a1 + k, ax.a1);
      _mm512_storeu_ps(t.ax_d0 + k, ax.d0);
      _mm512_storeu_ps(t.ax_d1 + k, ax.d1);
      _mm512_storeu_ps(t.ay_a0 + k, ay.a0);
      _mm512_storeu_ps(t.ay_a1 + k, ay.a1);
      _mm512_storeu_ps(t.ay_d0 + k, ay.d0);
      _mm512_storeu_ps(t.ay_d1 + k, ay.d1);
    }
  }
}

// x[idx[i]], x[idx[i] + 1] for 8 pixels, as 16 lanes (grid_sample_tile.h: eight 8-byte loads).
inline __m512 load_pairs8(const float* xp, const int32_t* idx) {
  const __m256d lo = grid_tile::load_four_pairs(xp, idx),
                hi = grid_tile::load_four_pairs(xp, idx + 4);
  return _mm512_castpd_ps(_mm512_insertf64x4(_mm512_castpd256_pd512(lo), hi, 1));
}

// The top and bottom pairs of 16 pixels k.. (lanes past the tile's len read valid blocks).
struct Blocks {
  __m512 top_lo, bot_lo, top_hi, bot_hi;  // pixels k..k+7 (lo), k+8..k+15 (hi)
};
inline Blocks load_blocks(const float* xp, const int32_t* idx, int64_t W) {
  return Blocks{load_pairs8(xp, idx), load_pairs8(xp + W, idx), load_pairs8(xp, idx + 8),
                load_pairs8(xp + W, idx + 8)};
}

void forward_tile_avx512(const Perm& pm, const Tile& t, int64_t len, int64_t p0, int64_t C,
                         const float* x_n, float* y_n, int64_t HW, int64_t P, int64_t W) {
  for (int64_t k = 0; k < len; k += 16) {
    const __mmask16 m = first_n(len - k);
    const __m512 wt_lo = _mm512_loadu_ps(t.wt + 2 * k), wt_hi = _mm512_loadu_ps(t.wt + 2 * k + 16);
    const __m512 wb_lo = _mm512_loadu_ps(t.wb + 2 * k), wb_hi = _mm512_loadu_ps(t.wb + 2 * k + 16);
    for (int64_t c = 0; c < C; ++c) {
      const Blocks v = load_blocks(x_n + c * HW, t.base + k, W);
      const __m512 lo = _mm512_fmadd_ps(wb_lo, v.bot_lo, _mm512_mul_ps(wt_lo, v.top_lo));
      const __m512 hi = _mm512_fmadd_ps(wb_hi, v.bot_hi, _mm512_mul_ps(wt_hi, v.top_hi));
      _mm512_mask_storeu_ps(y_n + c * P + p0 + k, m, pair_sums(pm, lo, hi));
    }
  }
}

// Grid gradient of one tile over channels [c0, c1), written to dg [len, 2].
void grid_grad_tile_avx512(const Perm& pm, const Tile& t, int64_t len, int64_t p0, int64_t c0,
                           int64_t c1, const float* dy_n, const float* x_n, float* dg, int64_t HW,
                           int64_t P, int64_t W) {
  for (int64_t k = 0; k < len; k += 16) {
    const int64_t rem = len - k;
    const __mmask16 m = first_n(rem);
    // Sums over channels of dy * (top pair, bottom pair), pixels k..k+7 (lo) and k+8.. (hi).
    __m512 st_lo = _mm512_setzero_ps(), sb_lo = st_lo, st_hi = st_lo, sb_hi = st_lo;
    for (int64_t c = c0; c < c1; ++c) {
      const __m512 d = _mm512_maskz_loadu_ps(m, dy_n + c * P + p0 + k);  // 0 past len
      const __m512 d_lo = _mm512_permutexvar_ps(pm.dup_lo, d);
      const __m512 d_hi = _mm512_permutexvar_ps(pm.dup_hi, d);
      const Blocks v = load_blocks(x_n + c * HW, t.base + k, W);
      st_lo = _mm512_fmadd_ps(d_lo, v.top_lo, st_lo);
      sb_lo = _mm512_fmadd_ps(d_lo, v.bot_lo, sb_lo);
      st_hi = _mm512_fmadd_ps(d_hi, v.top_hi, st_hi);
      sb_hi = _mm512_fmadd_ps(d_hi, v.bot_hi, sb_hi);
    }
    // Per pixel: s00, s01 (top left, right), s10, s11 (bottom).
    const __m512 s00 = _mm512_permutex2var_ps(st_lo, pm.even, st_hi);
    const __m512 s01 = _mm512_permutex2var_ps(st_lo, pm.odd, st_hi);
    const __m512 s10 = _mm512_permutex2var_ps(sb_lo, pm.even, sb_hi);
    const __m512 s11 = _mm512_permutex2var_ps(sb_lo, pm.odd, sb_hi);
    const __m512 ax_a0 = _mm512_loadu_ps(t.ax_a0 + k), ax_a1 = _mm512_loadu_ps(t.ax_a1 + k);
    const __m512 ax_d0 = _mm512_loadu_ps(t.ax_d0 + k), ax_d1 = _mm512_loadu_ps(t.ax_d1 + k);
    const __m512 ay_a0 = _mm512_loadu_ps(t.ay_a0 + k), ay_a1 = _mm512_loadu_ps(t.ay_a1 + k);
    const __m512 ay_d0 = _mm512_loadu_ps(t.ay_d0 + k), ay_d1 = _mm512_loadu_ps(t.ay_d1 + k);
    const __m512 gx = _mm512_fmadd_ps(
        ay_a0, _mm512_fmadd_ps(ax_d0, s00, _mm512_mul_ps(ax_d1, s01)),
        _mm512_mul_ps(ay_a1, _mm512_fmadd_ps(ax_d0, s10, _mm512_mul_ps(ax_d1, s11))));
    const __m512 gy = _mm512_fmadd_ps(
        ay_d0, _mm512_fmadd_ps(ax_a0, s00, _mm512_mul_ps(ax_a1, s01)),
        _mm512_mul_ps(ay_d1, _mm512_fmadd_ps(ax_a0, s10, _mm512_mul_ps(ax_a1, s11))));
    float* out = dg + 2 * k;
    _mm512_mask_storeu_ps(out, first_n(2 * rem), _mm512_permutex2var_ps(gx, pm.ilv_lo, gy));
    _mm512_mask_storeu_ps(out + 16, first_n(2 * rem - 16),
                          _mm512_permutex2var_ps(gx, pm.ilv_hi, gy));
  }
}

#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic pop
#endif
#endif  // DD_SAMPLE_AVX512

// One problem's geometry and the path it takes: the vector kernels need 2x2 blocks (H, W >= 2).
struct GridProblem {
  int64_t C, H, W, HW, P;
  bool border, align_corners, simd;
};

void compute_tile(const GridProblem& q, const float* g, int64_t len, bool backward, Tile& t) {
#if DD_SAMPLE_AVX512
  if (q.simd) {
    static const Perm pm;
    compute_tile_avx512(pm, g, len, q.H, q.W, q.border, q.align_corners, backward, t);
    return;
  }
#elif DD_GRID_AVX2
  if (q.simd) {
    grid_tile::compute_tile_avx2(g, len, q.H, q.W, q.border, q.align_corners, backward, t);
    return;
  }
#endif
  (void)backward;  // the scalar tables are always complete
  compute_tile_scalar(g, len, q.H, q.W, q.border, q.align_corners, t);
}

void forward_tile(const GridProblem& q, const Tile& t, int64_t len, int64_t p0, const float* x_n,
                  float* y_n) {
#if DD_SAMPLE_AVX512
  if (q.simd) {
    static const Perm pm;
    forward_tile_avx512(pm, t, len, p0, q.C, x_n, y_n, q.HW, q.P, q.W);
    return;
  }
#elif DD_GRID_AVX2
  if (q.simd) {
    grid_tile::forward_tile_avx2(t, len, p0, q.C, x_n, y_n, q.HW, q.P, q.W);
    return;
  }
#endif
  forward_tile_scalar(t, len, p0, q.C, x_n, y_n, q.HW, q.P, q.W >= 2 ? 1 : 0, q.H >= 2 ? q.W : 0);
}

void backward_tile(const GridProblem& q, const Tile& t, int64_t len, int64_t p0, int64_t c0,
                   int64_t c1, const float* dy_n, const float* x_n, float* dx_n, float* dg) {
#if DD_SAMPLE_AVX512
  if (q.simd) {
    static const Perm pm;
    if (dg) grid_grad_tile_avx512(pm, t, len, p0, c0, c1, dy_n, x_n, dg, q.HW, q.P, q.W);
    if (dx_n) grid_tile::input_grad_tile_pairs(t, len, p0, c0, c1, dy_n, dx_n, q.HW, q.P, q.W);
    return;
  }
#elif DD_GRID_AVX2
  if (q.simd) {
    if (dg) grid_tile::grid_grad_tile_avx2(t, len, p0, c0, c1, dy_n, x_n, dg, q.HW, q.P, q.W);
    if (dx_n) grid_tile::input_grad_tile_pairs(t, len, p0, c0, c1, dy_n, dx_n, q.HW, q.P, q.W);
    return;
  }
#endif
  backward_tile_scalar(t, len, p0, c0, c1, dy_n, x_n, dx_n, dg, q.HW, q.P, q.W >= 2 ? 1 : 0,
                       q.H >= 2 ? q.W : 0);
}

GridProblem grid_problem(int64_t C, int64_t H, int64_t W, int64_t Ho, int64_t Wo, bool border,
                         bool align_corners) {
  return GridProblem{
      C,
      H,
      W,
      H * W,
      Ho * Wo,
      border,
      align_corners,
      (DD_SAMPLE_AVX512 || DD_GRID_AVX2) && H >= 2 && W >= 2 && !testing::g_scalar_only};
}

// ---------------------------------------------------------------------------------------------
// upsample_bilinear2d
// ---------------------------------------------------------------------------------------------

// Source taps i0, i1 and weights l0, l1 of output index `dst` along an axis (PyTorch's
// area_pixel_compute_scale / area_pixel_compute_source_index / compute_source_index_and_lambda).
// The source position is computed in double as PyTorch 1.13's CPU kernel does: in float,
// align_corners at 64x208 -> 128x416 differs from it by 4e-5 (the rounding of i * 207 / 415).
struct Lerp {
  int64_t i0, i1;
  float l0, l1;
};
inline Lerp lerp_of(int64_t dst, int64_t in, int64_t out, bool align_corners) {
  double src;
  if (align_corners) {
    const double scale = out > 1 ? static_cast<double>(in - 1) / static_cast<double>(out - 1) : 0.0;
    src = scale * static_cast<double>(dst);
  } else {
    const double scale = static_cast<double>(in) / static_cast<double>(out);
    src = std::max(scale * (static_cast<double>(dst) + 0.5) - 0.5, 0.0);
  }
  Lerp r;
  r.i0 = std::min(static_cast<int64_t>(src), in - 1);
  r.i1 = r.i0 + (r.i0 < in - 1 ? 1 : 0);
  r.l1 = static_cast<float>(std::min(std::max(src - static_cast<double>(r.i0), 0.0), 1.0));
  r.l0 = 1.f - r.l1;
  return r;
}

// Column tables of the output width: taps c0, c1 and weights l0, l1, carved from a scratch block.
struct Columns {
  int32_t* c0;
  int32_t* c1;
  float* l0;
  float* l1;
};
inline Columns make_columns(float* mem, int64_t W, int64_t Wo, bool align_corners) {
  Columns c{reinterpret_cast<int32_t*>(mem), reinterpret_cast<int32_t*>(mem + Wo), mem + 2 * Wo,
            mem + 3 * Wo};
  for (int64_t j = 0; j < Wo; ++j) {
    const Lerp l = lerp_of(j, W, Wo, align_corners);
    c.c0[j] = static_cast<int32_t>(l.i0);
    c.c1[j] = static_cast<int32_t>(l.i1);
    c.l0[j] = l.l0;
    c.l1[j] = l.l1;
  }
  return c;
}

}  // namespace

void grid_sample_forward(const float* x, const float* grid, float* y, int64_t N, int64_t C,
                         int64_t H, int64_t W, int64_t Ho, int64_t Wo, bool border,
                         bool align_corners) {
  const GridProblem q = grid_problem(C, H, W, Ho, Wo, border, align_corners);
  const int64_t tiles = (q.P + kTile - 1) / kTile;
  // Jobs are (image, tile): every output is written by one job, and at batch 1 the tiles of the
  // one image are shared between the threads.
#pragma omp parallel for schedule(static)
  for (int64_t job = 0; job < N * tiles; ++job) {
    const int64_t n = job / tiles, p0 = (job % tiles) * kTile, len = std::min(kTile, q.P - p0);
    Tile t;
    compute_tile(q, grid + (n * q.P + p0) * 2, len, false, t);
    forward_tile(q, t, len, p0, x + n * C * q.HW, y + n * C * q.P);
  }
}

void grid_sample_backward(const float* dy, const float* x, const float* grid, float* dx,
                          float* dgrid, int64_t N, int64_t C, int64_t H, int64_t W, int64_t Ho,
                          int64_t Wo, bool border, bool align_corners) {
  if (!dx && !dgrid) return;
  const GridProblem q = grid_problem(C, H, W, Ho, Wo, border, align_corners);
  const int64_t P = q.P, HW = q.HW;
  const int64_t tiles = (P + kTile - 1) / kTile, jobs = N * tiles;
  // How the work is split so that the scatter into dx cannot race:
  //  kImages:   (image, tile) jobs in contiguous ranges that cover whole images (batch divisible
  //             by the thread count), or any ranges when dx is not needed.
  //  kChannels: every thread takes all tiles for its own channels, so it owns its dx planes;
  //             the grid gradient sums over channels, so threads 1.. write partial grid
  //             gradients to private buffers (N*Ho*Wo*2 floats, small) added up at the end.
  //             Chosen for many channels (the cost volume's 64 at batch 1).
  //  kPrivateDx: (image, tile) jobs split evenly, threads 1.. scatter into private zeroed copies
  //             of dx summed at the end. For few channels at batch 1 (the image warp, C = 3),
  //             where splitting channels would leave the cores unbalanced 2:1.
  enum Split { kImages, kChannels, kPrivateDx };
  std::optional<Scratch> scratch;
#pragma omp parallel
  {
    const int64_t nt = omp_get_num_threads(), t = omp_get_thread_num();
    const Split split = (!dx || N % nt == 0) ? kImages : (C >= 4 * nt ? kChannels : kPrivateDx);
    const int64_t priv =
        split == kPrivateDx ? N * C * HW : (split == kChannels && dgrid ? N * P * 2 : 0);
#pragma omp single
    if (priv > 0) scratch.emplace((nt - 1) * priv);  // the implied barrier publishes it
    float* my_dx = dx;
    float* my_dg = dgrid;
    if (t > 0 && priv > 0) {
      float* mine = scratch->data() + (t - 1) * priv;
      if (split == kPrivateDx) {
        std::memset(mine, 0, sizeof(float) * priv);
        my_dx = mine;
      } else {
        my_dg = mine;  // fully overwritten: each thread visits every pixel
      }
    }
    int64_t j0 = 0, j1 = jobs, c0 = 0, c1 = C;
    if (split == kChannels) {
      c0 = t * C / nt;
      c1 = (t + 1) * C / nt;
    } else {
      j0 = t * jobs / nt;
      j1 = (t + 1) * jobs / nt;
    }
    Tile tile;
    for (int64_t job = j0; job < j1; ++job) {
      const int64_t n = job / tiles, p0 = (job % tiles) * kTile, len = std::min(kTile, P - p0);
      compute_tile(q, grid + (n * P + p0) * 2, len, true, tile);
      backward_tile(q, tile, len, p0, c0, c1, dy + n * C * P, x + n * C * HW,
                    my_dx ? my_dx + n * C * HW : nullptr,
                    my_dg ? my_dg + (n * P + p0) * 2 : nullptr);
    }
    if (priv > 0) {
      // Sum the private buffers of threads 1.. into the real output, split by element.
#pragma omp barrier
      float* out = split == kPrivateDx ? dx : dgrid;
      const int64_t e0 = t * priv / nt, e1 = (t + 1) * priv / nt;
      for (int64_t u = 1; u < nt; ++u) {
        const float* part = scratch->data() + (u - 1) * priv;
        for (int64_t e = e0; e < e1; ++e) out[e] += part[e];
      }
    }
  }
}

void upsample_nearest2d_forward(const float* x, float* y, int64_t N, int64_t C, int64_t H,
                                int64_t W, int64_t s) {
  const int64_t Wo = W * s, rows = N * C * H;
  // One job per input row: it fills the first of its s output rows, then copies it s - 1 times.
  // Input row r (plane, h) feeds output rows r * s .. r * s + s - 1.
#pragma omp parallel for schedule(static)
  for (int64_t r = 0; r < rows; ++r) {
    const float* xr = x + r * W;
    float* yr = y + r * s * Wo;
    if (s == 2) {
      for (int64_t j = 0; j < W; ++j) yr[2 * j] = yr[2 * j + 1] = xr[j];
    } else {
      for (int64_t j = 0; j < W; ++j) {
        for (int64_t b = 0; b < s; ++b) yr[j * s + b] = xr[j];
      }
    }
    for (int64_t a = 1; a < s; ++a) std::memcpy(yr + a * Wo, yr, sizeof(float) * Wo);
  }
}

void upsample_nearest2d_backward(const float* dy, float* dx, int64_t N, int64_t C, int64_t H,
                                 int64_t W, int64_t s) {
  const int64_t Wo = W * s, rows = N * C * H;
  // One job per input row: it reads its s x s blocks (a gather, so no races).
#pragma omp parallel for schedule(static)
  for (int64_t r = 0; r < rows; ++r) {
    float* dxr = dx + r * W;
    const float* d0 = dy + r * s * Wo;
    if (s == 2) {
      const float* d1 = d0 + Wo;
      for (int64_t j = 0; j < W; ++j) {
        dxr[j] = (d0[2 * j] + d0[2 * j + 1]) + (d1[2 * j] + d1[2 * j + 1]);
      }
    } else {
      for (int64_t j = 0; j < W; ++j) {
        float acc = 0.f;
        for (int64_t a = 0; a < s; ++a) {
          for (int64_t b = 0; b < s; ++b) acc += d0[a * Wo + j * s + b];
        }
        dxr[j] = acc;
      }
    }
  }
}

void upsample_bilinear2d_forward(const float* x, float* y, int64_t N, int64_t C, int64_t H,
                                 int64_t W, int64_t Ho, int64_t Wo, bool align_corners) {
  Scratch mem(4 * Wo);
  const Columns col = make_columns(mem.data(), W, Wo, align_corners);
  // One job per output row.
#pragma omp parallel for schedule(static)
  for (int64_t job = 0; job < N * C * Ho; ++job) {
    const int64_t plane = job / Ho;
    const Lerp r = lerp_of(job % Ho, H, Ho, align_corners);
    const float* r0 = x + (plane * H + r.i0) * W;
    const float* r1 = x + (plane * H + r.i1) * W;
    float* yr = y + job * Wo;
    for (int64_t j = 0; j < Wo; ++j) {
      const int32_t a = col.c0[j], b = col.c1[j];
      yr[j] = r.l0 * (col.l0[j] * r0[a] + col.l1[j] * r0[b]) +
              r.l1 * (col.l0[j] * r1[a] + col.l1[j] * r1[b]);
    }
  }
}

void upsample_bilinear2d_backward(const float* dy, float* dx, int64_t N, int64_t C, int64_t H,
                                  int64_t W, int64_t Ho, int64_t Wo, bool align_corners) {
  // The forward reads input rows h0(i), h1(i) for output row i, both non-decreasing in i, so the
  // output rows that read one input row form a contiguous range [lo, hi]. The backward is then a
  // gather over input rows: input row r sums the dy rows of its range (weighted by the row
  // weight each gives r), and scatters that one summed row across its columns. Threads take
  // disjoint input rows, so nothing races.
  const int nt = omp_get_max_threads();
  Scratch mem(4 * Wo + 4 * Ho + 2 * H + static_cast<int64_t>(nt) * Wo);
  const Columns col = make_columns(mem.data(), W, Wo, align_corners);
  int32_t* h0 = reinterpret_cast<int32_t*>(mem.data() + 4 * Wo);
  int32_t* h1 = h0 + Ho;
  float* lh0 = mem.data() + 4 * Wo + 2 * Ho;
  float* lh1 = lh0 + Ho;
  int32_t* lo = reinterpret_cast<int32_t*>(mem.data() + 4 * Wo + 4 * Ho);
  int32_t* hi = lo + H;
  float* tmp_all = mem.data() + 4 * Wo + 4 * Ho + 2 * H;
  for (int64_t r = 0; r < H; ++r) {
    lo[r] = static_cast<int32_t>(Ho);
    hi[r] = -1;
  }
  for (int64_t i = 0; i < Ho; ++i) {
    const Lerp l = lerp_of(i, H, Ho, align_corners);
    h0[i] = static_cast<int32_t>(l.i0);
    h1[i] = static_cast<int32_t>(l.i1);
    lh0[i] = l.l0;
    lh1[i] = l.l1;
    for (int64_t r : {l.i0, l.i1}) {
      lo[r] = std::min(lo[r], static_cast<int32_t>(i));
      hi[r] = std::max(hi[r], static_cast<int32_t>(i));
    }
  }
#pragma omp parallel num_threads(nt)
  {
    float* tmp = tmp_all + static_cast<int64_t>(omp_get_thread_num()) * Wo;
#pragma omp for schedule(static)
    for (int64_t job = 0; job < N * C * H; ++job) {
      const int64_t plane = job / H, r = job % H;
      float* dxr = dx + job * W;
      std::memset(dxr, 0, sizeof(float) * W);
      if (lo[r] > hi[r]) continue;  // no output row reads this input row (downsampling)
      std::memset(tmp, 0, sizeof(float) * Wo);
      for (int64_t i = lo[r]; i <= hi[r]; ++i) {
        const float wr = (h0[i] == r ? lh0[i] : 0.f) + (h1[i] == r ? lh1[i] : 0.f);
        const float* dyr = dy + (plane * Ho + i) * Wo;
        for (int64_t j = 0; j < Wo; ++j) tmp[j] += wr * dyr[j];
      }
      for (int64_t j = 0; j < Wo; ++j) {
        dxr[col.c0[j]] += col.l0[j] * tmp[j];
        dxr[col.c1[j]] += col.l1[j] * tmp[j];
      }
    }
  }
}

}  // namespace kernels
}  // namespace dd
