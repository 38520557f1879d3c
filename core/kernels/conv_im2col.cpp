// The column matrix of a convolution, a tile at a time (see conv_im2col.h): a tile's plan, then
// im2col and col2im over the plan in its two forms, runs and vectors.
#include "core/kernels/conv_im2col.h"

#include <algorithm>

#include "core/error.h"
#include "core/kernels/gemm_bf16.h"

namespace dd::conv_detail {
namespace {

// Cuts the batch columns [g0, g0 + ng) (column g = n*P + p) into runs that stay inside one output
// row and, if `panels`, inside one 64-column panel (then a panel takes pstride floats and a run's
// offset is panel * pstride + column % 64; else the offset is the column in the tile).
int make_runs(const Geo& g, int64_t g0, int64_t ng, bool panels, int64_t pstride, Run* runs) {
  const int64_t P = g.Ho * g.Wo;
  int64_t n = g0 / P, p = g0 % P;
  int64_t oh = p / g.Wo, ow = p % g.Wo;
  int count = 0;
  for (int64_t q = 0; q < ng;) {
    int64_t len = std::min(g.Wo - ow, ng - q);
    if (panels) len = std::min(len, kPanel - q % kPanel);
    runs[count++] = {n, oh, ow, len, panels ? q / kPanel * pstride + q % kPanel : q};
    q += len;
    ow += len;
    if (ow == g.Wo) {
      ow = 0;
      if (++oh == g.Ho) oh = 0, ++n;
    }
  }
  return count;
}

// The part [lo, hi) of a run's len columns whose input column iw0 + j*s lies inside [0, W).
void valid_span(int64_t iw0, int64_t s, int64_t len, int64_t W, int64_t& lo, int64_t& hi) {
  lo = iw0 >= 0 ? 0 : (-iw0 + s - 1) / s;
  hi = iw0 + (len - 1) * s < W ? len : (W - 1 - iw0 < 0 ? 0 : (W - 1 - iw0) / s + 1);
  lo = std::min(lo, len);
  hi = std::max(hi, lo);
}

// 16 consecutive outputs of a run with stride S from src (input column of output 0 of the
// chunk), reading only the lanes in `in` (masked loads never touch memory outside them).
template <int S>
DD_SIMD_HELPER simd::f32x16 load_strided(const float* src, simd::mask16 in) {
  if constexpr (S == 1) {
    return simd::load_masked(in, src);
  } else {
    // Deinterleave: the even lanes of two vectors. (An empty half is not loaded: masked loads under
    // an empty mask are slow here.)
    const simd::mask16 m0 = simd::spread_to_even(in);
    const simd::mask16 m1 = simd::spread_to_even(in >> 8);
    const simd::f32x16 v0 = m0 ? simd::load_masked(m0, src) : simd::zero();
    const simd::f32x16 v1 = m1 ? simd::load_masked(m1, src + 16) : simd::zero();
    return simd::even_lanes(v0, v1);
  }
}

// out[j] = src[j*s] for j in [lo, hi), 0 for the other j in [0, len); src is the input column of
// output 0, possibly outside the row (then only lanes in [lo, hi) are read). S = 0: any stride.
template <int S>
void gather_run(float* out, const float* src, int64_t s, int64_t lo, int64_t hi, int64_t len) {
  if constexpr (S == 0) {
    for (int64_t j = 0; j < len; ++j) out[j] = j >= lo && j < hi ? src[j * s] : 0.f;
  } else {
    int64_t j = 0;
    if (lo == 0 && hi == len) {  // the usual case: whole vectors, a masked one at the end
      for (; j + 16 < len; j += 16) {
        if constexpr (S == 1) {
          simd::store(out + j, simd::load(src + j));
        } else {
          simd::store(out + j, load_strided<S>(src + S * j, 0xFFFF));
        }
      }
    }
    for (; j < len; j += 16) {
      const simd::mask16 in = simd::lanes(hi - j) & ~simd::lanes(lo - j);
      simd::store_masked(out + j, simd::lanes(len - j), load_strided<S>(src + S * j, in));
    }
  }
}

// The adjoint: dst[j*s] += in[j] for j in [lo, hi); dst is the input column of output 0.
template <int S>
void scatter_add_run(float* dst, const float* in, int64_t s, int64_t lo, int64_t hi) {
  if constexpr (S == 1) {
    int64_t j = lo;
    for (; j + 16 <= hi; j += 16) {
      simd::store(dst + j, simd::add(simd::load(dst + j), simd::load(in + j)));
    }
    if (j < hi) {
      const simd::mask16 m = simd::lanes(hi - j);
      simd::store_masked(dst + j, m,
                         simd::add(simd::load_masked(m, dst + j), simd::load_masked(m, in + j)));
    }
  } else if constexpr (S == 2) {
    // Spread 8 inputs onto the even lanes of a vector and add it under the mask 0x5555.
    for (int64_t j = lo; j < hi; j += 8) {
      const simd::mask16 m8 = simd::lanes(std::min<int64_t>(hi - j, 8));
      const simd::mask16 m = simd::spread_to_even(m8);
      const simd::f32x16 v = simd::twice_low(simd::load_masked(m8, in + j));
      float* p = dst + 2 * j;
      simd::store_masked(p, m, simd::add(simd::load_masked(m, p), v));
    }
  } else {
    for (int64_t j = lo; j < hi; ++j) dst[j * s] += in[j];
  }
}

// Rows [k0, k1) of the column matrix over the runs: row k at dst + (k - k0) * ldr, a run at its
// offset within the row. x is the whole batch [N, Cin, H, W]. Run-major order: the run's
// geometry stays in registers while the rows (c, kh, kw) advance.
template <int S>
__attribute__((noinline)) void im2col_runs(const float* x, const Geo& g, int64_t k0, int64_t k1,
                                           const Run* runs, int nruns, float* dst, int64_t ldr) {
  const int64_t HW = g.H * g.W, s = S ? S : g.s, kH = g.kk / g.kW;
  for (int u = 0; u < nruns; ++u) {
    const Run& r = runs[u];
    const float* xn = x + r.n * g.Cin * HW;
    const int64_t ih0 = r.oh * s - g.pad, iw00 = r.ow * s - g.pad, len = r.len;
    int64_t c = k0 / g.kk, kh = (k0 % g.kk) / g.kW, kw = k0 % g.kW;
    float* out = dst + r.off;
    for (int64_t k = k0; k < k1; ++k, out += ldr) {
      const int64_t ih = ih0 + kh * g.d, iw0 = iw00 + kw * g.d;
      if (ih < 0 || ih >= g.H) {
        zero_floats(out, len);
      } else {
        const float* src = xn + c * HW + ih * g.W + iw0;
        int64_t lo = 0, hi = len;
        if (iw0 < 0 || iw0 + (len - 1) * s >= g.W) valid_span(iw0, s, len, g.W, lo, hi);
        gather_run<S>(out, src, s, lo, hi, len);
      }
      if (++kw == g.kW) {
        kw = 0;
        if (++kh == kH) kh = 0, ++c;
      }
    }
  }
}

// dx += col2im of rows [k0, k1) of a tile of the column matrix (row k at src + (k - k0) * ldr).
template <int S>
__attribute__((noinline)) void col2im_runs(float* dx, const Geo& g, int64_t k0, int64_t k1,
                                           const Run* runs, int nruns, const float* src,
                                           int64_t ldr) {
  const int64_t HW = g.H * g.W, s = S ? S : g.s, kH = g.kk / g.kW;
  for (int u = 0; u < nruns; ++u) {
    const Run& r = runs[u];
    float* dxn = dx + r.n * g.Cin * HW;
    const int64_t ih0 = r.oh * s - g.pad, iw00 = r.ow * s - g.pad, len = r.len;
    int64_t c = k0 / g.kk, kh = (k0 % g.kk) / g.kW, kw = k0 % g.kW;
    const float* in = src + r.off;
    for (int64_t k = k0; k < k1; ++k, in += ldr) {
      const int64_t ih = ih0 + kh * g.d, iw0 = iw00 + kw * g.d;
      if (ih >= 0 && ih < g.H) {
        int64_t lo = 0, hi = len;
        if (iw0 < 0 || iw0 + (len - 1) * s >= g.W) valid_span(iw0, s, len, g.W, lo, hi);
        scatter_add_run<S>(dxn + c * HW + ih * g.W + iw0, in, s, lo, hi);
      }
      if (++kw == g.kW) {
        kw = 0;
        if (++kh == kH) kh = 0, ++c;
      }
    }
  }
}

}  // namespace

// ---- The vector plan: for output rows of at least 16 columns and strides 1 and 2, every aligned
// group of 16 tile columns (one vector of the destination) reads at most two input rows. Its
// lanes are filled by one or two masked (strided) loads whose masks, per kernel tap, zero the
// padding, and written with one full store: a few instructions per 16 elements, where the runs
// above spend a few per run.

// Whether plan_tile makes a vector plan for this geometry (else runs).
bool vector_plan(const Geo& g) {
  return g.Wo >= 16 && (g.s == 1 || g.s == 2) && g.kk <= kMaxTaps;
}

// Plans columns [g0, g0 + ng), ng <= kTileCols, with the destination layout of make_runs.
void plan_tile(const Geo& g, int64_t g0, int64_t ng, bool panels, int64_t pstride, Tile& t) {
  t.vec = vector_plan(g);
  if (!t.vec) {
    t.count = make_runs(g, g0, ng, panels, pstride, t.runs);
    return;
  }
  const int64_t P = g.Ho * g.Wo, CHW = g.Cin * g.H * g.W, s = g.s, kH = g.kk / g.kW;
  t.count = static_cast<int>(ceil_div(ng, 16));
  for (int v = 0; v < t.count; ++v) {
    const int64_t gc = g0 + 16 * v, n = gc / P, p = gc % P, oh = p / g.Wo, ow = p % g.Wo;
    const int64_t m = std::min<int64_t>(16, g.Wo - ow);  // lanes in the first output row
    const simd::mask16 valid = simd::lanes(ng - 16 * v);
    const simd::mask16 seg0 = simd::lanes(m) & valid,
                       seg1 = static_cast<simd::mask16>(~simd::lanes(m) & valid);
    int64_t n1 = n, oh1 = oh + 1;
    if (oh1 == g.Ho) oh1 = 0, ++n1;
    t.voff[v] = panels ? (16 * v / kPanel) * pstride + (16 * v) % kPanel : 16 * v;
    t.base0[v] = n * CHW + oh * s * g.W + ow * s;
    t.base1[v] = n1 * CHW + oh1 * s * g.W - m * s;  // lane m is column 0 of the next row
    for (int64_t kh = 0; kh < kH; ++kh) {
      const int64_t ih0 = oh * s + kh * g.d - g.pad, ih1 = oh1 * s + kh * g.d - g.pad;
      const simd::mask16 row0 = ih0 >= 0 && ih0 < g.H ? seg0 : 0;
      const simd::mask16 row1 = ih1 >= 0 && ih1 < g.H ? seg1 : 0;
      for (int64_t kw = 0; kw < g.kW; ++kw) {
        const int64_t dw = kw * g.d - g.pad;
        int64_t lo, hi, lo1, hi1;
        valid_span(ow * s + dw, s, m, g.W, lo, hi);
        valid_span(dw, s, 16 - m, g.W, lo1, hi1);
        const simd::mask16 col0 = simd::lanes(hi) & ~simd::lanes(lo);
        const simd::mask16 col1 = m < 16 ? simd::lanes(m + hi1) & ~simd::lanes(m + lo1) : 0;
        t.mask0[kh * g.kW + kw][v] = row0 & col0;
        t.mask1[kh * g.kW + kw][v] = row1 & col1;
      }
    }
  }
}

namespace {

// dx[j*S] += in[j] for the lanes j of m; p is the element of lane 0.
template <int S>
DD_SIMD_HELPER void add_strided(float* p, simd::mask16 m, simd::f32x16 in) {
  if constexpr (S == 1) {
    simd::store_masked(p, m, simd::add(simd::load_masked(m, p), in));
  } else {
    // Lanes 0-7 go to the even elements of p[0, 16), lanes 8-15 to those of p[16, 32).
    const simd::mask16 m0 = simd::spread_to_even(m);
    const simd::mask16 m1 = simd::spread_to_even(m >> 8);
    if (m0) {
      const simd::f32x16 v = simd::twice_low(in);
      simd::store_masked(p, m0, simd::add(simd::load_masked(m0, p), v));
    }
    if (m1) {
      const simd::f32x16 v = simd::twice_high(in);
      simd::store_masked(p + 16, m1, simd::add(simd::load_masked(m1, p + 16), v));
    }
  }
}

// Empty masks are skipped rather than issued: a masked load or store under an empty mask costs
// several times a full one on this machine (measured).
template <int S>
__attribute__((noinline)) void im2col_vec(const float* x, const Geo& g, const Tile& t, int64_t k0,
                                          int64_t k1, float* dst, int64_t ldr) {
  const int64_t HW = g.H * g.W, kH = g.kk / g.kW;
  int64_t c = k0 / g.kk, kh = (k0 % g.kk) / g.kW, kw = k0 % g.kW;
  for (int64_t k = k0; k < k1; ++k) {
    const float* xk = x + c * HW + (kh * g.d - g.pad) * g.W + kw * g.d - g.pad;
    const simd::mask16* m0 = t.mask0[kh * g.kW + kw];
    const simd::mask16* m1 = t.mask1[kh * g.kW + kw];
    float* row = dst + (k - k0) * ldr;
    for (int v = 0; v < t.count; ++v) {
      simd::f32x16 val = m0[v] ? load_strided<S>(xk + t.base0[v], m0[v]) : simd::zero();
      if (m1[v]) val = simd::select(val, m1[v], load_strided<S>(xk + t.base1[v], m1[v]));
      simd::store(row + t.voff[v], val);
    }
    if (++kw == g.kW) {
      kw = 0;
      if (++kh == kH) kh = 0, ++c;
    }
  }
}

#ifdef __AVX512BF16__
// One row k of the column matrix under a vector plan: its input pointer (channel and tap applied)
// and tap masks, as im2col_vec's loop computes them; rows come from a RowCursor in order.
struct PlanRow {
  const float* xk;
  const simd::mask16 *m0, *m1;
};

class RowCursor {
 public:
  RowCursor(const float* x, const Geo& g, const Tile& t, int64_t k0)
      : x_(x), g_(g), t_(t), c_(k0 / g.kk), kh_((k0 % g.kk) / g.kW), kw_(k0 % g.kW) {}
  PlanRow next() {
    const PlanRow r{x_ + c_ * g_.H * g_.W + (kh_ * g_.d - g_.pad) * g_.W + kw_ * g_.d - g_.pad,
                    t_.mask0[kh_ * g_.kW + kw_], t_.mask1[kh_ * g_.kW + kw_]};
    if (++kw_ == g_.kW) {
      kw_ = 0;
      if (++kh_ == g_.kk / g_.kW) kh_ = 0, ++c_;
    }
    return r;
  }

