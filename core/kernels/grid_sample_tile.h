// Internal to grid_sample (sample.cpp): the per-tile tables its kernels share, and the entry
// points of the 8-pixel AVX2 kernels (grid_sample_avx2.cpp), the path of builds with AVX2 and FMA
// but without AVX-512. Not part of the kernels' interface; sample.h is.
#pragma once

#include <cstdint>

// The AVX2 + FMA kernels exist in builds that have both; with AVX-512 the 16-pixel kernels of
// sample.cpp take their place, except the scatter of the input gradient, which both use.
#if defined(__AVX2__) && defined(__FMA__)
#define DD_GRID_FMA_PAIRS 1
#else
#define DD_GRID_FMA_PAIRS 0
#endif
#if DD_GRID_FMA_PAIRS && !defined(__AVX512F__)
#define DD_GRID_AVX2 1
#else
#define DD_GRID_AVX2 0
#endif
#if DD_GRID_FMA_PAIRS
#include <immintrin.h>
#endif

namespace dd::kernels::grid_tile {

// Output pixels whose tables are computed together (a multiple of 16, the widest SIMD step). 64
// keeps a tile's tables (3.3 KiB) in L1 and gives enough tiles to balance two threads at 32x104.
constexpr int64_t kTile = 64;

// Each output pixel reads a 2x2 block of its plane: rows by, by + 1 and columns bx, bx + 1, the
// block clamped into the image (see sample.cpp). The vector kernels fill the tables up to the next
// multiple of their width past the tile's length, from grid point 0 (a valid block).
struct Tile {
  int32_t base[kTile];  // plane offset of the block's top-left tap, by * W + bx
  float wt[2 * kTile];  // per pixel: weights of the top pair (bx, bx + 1)
  float wb[2 * kTile];  // per pixel: weights of the bottom pair
  // Backward only. The per-axis weights a0, a1 of the block's two columns (rows) and their
  // derivatives d0, d1 w.r.t. the grid coordinate (0 where the border clip is active):
  // d(sample)/d(grid x) = sum over the block of ay.a[i] * ax.d[j] * x[i][j]. They do not depend
  // on the channel, so the backward first sums dy * x[tap] over the channels and applies these
  // once per pixel.
  float ax_a0[kTile], ax_a1[kTile], ax_d0[kTile], ax_d1[kTile];
  float ay_a0[kTile], ay_a1[kTile], ay_d0[kTile], ay_d1[kTile];
};

#if DD_GRID_FMA_PAIRS
// x[idx[0]], x[idx[0] + 1], x[idx[1]], x[idx[1] + 1]: two pixels' pairs of taps, one 8-byte load
// each. The pairs start at any float, so the loads are the unaligned-typed _mm_loadu_si64 and the
// builtin-backed _mm_loadh_pd: GCC's _mm_load_sd dereferences a double*, which is undefined (and
// flagged by -fsanitize=alignment) at an address that is not a multiple of 8.
inline __m128d load_two_pairs(const float* xp, const int32_t* idx) {
  return _mm_loadh_pd(_mm_castsi128_pd(_mm_loadu_si64(xp + idx[0])),
                      reinterpret_cast<const double*>(xp + idx[1]));
}
// The pairs of four pixels, as 8 floats. Assembled by hand from 8-byte loads: measured faster than
// a gather of doubles (vgatherdpd), by a third in the 64-channel cost-volume warp (AVX-512).
inline __m256d load_four_pairs(const float* xp, const int32_t* idx) {
  return _mm256_insertf128_pd(_mm256_castpd128_pd256(load_two_pairs(xp, idx)),
                              load_two_pairs(xp, idx + 2), 1);
}

// Input gradient of one tile over channels [c0, c1): dx_n[c][base + tap] += weight * dy (the
// scatter-add, pixel by pixel, each row of a block one 8-byte update). W >= 2, H >= 2.
void input_grad_tile_pairs(const Tile& t, int64_t len, int64_t p0, int64_t c0, int64_t c1,
                           const float* dy_n, float* dx_n, int64_t HW, int64_t P, int64_t W);
#endif

#if DD_GRID_AVX2
// The three steps of sample.cpp's AVX-512 kernels, 8 pixels at a time; W >= 2, H >= 2.
// Tables of pixels [0, len) from grid points g [len, 2] (the backward's too if `backward`).
void compute_tile_avx2(const float* g, int64_t len, int64_t H, int64_t W, bool border,
                       bool align_corners, bool backward, Tile& t);
// y_n[c][p0 + k] for the tile's pixels k, all C channels of planes x_n [C, H, W].
void forward_tile_avx2(const Tile& t, int64_t len, int64_t p0, int64_t C, const float* x_n,
                       float* y_n, int64_t HW, int64_t P, int64_t W);
// The tile's grid gradient over channels [c0, c1), written to dg [len, 2].
void grid_grad_tile_avx2(const Tile& t, int64_t len, int64_t p0, int64_t c0, int64_t c1,
                         const float* dy_n, const float* x_n, float* dg, int64_t HW, int64_t P,
                         int64_t W);
#endif

}  // namespace dd::kernels::grid_tile
