// Direct convolution for layers with very few output channels: the disparity heads (Cout 1),
// which the decoder runs after its own reflection padding (so stride 1, padding 0).
//
// Why: the im2col + GEMM path of conv.cpp vectorises along 16 output channels (dW) or 64
// columns (forward) and its micro-kernel broadcasts one scalar per output row; with one output
// row it does 1/16 of the work it pays for and packs the whole column matrix (Cin*9 x N*P) for
// it. The heads of the demo's step ran at 5-17 GFLOP/s there (profile.md, section "The
// convolutions by shape"). Here every pass is a loop along an output row with the kernel taps
// outside it: y and dx rows accumulate in L1, dW in one vector accumulator per weight.
//   forward   y[n,o,oh,:]          += w[o,c,kh,kw] * x[n,c,oh+kh, kw:]
//   dx        dx[n,c,oh+kh, kw:]   += w[o,c,kh,kw] * dy[n,o,oh,:]
//   dW        dw[o,c,kh,kw]         = sum over n, oh of dot(dy[n,o,oh,:], x[n,c,oh+kh, kw:])
// Threads own output rows (forward), input planes (dx) or input channels (dW): writes never
// overlap and each sum runs in the same order whatever the thread count.
#pragma once

#include "core/kernels/conv.h"

namespace dd {

constexpr int64_t kFewOutputsMaxCout = 4;
constexpr int64_t kFewOutputsMaxTaps = 9;  // kH * kW: up to 3x3

// Cout <= 4, stride 1, padding 0, dilation 1, at most 3x3 taps.
bool conv2d_few_outputs_applies(const Conv2dShape& s);

// The same contracts as conv2d_forward / conv2d_backward_input / conv2d_backward_weight.
void conv2d_few_outputs_forward(const float* x, const float* w, const float* bias, float* y,
                                const Conv2dShape& s);
void conv2d_few_outputs_backward_input(const float* dy, const float* w, float* dx,
                                       const Conv2dShape& s);
void conv2d_few_outputs_backward_weight(const float* dy, const float* x, float* dw, float* db,
                                        const Conv2dShape& s);

}  // namespace dd
