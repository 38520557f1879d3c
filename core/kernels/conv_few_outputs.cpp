// Direct convolution for very few output channels. See conv_few_outputs.h for why and how.
#include "core/kernels/conv_few_outputs.h"

#include <cstring>

#include "core/kernels/simd.h"

namespace dd {

bool conv2d_few_outputs_applies(const Conv2dShape& s) {
  return s.Cout <= kFewOutputsMaxCout && s.stride == 1 && s.padding == 0 && s.dilation == 1 &&
         s.kH * s.kW <= kFewOutputsMaxTaps && s.H >= s.kH && s.W >= s.kW;
}

// y [N, Cout, Ho, Wo]: one output row (n, oh) per work item, all its Cout channels, the taps
// outside the loop along the row.
void conv2d_few_outputs_forward(const float* x, const float* w, const float* bias, float* y,
                                const Conv2dShape& s) {
  const int64_t N = s.N, Cin = s.Cin, H = s.H, W = s.W, Cout = s.Cout, kH = s.kH, kW = s.kW;
  const int64_t Ho = s.Ho(), Wo = s.Wo();
#pragma omp parallel for schedule(static) if (N * Ho * Wo * Cin >= 16384)
  for (int64_t row = 0; row < N * Ho; ++row) {
    const int64_t n = row / Ho, oh = row % Ho;
    for (int64_t o = 0; o < Cout; ++o) {
      float* yr = y + ((n * Cout + o) * Ho + oh) * Wo;
      const float b = bias ? bias[o] : 0.f;
      for (int64_t ow = 0; ow < Wo; ++ow) yr[ow] = b;
      for (int64_t c = 0; c < Cin; ++c) {
        for (int64_t kh = 0; kh < kH; ++kh) {
          const float* xr = x + ((n * Cin + c) * H + oh + kh) * W;
          const float* wk = w + ((o * Cin + c) * kH + kh) * kW;
          for (int64_t kw = 0; kw < kW; ++kw) {
            const float wv = wk[kw];
            const float* xs = xr + kw;
#pragma omp simd
            for (int64_t ow = 0; ow < Wo; ++ow) yr[ow] += wv * xs[ow];
          }
        }
      }
    }
  }
}

// dx [N, Cin, H, W]: one input plane (n, c) per work item; each row of dy is spread over the
// kH rows of dx it reaches.
void conv2d_few_outputs_backward_input(const float* dy, const float* w, float* dx,
                                       const Conv2dShape& s) {
  const int64_t N = s.N, Cin = s.Cin, H = s.H, W = s.W, Cout = s.Cout, kH = s.kH, kW = s.kW;
  const int64_t Ho = s.Ho(), Wo = s.Wo();
#pragma omp parallel for schedule(static) if (N * Cin * H * W >= 16384)
  for (int64_t plane = 0; plane < N * Cin; ++plane) {
    const int64_t n = plane / Cin, c = plane % Cin;
    float* dxp = dx + plane * H * W;
    std::memset(dxp, 0, static_cast<size_t>(H * W) * sizeof(float));
    for (int64_t oh = 0; oh < Ho; ++oh) {
      for (int64_t o = 0; o < Cout; ++o) {
        const float* dyr = dy + ((n * Cout + o) * Ho + oh) * Wo;
        for (int64_t kh = 0; kh < kH; ++kh) {
          float* dxr = dxp + (oh + kh) * W;
          const float* wk = w + ((o * Cin + c) * kH + kh) * kW;
          for (int64_t kw = 0; kw < kW; ++kw) {
            const float wv = wk[kw];
            float* dst = dxr + kw;
#pragma omp simd
            for (int64_t ow = 0; ow < Wo; ++ow) dst[ow] += wv * dyr[ow];
          }
        }
      }
    }
  }
}

// dw [Cout, Cin, kH, kW]: one input channel per work item, one vector accumulator per weight of
// it (at most 4 x 9), 16 columns of a row at a time; lanes past the row's end are masked off.
void conv2d_few_outputs_backward_weight(const float* dy, const float* x, float* dw, float* db,
                                        const Conv2dShape& s) {
  const int64_t N = s.N, Cin = s.Cin, H = s.H, W = s.W, Cout = s.Cout, kH = s.kH, kW = s.kW;
  const int64_t Ho = s.Ho(), Wo = s.Wo(), kk = kH * kW;
#pragma omp parallel for schedule(static) if (N * Ho * Wo * Cin >= 16384)
  for (int64_t c = 0; c < Cin; ++c) {
    simd::f32x16 acc[kFewOutputsMaxCout * kFewOutputsMaxTaps];
    for (int64_t a = 0; a < Cout * kk; ++a) acc[a] = simd::zero();
    for (int64_t n = 0; n < N; ++n) {
      for (int64_t oh = 0; oh < Ho; ++oh) {
        const float* xr = x + ((n * Cin + c) * H + oh) * W;  // rows oh .. oh + kH - 1
        for (int64_t o = 0; o < Cout; ++o) {
          const float* dyr = dy + ((n * Cout + o) * Ho + oh) * Wo;
          simd::f32x16* acc_o = acc + o * kk;
          for (int64_t ow = 0; ow < Wo; ow += 16) {
            // Masked loads read no element past the row: ow + kw + lane < Wo + kW - 1 = W.
            const simd::mask16 m = simd::lanes(Wo - ow);
            const simd::f32x16 g = simd::load_masked(m, dyr + ow);
            for (int64_t kh = 0; kh < kH; ++kh) {
              const float* xs = xr + kh * W + ow;
              for (int64_t kw = 0; kw < kW; ++kw) {
                simd::f32x16& a = acc_o[kh * kW + kw];
                a = simd::fmadd(g, simd::load_masked(m, xs + kw), a);
              }
            }
          }
        }
      }
    }
    // Each weight's 16 lanes summed in a fixed order (_mm512_reduce_add_ps would do, but GCC 12
    // warns falsely about its internals).
    alignas(64) float lane[16];
    for (int64_t o = 0; o < Cout; ++o) {
      for (int64_t t = 0; t < kk; ++t) {
        simd::store(lane, acc[o * kk + t]);
        float sum = 0.f;
        for (float v : lane) sum += v;
        dw[(o * Cin + c) * kk + t] = sum;
      }
    }
  }
  if (db) conv2d_backward_bias(dy, db, s);
}

}  // namespace dd