 private:
  const float* x_;
  const Geo& g_;
  const Tile& t_;
  int64_t c_, kh_, kw_;
};

// The 16 lanes of vector v of a row (zeros where the plan's masks say padding).
template <int S>
DD_SIMD_HELPER simd::f32x16 row_lanes(const PlanRow& r, const Tile& t, int v) {
  simd::f32x16 val = r.m0[v] ? load_strided<S>(r.xk + t.base0[v], r.m0[v]) : simd::zero();
  if (r.m1[v]) val = simd::select(val, r.m1[v], load_strided<S>(r.xk + t.base1[v], r.m1[v]));
  return val;
}

// im2col into pair panels (the forward's B), for a plan made with the pair panels' stride: rows
// k and k + 1 together as one row of pairs at dst + (k - k0) / 2 * ldr; an odd last row is
// paired with zeros. This skips the float panel and its conversion.
template <int S>
__attribute__((noinline)) void im2col_vec_pairs(const float* x, const Geo& g, const Tile& t,
                                                int64_t k0, int64_t k1, uint32_t* dst,
                                                int64_t ldr) {
  RowCursor rows(x, g, t, k0);
  for (int64_t k = k0; k < k1; k += 2) {
    const PlanRow even = rows.next();
    const bool has_odd = k + 1 < k1;
    const PlanRow odd = has_odd ? rows.next() : even;
    uint32_t* row = dst + (k - k0) / 2 * ldr;
    for (int v = 0; v < t.count; ++v) {
      const simd::f32x16 hi = has_odd ? row_lanes<S>(odd, t, v) : simd::zero();
      _mm512_storeu_si512(row + t.voff[v], bf16::pairs_of(row_lanes<S>(even, t, v), hi));
    }
  }
}

// im2col into rows of pairs along the columns (the weight gradient's A: its reduction runs along
// the tile's ng columns), for a plan made without panels (vector v at column 16 v): row k at
// dst + (k - k0) * ldr, ceil(ng / 2) pairs, an odd last column paired with a zero.
template <int S>
__attribute__((noinline)) void im2col_vec_row_pairs(const float* x, const Geo& g, const Tile& t,
                                                    int64_t k0, int64_t k1, int64_t ng,
                                                    uint32_t* dst, int64_t ldr) {
  RowCursor rows(x, g, t, k0);
  const int64_t pairs = (ng + 1) / 2;
  for (int64_t k = k0; k < k1; ++k) {
    const PlanRow r = rows.next();
    uint32_t* row = dst + (k - k0) * ldr;
    for (int v = 0; v < t.count; v += 2) {
      const simd::f32x16 lo = row_lanes<S>(r, t, v);
      const simd::f32x16 hi = v + 1 < t.count ? row_lanes<S>(r, t, v + 1) : simd::zero();
      // Columns 16 v .. 16 v + 31 in order are already pairs 8 v .. 8 v + 15.
      const __m512i in_order = reinterpret_cast<__m512i>(_mm512_cvtne2ps_pbh(hi, lo));
      _mm512_mask_storeu_epi32(row + 8 * v, simd::lanes(pairs - 8 * v), in_order);
    }
  }
}
#endif

template <int S>
__attribute__((noinline)) void col2im_vec(float* dx, const Geo& g, const Tile& t, int64_t k0,
                                          int64_t k1, const float* src, int64_t ldr) {
  const int64_t HW = g.H * g.W, kH = g.kk / g.kW;
  int64_t c = k0 / g.kk, kh = (k0 % g.kk) / g.kW, kw = k0 % g.kW;
  for (int64_t k = k0; k < k1; ++k) {
    float* dxk = dx + c * HW + (kh * g.d - g.pad) * g.W + kw * g.d - g.pad;
    const simd::mask16* m0 = t.mask0[kh * g.kW + kw];
    const simd::mask16* m1 = t.mask1[kh * g.kW + kw];
    const float* row = src + (k - k0) * ldr;
    for (int v = 0; v < t.count; ++v) {
      const simd::f32x16 in = simd::load(row + t.voff[v]);
      if (m0[v]) add_strided<S>(dxk + t.base0[v], m0[v], in);
      if (m1[v]) add_strided<S>(dxk + t.base1[v], m1[v], in);
    }
    if (++kw == g.kW) {
      kw = 0;
      if (++kh == kH) kh = 0, ++c;
    }
  }
}

}  // namespace

// Rows [k0, k1) of the column matrix of a tile: row k at dst + (k - k0) * ldr.
void im2col(const float* x, const Geo& g, const Tile& t, int64_t k0, int64_t k1, float* dst,
            int64_t ldr) {
  if (t.vec) {
    if (g.s == 1) {
      im2col_vec<1>(x, g, t, k0, k1, dst, ldr);
    } else {
      im2col_vec<2>(x, g, t, k0, k1, dst, ldr);
    }
  } else if (g.s == 1) {
    im2col_runs<1>(x, g, k0, k1, t.runs, t.count, dst, ldr);
  } else if (g.s == 2) {
    im2col_runs<2>(x, g, k0, k1, t.runs, t.count, dst, ldr);
  } else {
    im2col_runs<0>(x, g, k0, k1, t.runs, t.count, dst, ldr);
  }
}

// im2col for a vector plan into pair panels (see im2col_vec_pairs; row stride kPanel pairs).
void im2col_pairs(const float* x, const Geo& g, const Tile& t, int64_t k0, int64_t k1,
                  uint32_t* dst) {
#ifdef __AVX512BF16__
  if (g.s == 1) {
    im2col_vec_pairs<1>(x, g, t, k0, k1, dst, kPanel);
  } else {
    im2col_vec_pairs<2>(x, g, t, k0, k1, dst, kPanel);
  }
#else
  (void)x, (void)g, (void)t, (void)k0, (void)k1, (void)dst;
  throw_error("bf16 convolution: this build has no AVX512-BF16 kernels");
#endif
}

// im2col for a vector plan without panels into rows of pairs (see im2col_vec_row_pairs).
void im2col_row_pairs(const float* x, const Geo& g, const Tile& t, int64_t k0, int64_t k1,
                      int64_t ng, uint32_t* dst, int64_t ldr) {
#ifdef __AVX512BF16__
  if (g.s == 1) {
    im2col_vec_row_pairs<1>(x, g, t, k0, k1, ng, dst, ldr);
  } else {
    im2col_vec_row_pairs<2>(x, g, t, k0, k1, ng, dst, ldr);
  }
#else
  (void)x, (void)g, (void)t, (void)k0, (void)k1, (void)ng, (void)dst, (void)ldr;
  throw_error("bf16 convolution: this build has no AVX512-BF16 kernels");
#endif
}

// dx += col2im of rows [k0, k1) of a tile of the column matrix (row k at src + (k - k0) * ldr).
void col2im(float* dx, const Geo& g, const Tile& t, int64_t k0, int64_t k1, const float* src,
            int64_t ldr) {
  if (t.vec) {
    if (g.s == 1) {
      col2im_vec<1>(dx, g, t, k0, k1, src, ldr);
    } else {
      col2im_vec<2>(dx, g, t, k0, k1, src, ldr);
    }
  } else if (g.s == 1) {
    col2im_runs<1>(dx, g, k0, k1, t.runs, t.count, src, ldr);
  } else if (g.s == 2) {
    col2im_runs<2>(dx, g, k0, k1, t.runs, t.count, src, ldr);
  } else {
    col2im_runs<0>(dx, g, k0, k1, t.runs, t.count, src, ldr);
  }
}
}  // namespace dd::conv_detail
