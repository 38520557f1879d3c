// Fused SSIM loss kernels: see ssim.h for the definition and the plan.
#include "core/kernels/ssim.h"

#include <omp.h>

#include <algorithm>

#include "core/storage.h"

namespace dd {
namespace kernels {
namespace {

constexpr float kC1 = 0.01f * 0.01f;
constexpr float kC2 = 0.03f * 0.03f;
constexpr float kNinth = 1.f / 9.f;

// ReflectionPad2d(1)'s source index for i in [-1, n].
inline int64_t reflect(int64_t i, int64_t n) {
  return i < 0 ? -i : (i >= n ? 2 * (n - 1) - i : i);
}

// Row buffers of the vertical 3-row sums of x, y, x*y and (x - y)^2 for one output row.
// (x - y)^2 instead of x^2 and y^2: see terms().
struct RowSums {
  float *x, *y, *xy, *dd;
};

// The vertical sums for output row r of one plane: rows r-1, r, r+1 through the reflection.
inline void vertical_sums(const float* xp, const float* yp, int64_t r, int64_t H, int64_t W,
                          const RowSums& v) {
  const float* xa = xp + reflect(r - 1, H) * W;
  const float* xb = xp + r * W;
  const float* xc = xp + reflect(r + 1, H) * W;
  const float* ya = yp + reflect(r - 1, H) * W;
  const float* yb = yp + r * W;
  const float* yc = yp + reflect(r + 1, H) * W;
#pragma omp simd
  for (int64_t j = 0; j < W; ++j) {
    const float a = xa[j], b = xb[j], c = xc[j], d = ya[j], e = yb[j], f = yc[j];
    v.x[j] = a + b + c;
    v.y[j] = d + e + f;
    v.xy[j] = a * d + b * e + c * f;
    v.dd[j] = (a - d) * (a - d) + (b - e) * (b - e) + (c - f) * (c - f);
  }
}

// The window means of column j (neighbours jl, jr already reflected): mu_x, mu_y, mean(xy),
// mean((x - y)^2).
struct Window {
  float mx, my, exy, edd;
};
inline Window window(const RowSums& v, int64_t jl, int64_t j, int64_t jr) {
  return {(v.x[jl] + v.x[j] + v.x[jr]) * kNinth, (v.y[jl] + v.y[j] + v.y[jr]) * kNinth,
          (v.xy[jl] + v.xy[j] + v.xy[jr]) * kNinth, (v.dd[jl] + v.dd[j] + v.dd[jr]) * kNinth};
}

// SSIM's four factors: SSIM = (A1 * A2) / (B1 * B2), with
//   A1 = 2 mu_x mu_y + C1, A2 = 2 sigma_xy + C2,
//   B1 = mu_x^2 + mu_y^2 + C1, B2 = sigma_x + sigma_y + C2.
// B1 and B2 are computed as A1 and A2 plus what they exceed them by: B1 - A1 = (mu_x - mu_y)^2
// and B2 - A2 = sigma_x + sigma_y - 2 sigma_xy = mean((x - y)^2) - (mu_x - mu_y)^2. The same
// values, but when x == y both excesses are exactly 0 whatever FMA contraction the compiler
// chooses, so SSIM is exactly 1 and the loss exactly 0 (as in PyTorch's unfused chain).
struct Terms {
  float A1, A2, B1, B2;
};
inline Terms terms(const Window& w) {
  const float mxy = w.mx * w.my, d = w.mx - w.my;
  const float A1 = 2.f * mxy + kC1;
  const float A2 = 2.f * (w.exy - mxy) + kC2;
  return {A1, A2, A1 + d * d, A2 + (w.edd - d * d)};
}

inline float loss(const Window& w) {
  const Terms t = terms(w);
  const float l = (1.f - (t.A1 * t.A2) / (t.B1 * t.B2)) * 0.5f;
  return std::min(std::max(l, 0.f), 1.f);
}

// The four per-pixel maps of the backward, for upstream gradient g, already divided by 9 (the
// window mean's factor): d/dmu_x, d/dmu_y, d/dmean(x^2) (= d/dmean(y^2)), d/dmean(xy).
struct Maps {
  float *mx, *my, *e2, *exy;
};
inline void pixel_maps(const Window& w, float g, const Maps& m, int64_t j) {
  const Terms t = terms(w);
  const float inv_d = 1.f / (t.B1 * t.B2);
  const float S = (t.A1 * t.A2) / (t.B1 * t.B2);
  const float l = (1.f - S) * 0.5f;
  const float k = (l >= 0.f && l <= 1.f) ? -0.5f * kNinth * g : 0.f;  // dL/dSSIM, times 1/9
  const float a1 = k * t.A2 * inv_d;                                  // dL/dA1
  const float a2 = k * t.A1 * inv_d;                                  // dL/dA2
  const float ks = k * S * inv_d;
  const float b1 = -ks * t.B2;  // dL/dB1 = -k S / B1
  const float b2 = -ks * t.B1;  // dL/dB2 = -k S / B2
  // Differentiated in the textbook variables (the same function as terms() computes):
  // A1 = 2 mx my + C1, A2 = 2 (exy - mx my) + C2, B1 = mx^2 + my^2 + C1,
  // B2 = exx - mx^2 + eyy - my^2 + C2, with exx = mean(x^2), eyy = mean(y^2).
  const float p = a1 - a2, q = b1 - b2;
  m.mx[j] = 2.f * (w.my * p + w.mx * q);
  m.my[j] = 2.f * (w.mx * p + w.my * q);
  m.e2[j] = b2;
  m.exy[j] = 2.f * a2;
}

// Transpose of the reflected horizontal 3-tap sum f[j] = v[r(j-1)] + v[j] + v[r(j+1)]:
// h[j] = c_l * m[j-1] + m[j] + c_r * m[j+1], where c_l is 0 at j = 0 and 2 at j = 1 (column 1 is
// also column -1's source), c_r is 0 at j = W-1 and 2 at j = W-2, and both are 1 elsewhere.
inline void box_adjoint_row(const float* m, float* h, int64_t W) {
  auto edge = [&](int64_t j) {
    float s = m[j];
    if (j > 0) s += (j == 1 ? 2.f : 1.f) * m[j - 1];
    if (j < W - 1) s += (j == W - 2 ? 2.f : 1.f) * m[j + 1];
    h[j] = s;
  };
  const int64_t lo = std::min<int64_t>(2, W), hi = std::max<int64_t>(lo, W - 2);
  for (int64_t j = 0; j < lo; ++j) edge(j);
#pragma omp simd
  for (int64_t j = 2; j < hi; ++j) h[j] = m[j - 1] + m[j] + m[j + 1];
  for (int64_t j = hi; j < W; ++j) edge(j);
}

inline int64_t padded(int64_t W) {
  return (W + 15) / 16 * 16;
}  // 64-byte aligned row buffers

// Backward of rows [a, b) of one plane. Keeps a ring of three rows of horizontally transposed
// maps (rows u-1, u, u+1), so each map row is computed once per band (plus one halo row at each
// end of the band) and never written to a full-size scratch.
void backward_band(const float* xp, const float* yp, const float* gp, float* dxp, float* dyp,
                   int64_t a, int64_t b, int64_t H, int64_t W, float* buf) {
  const int64_t Ws = padded(W);
  const RowSums v{buf, buf + Ws, buf + 2 * Ws, buf + 3 * Ws};
  const Maps m{buf + 4 * Ws, buf + 5 * Ws, buf + 6 * Ws, buf + 7 * Ws};
  float* ring = buf + 8 * Ws;  // [3 slots][4 maps][Ws]
  auto slot = [&](int64_t r, int q) { return ring + ((r % 3) * 4 + q) * Ws; };

  auto compute_row = [&](int64_t r) {
    vertical_sums(xp, yp, r, H, W, v);
    const float* g = gp + r * W;
    pixel_maps(window(v, 1, 0, 1), g[0], m, 0);
#pragma omp simd
    for (int64_t j = 1; j < W - 1; ++j) pixel_maps(window(v, j - 1, j, j + 1), g[j], m, j);
    pixel_maps(window(v, W - 2, W - 1, W - 2), g[W - 1], m, W - 1);
    box_adjoint_row(m.mx, slot(r, 0), W);
    box_adjoint_row(m.my, slot(r, 1), W);
    box_adjoint_row(m.e2, slot(r, 2), W);
    box_adjoint_row(m.exy, slot(r, 3), W);
  };

  if (a > 0) compute_row(a - 1);
  compute_row(a);
  for (int64_t u = a; u < b; ++u) {
    if (u + 1 < H) compute_row(u + 1);
    // Vertical transpose, with the same coefficients as box_adjoint_row. A missing neighbour row
    // gets coefficient 0 (and row u's buffers as a harmless stand-in).
    const float cm = u == 0 ? 0.f : (u == 1 ? 2.f : 1.f);
    const float cp = u == H - 1 ? 0.f : (u == H - 2 ? 2.f : 1.f);
    const int64_t um = u > 0 ? u - 1 : u, up = u + 1 < H ? u + 1 : u;
    const float *m0 = slot(um, 0), *c0 = slot(u, 0), *p0 = slot(up, 0);  // d/dmu_x
    const float *m1 = slot(um, 1), *c1 = slot(u, 1), *p1 = slot(up, 1);  // d/dmu_y
    const float *m2 = slot(um, 2), *c2 = slot(u, 2), *p2 = slot(up, 2);  // d/dmean(x^2)
    const float *m3 = slot(um, 3), *c3 = slot(u, 3), *p3 = slot(up, 3);  // d/dmean(xy)
    const float* xr = xp + u * W;
    const float* yr = yp + u * W;
    if (dxp != nullptr) {
      float* d = dxp + u * W;
#pragma omp simd
      for (int64_t j = 0; j < W; ++j) {
        const float tmx = cm * m0[j] + c0[j] + cp * p0[j];
        const float te2 = cm * m2[j] + c2[j] + cp * p2[j];
        const float txy = cm * m3[j] + c3[j] + cp * p3[j];
        d[j] = tmx + 2.f * xr[j] * te2 + yr[j] * txy;
      }
    }
    if (dyp != nullptr) {
      float* d = dyp + u * W;
#pragma omp simd
      for (int64_t j = 0; j < W; ++j) {
        const float tmy = cm * m1[j] + c1[j] + cp * p1[j];
        const float te2 = cm * m2[j] + c2[j] + cp * p2[j];
        const float txy = cm * m3[j] + c3[j] + cp * p3[j];
        d[j] = tmy + 2.f * yr[j] * te2 + xr[j] * txy;
      }
    }
  }
}

}  // namespace

void ssim_loss_forward(const float* x, const float* y, float* out, int64_t P, int64_t H,
                       int64_t W) {
  const int64_t Ws = padded(W);
  Scratch scratch(omp_get_max_threads() * 4 * Ws);  // per thread: the four row sums
  // Parallel over all rows of all planes, so batch 1 (3 planes) keeps both cores busy.
#pragma omp parallel for schedule(static)
  for (int64_t row = 0; row < P * H; ++row) {
    const int64_t p = row / H, r = row % H;
    float* buf = scratch.data() + omp_get_thread_num() * 4 * Ws;
    const RowSums v{buf, buf + Ws, buf + 2 * Ws, buf + 3 * Ws};
    vertical_sums(x + p * H * W, y + p * H * W, r, H, W, v);
    float* o = out + row * W;
    o[0] = loss(window(v, 1, 0, 1));
#pragma omp simd
    for (int64_t j = 1; j < W - 1; ++j) o[j] = loss(window(v, j - 1, j, j + 1));
    o[W - 1] = loss(window(v, W - 2, W - 1, W - 2));
  }
}

void ssim_loss_backward(const float* x, const float* y, const float* gout, float* dx, float* dy,
                        int64_t P, int64_t H, int64_t W) {
  if (dx == nullptr && dy == nullptr) return;
  const int64_t per_thread = 20 * padded(W);  // 4 row sums + 4 maps + 3 x 4 ring rows
  Scratch scratch(omp_get_max_threads() * per_thread);
  // The P*H rows, flattened, are cut into one contiguous range per thread; a range that crosses
  // planes becomes one band per plane. Each band recomputes one halo row at either end.
#pragma omp parallel
  {
    const int64_t nt = omp_get_num_threads(), t = omp_get_thread_num();
    const int64_t begin = P * H * t / nt, end = P * H * (t + 1) / nt;
    float* buf = scratch.data() + t * per_thread;
    for (int64_t g = begin; g < end;) {
      const int64_t p = g / H, a = g % H, b = std::min(H, a + (end - g));
      const int64_t off = p * H * W;
      backward_band(x + off, y + off, gout + off, dx ? dx + off : nullptr, dy ? dy + off : nullptr,
                    a, b, H, W, buf);
      g += b - a;
    }
  }
}

}  // namespace kernels
}  // namespace dd
