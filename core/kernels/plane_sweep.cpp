// Plane-sweep cost volume kernels: see plane_sweep.h for the semantics and why they are fast.
#include "core/kernels/plane_sweep.h"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstring>

#include "core/kernels/exp.h"  // select_bits
#include "core/storage.h"

#if defined(__AVX512F__)
#include <immintrin.h>
#define DD_SWEEP_AVX512 1
#else
#define DD_SWEEP_AVX512 0
#endif

namespace dd {
namespace kernels {

namespace testing {
namespace {
bool g_scalar_only = false;
}
void set_plane_sweep_scalar_only(bool on) {
  g_scalar_only = on;
}
}  // namespace testing

namespace {

constexpr int64_t kLanes = 16;  // floats in an AVX-512 vector
constexpr int64_t kPix = 16;    // pixels of a row per task: their targets (16 x Cp) stay in L1

// Channels rounded up to whole vectors: every channel-last row is then 64-byte aligned.
inline int64_t padded_channels(int64_t C) {
  return (C + kLanes - 1) / kLanes * kLanes;
}

// The bilinear taps of the kPix voxels of one task and plane: per voxel the pixel offsets
// (y * W + x) of top-left, top-right, bottom-left, bottom-right and their weights. A tap outside
// the image gets offset 0 and weight 0: the zeros padding of grid_sample without a branch in the
// channel loop. Computed for 16 voxels together (vectorised on AVX-512: one voxel at a time, the
// clamps, floors and tests cost about as much as the channel loop at C = 64).
struct TapTable {
  alignas(64) int32_t o[4][kPix];
  alignas(64) float w[4][kPix];
};

// The taps of voxel i at position (x, y) in pixels.
inline void taps_at(float x, float y, int64_t H, int64_t W, TapTable& t, int64_t i) {
  // Beyond one pixel outside every tap has weight 0 anyway; clamping there changes no result and
  // keeps the conversion to an integer defined for huge or NaN positions (points behind the camera
  // project anywhere).
  x = std::isnan(x) ? -2.f : std::min(std::max(x, -2.f), static_cast<float>(W) + 1.f);
  y = std::isnan(y) ? -2.f : std::min(std::max(y, -2.f), static_cast<float>(H) + 1.f);
  const float fx = std::floor(x), fy = std::floor(y);
  const int32_t x0 = static_cast<int32_t>(fx), y0 = static_cast<int32_t>(fy);
  // PyTorch's weights: each tap is weighted by the distance to the opposite one.
  const float ax0 = (fx + 1.f) - x, ax1 = x - fx, ay0 = (fy + 1.f) - y, ay1 = y - fy;
  const bool vx0 = x0 >= 0 && x0 < W, vx1 = x0 + 1 >= 0 && x0 + 1 < W;
  const bool vy0 = y0 >= 0 && y0 < H, vy1 = y0 + 1 >= 0 && y0 + 1 < H;
  const int32_t w32 = static_cast<int32_t>(W);
  auto set = [&](int k, bool valid, int32_t yy, int32_t xx, float w) {
    t.o[k][i] = valid ? yy * w32 + xx : 0;
    t.w[k][i] = valid ? w : 0.f;
  };
  set(0, vx0 && vy0, y0, x0, ax0 * ay0);
  set(1, vx1 && vy0, y0, x0 + 1, ax1 * ay0);
  set(2, vx0 && vy1, y0 + 1, x0, ax0 * ay1);
  set(3, vx1 && vy1, y0 + 1, x0 + 1, ax1 * ay1);
}

// x [B, C, HW] -> xt [B, HW, Cp], channels C..Cp zero. Blocks of 64 pixels: the reads are
// contiguous runs of a channel plane, the strided writes stay inside a 64 x Cp block in L1/L2.
void to_channel_last(const float* x, float* xt, int64_t B, int64_t C, int64_t HW, int64_t Cp) {
  constexpr int64_t kBlk = 64;
  const int64_t nblk = (HW + kBlk - 1) / kBlk;
#pragma omp parallel for schedule(static)
  for (int64_t task = 0; task < B * nblk; ++task) {
    const int64_t b = task / nblk, i0 = (task % nblk) * kBlk, i1 = std::min(i0 + kBlk, HW);
    float* out = xt + b * HW * Cp;
    for (int64_t c = 0; c < C; ++c) {
      const float* in = x + (b * C + c) * HW;
      for (int64_t i = i0; i < i1; ++i) out[i * Cp + c] = in[i];
    }
    for (int64_t i = i0; i < i1; ++i) {
      for (int64_t c = C; c < Cp; ++c) out[i * Cp + c] = 0.f;
    }
  }
}

// The target C-vectors of pixels pix0 .. pix0 + n of image b, channel-last and zero padded to
// Cp (the padded channels then add |0 - 0|): tgt [n, Cp].
void gather_targets(const float* ft, int64_t b, int64_t C, int64_t Cp, int64_t HW, int64_t pix0,
                    int64_t n, float* tgt) {
  for (int64_t c = 0; c < C; ++c) {
    const float* in = ft + (b * C + c) * HW + pix0;
    for (int64_t i = 0; i < n; ++i) tgt[i * Cp + c] = in[i];
  }
  for (int64_t i = 0; i < n; ++i) {
    for (int64_t c = C; c < Cp; ++c) tgt[i * Cp + c] = 0.f;
  }
}

// A task reads kPix positions and writes (or, backward, reads) kPix costs in each of P planes
// h * w apart: P streams, more than the hardware prefetchers follow, so without help every plane
// of every task would wait for memory (measured: a fifth of the forward time). The next task of a
// thread is the next kPix pixels of the same planes (static schedule): fetch those into L2 while
// this one computes.
inline void prefetch_next_task(const float* q, const float* c) {
  __builtin_prefetch(q + 2 * kPix, 0, 2);
  __builtin_prefetch(q + 2 * kPix + 16, 0, 2);
  __builtin_prefetch(c + kPix, 1, 2);
}

// ---- portable loops: n voxels of one plane; tgt [n, Cp] the targets, fsb [HW, Cp] the
// channel-last source image ----

// q [n, 2]: the positions of n <= kPix consecutive voxels of one plane.
void tabulate_scalar(const float* q, int64_t n, int64_t H, int64_t W, TapTable& t) {
  for (int64_t i = 0; i < n; ++i) taps_at(q[2 * i], q[2 * i + 1], H, W, t, i);
}

// out[i] = inv_c sum_c |tgt[i, c] - warped_i[c]|. The sum runs in kLanes partial sums, one per
// channel c mod kLanes (Cp is a multiple of kLanes), added pairwise at the end: independent lanes
// that GCC turns into vector code for the build's target. A single running sum stayed scalar
// (the compiler may not reorder a float sum), 3.3 times the AVX-512 kernel's time on AVX2.
void plane_forward_scalar(const float* tgt, const float* fsb, int64_t Cp, const TapTable& t,
                          int64_t n, float inv_c, float* out) {
  for (int64_t i = 0; i < n; ++i) {
    const float *q0 = fsb + t.o[0][i] * Cp, *q1 = fsb + t.o[1][i] * Cp;
    const float *q2 = fsb + t.o[2][i] * Cp, *q3 = fsb + t.o[3][i] * Cp;
    const float w0 = t.w[0][i], w1 = t.w[1][i], w2 = t.w[2][i], w3 = t.w[3][i];
    const float* ti = tgt + i * Cp;
    float s[kLanes] = {};
    for (int64_t c0 = 0; c0 < Cp; c0 += kLanes) {
      for (int64_t l = 0; l < kLanes; ++l) {
        const int64_t c = c0 + l;
        s[l] += std::fabs(ti[c] - ((w0 * q0[c] + w1 * q1[c]) + (w2 * q2[c] + w3 * q3[c])));
      }
    }
    for (int64_t half = kLanes / 2; half > 0; half /= 2) {
      for (int64_t l = 0; l < half; ++l) s[l] += s[l + half];
    }
    out[i] = s[0] * inv_c;
  }
}

// dt[i, c] += gs_i sign(tgt[i, c] - warped_i[c]), gs_i = g[i] inv_c; if dfsb, the scatter of
// -gs_i sign(...) into the four taps of voxel i. kLanes channels at a time, with the signs in a
// small array, the sign as bit blends (select_bits, exp.h: a ?: stays a branch on AVX2) and the
// taps' test outside the channel loop, so that the loops vectorise; as one scalar loop the
// x86-64-v3 build's cost-volume backward took 25 times the AVX-512 kernel's time.
void plane_backward_scalar(const float* tgt, const float* fsb, int64_t Cp, const TapTable& t,
                           int64_t n, const float* g, float inv_c, float* dt, float* dfsb) {
  for (int64_t i = 0; i < n; ++i) {
    if (g[i] == 0.f) continue;  // contributes exactly nothing (masked voxels)
    const float gs = g[i] * inv_c;
    const float *q0 = fsb + t.o[0][i] * Cp, *q1 = fsb + t.o[1][i] * Cp;
    const float *q2 = fsb + t.o[2][i] * Cp, *q3 = fsb + t.o[3][i] * Cp;
    const float w0 = t.w[0][i], w1 = t.w[1][i], w2 = t.w[2][i], w3 = t.w[3][i];
    const float* ti = tgt + i * Cp;
    float* di = dt + i * Cp;
    for (int64_t c0 = 0; c0 < Cp; c0 += kLanes) {
      float sign_gs[kLanes];  // gs sign(d): +gs, -gs or 0 (the subgradient of |.| at 0)
      for (int64_t l = 0; l < kLanes; ++l) {
        const int64_t c = c0 + l;
        const float d = ti[c] - ((w0 * q0[c] + w1 * q1[c]) + (w2 * q2[c] + w3 * q3[c]));
        sign_gs[l] = select_bits(d > 0.f, gs, 0.f) - select_bits(d < 0.f, gs, 0.f);
        di[c] += sign_gs[l];
      }
      if (!dfsb) continue;
      for (int j = 0; j < 4; ++j) {
        const float w = t.w[j][i];
        if (w == 0.f) continue;  // outside the image (offset 0 stands in for it)
        float* r = dfsb + t.o[j][i] * Cp + c0;
        for (int64_t l = 0; l < kLanes; ++l) r[l] -= w * sign_gs[l];
      }
    }
  }
}

#if DD_SWEEP_AVX512
// GCC 12 warns "may be used uninitialized" inside its own AVX-512 intrinsics (their
// _mm512_undefined_ps() placeholders, GCC bug 105593); the warning says nothing about this code.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"

// ---- AVX-512: the same, 16 channels a step ----

// tabulate_scalar for 16 voxels at once: the same clamps, floors, weights and tests, in vectors.
void tabulate_avx512(const float* q, int64_t n, int64_t H, int64_t W, TapTable& t) {
  static_assert(kPix == 16, "tabulate_avx512 fills 16 voxels");
  const int lo_n = static_cast<int>(std::min<int64_t>(2 * n, 16));
  const int hi_n = static_cast<int>(std::max<int64_t>(2 * n - 16, 0));
  const __m512 lo = _mm512_maskz_loadu_ps(static_cast<__mmask16>((1u << lo_n) - 1), q);
  const __m512 hi = _mm512_maskz_loadu_ps(static_cast<__mmask16>((1u << hi_n) - 1), q + 16);
  const __m512i even = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
  const __m512i odd = _mm512_add_epi32(even, _mm512_set1_epi32(1));
  __m512 x = _mm512_permutex2var_ps(lo, even, hi), y = _mm512_permutex2var_ps(lo, odd, hi);
  // max(NaN, -2) is -2 (the second operand wins when the comparison fails), as taps_at's NaN test.
  x = _mm512_min_ps(_mm512_max_ps(x, _mm512_set1_ps(-2.f)), _mm512_set1_ps(float(W) + 1.f));
  y = _mm512_min_ps(_mm512_max_ps(y, _mm512_set1_ps(-2.f)), _mm512_set1_ps(float(H) + 1.f));
  const __m512 fx = _mm512_roundscale_ps(x, _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC);
  const __m512 fy = _mm512_roundscale_ps(y, _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC);
  const __m512 one = _mm512_set1_ps(1.f);
  const __m512 ax0 = _mm512_sub_ps(_mm512_add_ps(fx, one), x), ax1 = _mm512_sub_ps(x, fx);
  const __m512 ay0 = _mm512_sub_ps(_mm512_add_ps(fy, one), y), ay1 = _mm512_sub_ps(y, fy);
  const __m512i x0 = _mm512_cvttps_epi32(fx), y0 = _mm512_cvttps_epi32(fy);
  const __m512i wi = _mm512_set1_epi32(static_cast<int32_t>(W));
  const __m512i last_x = _mm512_set1_epi32(static_cast<int32_t>(W - 1));
  const __m512i last_y = _mm512_set1_epi32(static_cast<int32_t>(H - 1));
  const __m512i zero = _mm512_setzero_si512(), minus1 = _mm512_set1_epi32(-1);
  // Tap 0 of an axis is inside for x0 in [0, size - 1], tap 1 for x0 in [-1, size - 2].
  const __mmask16 vx0 = _mm512_cmpge_epi32_mask(x0, zero) & _mm512_cmple_epi32_mask(x0, last_x);
  const __mmask16 vx1 = _mm512_cmpge_epi32_mask(x0, minus1) & _mm512_cmplt_epi32_mask(x0, last_x);
  const __mmask16 vy0 = _mm512_cmpge_epi32_mask(y0, zero) & _mm512_cmple_epi32_mask(y0, last_y);
  const __mmask16 vy1 = _mm512_cmpge_epi32_mask(y0, minus1) & _mm512_cmplt_epi32_mask(y0, last_y);
  const __m512i base = _mm512_add_epi32(_mm512_mullo_epi32(y0, wi), x0);
  const __mmask16 v[4] = {static_cast<__mmask16>(vx0 & vy0), static_cast<__mmask16>(vx1 & vy0),
                          static_cast<__mmask16>(vx0 & vy1), static_cast<__mmask16>(vx1 & vy1)};
  const __m512i off[4] = {base, _mm512_add_epi32(base, _mm512_set1_epi32(1)),
                          _mm512_add_epi32(base, wi),
                          _mm512_add_epi32(base, _mm512_add_epi32(wi, _mm512_set1_epi32(1)))};
  const __m512 w[4] = {_mm512_mul_ps(ax0, ay0), _mm512_mul_ps(ax1, ay0), _mm512_mul_ps(ax0, ay1),
                       _mm512_mul_ps(ax1, ay1)};
  for (int j = 0; j < 4; ++j) {
    _mm512_store_si512(t.o[j], _mm512_maskz_mov_epi32(v[j], off[j]));
    _mm512_store_ps(t.w[j], _mm512_maskz_mov_ps(v[j], w[j]));
  }
}

// Voxel i's tgt - warped at channels [16 v, 16 v + 16): four fused negative multiply-adds from the
// target (the warped vector itself is never needed, only its difference to the target).
inline __m512 diff_vector(const float* ti, const float* fsb, int64_t Cp, const TapTable& t,
                          int64_t i, int64_t v) {
  const int64_t c = kLanes * v;
  __m512 d = _mm512_load_ps(ti + c);
  for (int j = 0; j < 4; ++j) {
    d = _mm512_fnmadd_ps(_mm512_set1_ps(t.w[j][i]), _mm512_load_ps(fsb + t.o[j][i] * Cp + c), d);
  }
  return d;
}

// Adds pairs of lanes of two vectors: per 128-bit lane [a0 + a1, a2 + a3, b0 + b1, b2 + b3] (imm
// even / odd picks of _mm512_shuffle_ps), the step of the transposing reduction below.
inline __m512 pair_sum(__m512 a, __m512 b) {
  return _mm512_add_ps(_mm512_shuffle_ps(a, b, _MM_SHUFFLE(2, 0, 2, 0)),
                       _mm512_shuffle_ps(a, b, _MM_SHUFFLE(3, 1, 3, 1)));
}

// r[k] = sum of the 16 lanes of s[k], for 16 vectors: a transposing tree of 15 shuffle-add steps
// in place of 16 horizontal reductions (4 shuffles and 4 adds each).
//  A: 128-bit blocks, (s[2m], s[2m+1]) -> [s2m.0 + s2m.2, s2m.1 + s2m.3, s2m+1.0 + .2, .1 + .3]
//     (blocks), so each 256-bit half holds 8 partial sums of one vector.
//  B: blocks again, (A[2m], A[2m+1]) -> block q holds 4 partial sums of vector 4m + q.
//  C, D: lanes within blocks (pair_sum): after D, lane 4 q + r holds vector 4 r + q.
//  A final permutation (a 4x4 transpose of lane indices) puts vector k in lane k.
inline __m512 sum16(const __m512* s) {
  __m512 a[8], b[4], c[2];
  for (int m = 0; m < 8; ++m) {
    a[m] = _mm512_add_ps(_mm512_shuffle_f32x4(s[2 * m], s[2 * m + 1], _MM_SHUFFLE(1, 0, 1, 0)),
                         _mm512_shuffle_f32x4(s[2 * m], s[2 * m + 1], _MM_SHUFFLE(3, 2, 3, 2)));
  }
  for (int m = 0; m < 4; ++m) {
    b[m] = _mm512_add_ps(_mm512_shuffle_f32x4(a[2 * m], a[2 * m + 1], _MM_SHUFFLE(2, 0, 2, 0)),
                         _mm512_shuffle_f32x4(a[2 * m], a[2 * m + 1], _MM_SHUFFLE(3, 1, 3, 1)));
  }
  for (int m = 0; m < 2; ++m) c[m] = pair_sum(b[2 * m], b[2 * m + 1]);
  const __m512 d = pair_sum(c[0], c[1]);
  const __m512i order = _mm512_setr_epi32(0, 4, 8, 12, 1, 5, 9, 13, 2, 6, 10, 14, 3, 7, 11, 15);
  return _mm512_permutexvar_ps(order, d);
}

void plane_forward_avx512(const float* tgt, const float* fsb, int64_t Cp, const TapTable& t,
                          int64_t n, float inv_c, float* out) {
  __m512 s[kPix];
  for (int64_t i = 0; i < kPix; ++i) {
    s[i] = _mm512_setzero_ps();
    if (i >= n) continue;
    const float* ti = tgt + i * Cp;
#pragma GCC unroll 4
    for (int64_t v = 0; v < Cp / kLanes; ++v) {
      s[i] = _mm512_add_ps(s[i], _mm512_abs_ps(diff_vector(ti, fsb, Cp, t, i, v)));
    }
  }
  const __mmask16 keep = static_cast<__mmask16>((1u << n) - 1);
  _mm512_mask_storeu_ps(out, keep, _mm512_mul_ps(sum16(s), _mm512_set1_ps(inv_c)));
}

// The sign is two masked adds: +gs where d > 0, -gs where d < 0, nothing where d = 0.
void plane_backward_avx512(const float* tgt, const float* fsb, int64_t Cp, const TapTable& t,
                           int64_t n, const float* g, float inv_c, float* dt, float* dfsb) {
  const __m512 zero = _mm512_setzero_ps();
  for (int64_t i = 0; i < n; ++i) {
    if (g[i] == 0.f) continue;  // contributes exactly nothing (masked voxels)
    const __m512 gs = _mm512_set1_ps(g[i] * inv_c), minus_gs = _mm512_set1_ps(-g[i] * inv_c);
    const float* ti = tgt + i * Cp;
    float* di = dt + i * Cp;
#pragma GCC unroll 4
    for (int64_t v = 0; v < Cp / kLanes; ++v) {
      const __m512 d = diff_vector(ti, fsb, Cp, t, i, v);
      const __mmask16 pos = _mm512_cmp_ps_mask(d, zero, _CMP_GT_OQ);
      const __mmask16 neg = _mm512_cmp_ps_mask(d, zero, _CMP_LT_OQ);
      __m512 acc = _mm512_load_ps(di + kLanes * v);
      acc = _mm512_mask_add_ps(acc, pos, acc, gs);
      acc = _mm512_mask_sub_ps(acc, neg, acc, gs);
      _mm512_store_ps(di + kLanes * v, acc);
      if (dfsb) {
        // d(cost)/d(warped) = -sign(d) gs, spread over the taps with their weights.
        const __m512 s = _mm512_mask_mov_ps(_mm512_maskz_mov_ps(pos, minus_gs), neg, gs);
        for (int j = 0; j < 4; ++j) {
          if (t.w[j][i] == 0.f) continue;
          float* r = dfsb + t.o[j][i] * Cp + kLanes * v;
          _mm512_store_ps(r, _mm512_fmadd_ps(_mm512_set1_ps(t.w[j][i]), s, _mm512_load_ps(r)));
        }
      }
    }
  }
}
#pragma GCC diagnostic pop
#endif

// ---- dispatch ----

inline void tabulate(const float* q, int64_t n, int64_t H, int64_t W, TapTable& t) {
#if DD_SWEEP_AVX512
  if (!testing::g_scalar_only) return tabulate_avx512(q, n, H, W, t);
#endif
  tabulate_scalar(q, n, H, W, t);
}

inline void plane_forward(const float* tgt, const float* fsb, int64_t Cp, const TapTable& t,
                          int64_t n, float inv_c, float* out) {
#if DD_SWEEP_AVX512
  if (!testing::g_scalar_only) return plane_forward_avx512(tgt, fsb, Cp, t, n, inv_c, out);
#endif
  plane_forward_scalar(tgt, fsb, Cp, t, n, inv_c, out);
}

inline void plane_backward(const float* tgt, const float* fsb, int64_t Cp, const TapTable& t,
                           int64_t n, const float* g, float inv_c, float* dt, float* dfsb) {
#if DD_SWEEP_AVX512
  if (!testing::g_scalar_only) {
    return plane_backward_avx512(tgt, fsb, Cp, t, n, g, inv_c, dt, dfsb);
  }
#endif
  plane_backward_scalar(tgt, fsb, Cp, t, n, g, inv_c, dt, dfsb);
}

}  // namespace

void plane_sweep_forward(const float* ft, const float* fs, const float* pos, float* cost, int64_t B,
                         int64_t C, int64_t P, int64_t H, int64_t W) {
  const int64_t HW = H * W, Cp = padded_channels(C), chunks = (W + kPix - 1) / kPix;
  Scratch fs_last(B * HW * Cp);
  to_channel_last(fs, fs_last.data(), B, C, HW, Cp);
  const int nthreads = omp_get_max_threads();
  Scratch targets(nthreads * kPix * Cp);  // per thread: the targets of one task
  const float inv_c = 1.f / static_cast<float>(C);
#pragma omp parallel num_threads(nthreads)
  {
    float* tgt = targets.data() + omp_get_thread_num() * kPix * Cp;
    TapTable table;
    // A task is kPix pixels of one row. Planes outside, pixels inside: neighbouring pixels of one
    // plane sample neighbouring source pixels (shared taps stay in L1), and pos and cost are read
    // and written in contiguous runs.
#pragma omp for schedule(static)
    for (int64_t task = 0; task < B * H * chunks; ++task) {
      const int64_t b = task / (H * chunks), y = task / chunks % H, x0 = task % chunks * kPix;
      const int64_t n = std::min(kPix, W - x0), pix0 = y * W + x0;
      const float* fsb = fs_last.data() + b * HW * Cp;
      gather_targets(ft, b, C, Cp, HW, pix0, n, tgt);
      for (int64_t p = 0; p < P; ++p) {
        const float* q = pos + ((b * P + p) * HW + pix0) * 2;
        float* out = cost + (b * P + p) * HW + pix0;
        prefetch_next_task(q, out);
        tabulate(q, n, H, W, table);
        plane_forward(tgt, fsb, Cp, table, n, inv_c, out);
      }
    }
  }
}

void plane_sweep_backward(const float* g, const float* ft, const float* fs, const float* pos,
                          float* dft, float* dfs, int64_t B, int64_t C, int64_t P, int64_t H,
                          int64_t W) {
  if (!dft && !dfs) return;
  const int64_t HW = H * W, Cp = padded_channels(C), chunks = (W + kPix - 1) / kPix;
  Scratch fs_last(B * HW * Cp);
  to_channel_last(fs, fs_last.data(), B, C, HW, Cp);
  const int nthreads = omp_get_max_threads();
  Scratch vectors(nthreads * 2 * kPix * Cp);  // per thread: the targets and their gradients
  // Per thread: a private channel-last dfs [B, HW, Cp] (the scatter of one thread's rows reaches
  // rows of others), summed below. Only when dfs is wanted.
  const int64_t priv = dfs ? B * HW * Cp : 0;
  Scratch dfs_private(std::max<int64_t>(nthreads * priv, 1));
  const float inv_c = 1.f / static_cast<float>(C);
#pragma omp parallel num_threads(nthreads)
  {
    const int tid = omp_get_thread_num();
    float* tgt = vectors.data() + tid * 2 * kPix * Cp;
    float* dt = tgt + kPix * Cp;
    float* mine = dfs ? dfs_private.data() + tid * priv : nullptr;
    if (mine) std::memset(mine, 0, sizeof(float) * priv);
    TapTable table;
#pragma omp for schedule(static)
    for (int64_t task = 0; task < B * H * chunks; ++task) {
      const int64_t b = task / (H * chunks), y = task / chunks % H, x0 = task % chunks * kPix;
      const int64_t n = std::min(kPix, W - x0), pix0 = y * W + x0;
      const float* fsb = fs_last.data() + b * HW * Cp;
      float* dfsb = mine ? mine + b * HW * Cp : nullptr;
      gather_targets(ft, b, C, Cp, HW, pix0, n, tgt);
      std::fill(dt, dt + n * Cp, 0.f);
      for (int64_t p = 0; p < P; ++p) {
        const float* q = pos + ((b * P + p) * HW + pix0) * 2;
        const float* gp = g + (b * P + p) * HW + pix0;
        prefetch_next_task(q, gp);
        tabulate(q, n, H, W, table);
        plane_backward(tgt, fsb, Cp, table, n, gp, inv_c, dt, dfsb);
      }
      if (dft) {
        for (int64_t c = 0; c < C; ++c) {
          float* out = dft + (b * C + c) * HW + pix0;
          for (int64_t i = 0; i < n; ++i) out[i] = dt[i * Cp + c];
        }
      }
    }
    // The implicit barrier of the loop above: every private dfs is complete. Sum them and
    // transpose back to [B, C, HW], each thread a disjoint range of pixels.
    if (dfs) {
      // The team may be smaller than asked (nested or dynamic OpenMP): sum the buffers of the
      // threads that exist, which are the ones that were zeroed.
      const int team = omp_get_num_threads();
#pragma omp for schedule(static)
      for (int64_t i = 0; i < B * HW; ++i) {
        const int64_t b = i / HW, pix = i % HW;
        for (int64_t c = 0; c < C; ++c) {
          float s = 0.f;
          for (int t = 0; t < team; ++t) s += dfs_private.data()[t * priv + i * Cp + c];
          dfs[(b * C + c) * HW + pix] = s;
        }
      }
    }
  }
}

}  // namespace kernels
}  // namespace dd
