// The column matrix of a 2-d convolution, one tile of output columns at a time: planning a
// tile, filling rows of it from the input (im2col) and adding rows of it back into the input
// gradient (col2im). conv.cpp's three drivers feed these tiles to the GEMM micro-kernels; see
// conv.h for the method. Internal to the convolution (conv.cpp and conv_im2col.cpp).
//
// Row k = (c, kh, kw) of the column matrix holds, for column p = (oh, ow),
// x[c][oh*s + kh*d - pad][ow*s + kw*d - pad] (zero outside the image). A tile of columns is
// planned once and every row of the column matrix reuses the plan, in one of two forms:
//   runs (any geometry): pieces of one output row, each reading one input row with stride s;
//   the vector plan (output rows >= 16 wide, stride 1 or 2): per 16 columns, the offsets and
//     per-tap lane masks of at most two masked loads, 3-4x faster than runs (no per-run work).
#pragma once

#include <cstdint>

#include "core/kernels/conv.h"
#include "core/kernels/simd.h"

namespace dd::conv_detail {

constexpr int64_t kPanel = 64;  // columns of a packed B panel (4 AVX-512 vectors)

// Tiling. A thread's B tile and the A block it meets should stay in the 1 MiB L2 of its core.
constexpr int64_t kTileCols = 256;  // columns (4 panels) of a tile of the column matrix
constexpr int64_t kMaxRuns = 2 * kTileCols + 8;  // runs in a tile (see make_runs)
constexpr int kMaxVec = kTileCols / 16;          // 16-column vectors in a tile
constexpr int64_t kMaxTaps = 64;  // kernel taps kH*kW the vector plan handles (7x7 = 49)

inline int64_t ceil_div(int64_t a, int64_t b) {
  return (a + b - 1) / b;
}

inline void zero_floats(float* dst, int64_t n) {
  int64_t j = 0;
  for (; j + 16 <= n; j += 16) simd::store(dst + j, simd::zero());
  if (j < n) simd::store_masked(dst + j, simd::lanes(n - j), simd::zero());
}

struct Geo {
  int64_t Cin, H, W, Ho, Wo, kW, kk, s, pad, d;
  explicit Geo(const Conv2dShape& sh)
      : Cin(sh.Cin),
        H(sh.H),
        W(sh.W),
        Ho(sh.Ho()),
        Wo(sh.Wo()),
        kW(sh.kW),
        kk(sh.kH * sh.kW),
        s(sh.stride),
        pad(sh.padding),
        d(sh.dilation) {}
};

// Columns [ow, ow + len) of output row oh of image n; `off` is where they go in (or come from)
// a row of the tile buffer.
struct Run {
  int64_t n, oh, ow, len, off;
};

// A tile of columns [g0, g0 + ng) of the batch, cut into runs or planned vector by vector.
struct Tile {
  bool vec = false;
  int count = 0;  // runs or vectors
  Run runs[kMaxRuns];
  // Vector v: lanes from output row (n, oh) and lanes from the next output row. baseX is the
  // offset in x of the input element of lane 0 for channel 0 and the tap (pad, pad);
  // maskX[tap][v] the lanes whose input pixel is inside the image for that tap.
  int64_t voff[kMaxVec], base0[kMaxVec], base1[kMaxVec];
  simd::mask16 mask0[kMaxTaps][kMaxVec], mask1[kMaxTaps][kMaxVec];
};

// Whether plan_tile makes a vector plan for this geometry (else runs).
bool vector_plan(const Geo& g);

// Plans columns [g0, g0 + ng), ng <= kTileCols, of the batch (column g = n*P + p). If `panels`,
// the destination is packed panels of kPanel columns, pstride floats apart; else column q of
// the tile is at offset q of a row.
void plan_tile(const Geo& g, int64_t g0, int64_t ng, bool panels, int64_t pstride, Tile& t);

// Rows [k0, k1) of the column matrix of a tile: row k at dst + (k - k0) * ldr. x is the whole
// batch [N, Cin, H, W].
void im2col(const float* x, const Geo& g, const Tile& t, int64_t k0, int64_t k1, float* dst,
            int64_t ldr);

// bfloat16 builds only (throws otherwise). For a vector plan made with the pair panels' stride:
// rows k and k + 1 together as one row of pairs at dst + (k - k0) / 2 * kPanel (the forward's B).
void im2col_pairs(const float* x, const Geo& g, const Tile& t, int64_t k0, int64_t k1,
                  uint32_t* dst);

// bfloat16 builds only (throws otherwise). For a vector plan made without panels: row k at
// dst + (k - k0) * ldr as ceil(ng / 2) pairs along the columns (the weight gradient's A).
void im2col_row_pairs(const float* x, const Geo& g, const Tile& t, int64_t k0, int64_t k1,
                      int64_t ng, uint32_t* dst, int64_t ldr);

// dx += col2im of rows [k0, k1) of a tile of the column matrix (row k at src + (k - k0) * ldr).
void col2im(float* dx, const Geo& g, const Tile& t, int64_t k0, int64_t k1, const float* src,
            int64_t ldr);

}  // namespace dd::conv_detail
