// 2-d convolution on raw float pointers (contiguous NCHW), forward and both backward passes.
//
// What it is: im2col + matrix multiply, the ggml/darknet way, with our own GEMM micro-kernels
// instead of a BLAS (AVX-512, or portable vectors where the target lacks it: simd.h). The column
// matrix is never materialised whole: each thread packs cache-sized tiles of it straight into the
// layout the micro-kernel reads, and the backward passes recompute those tiles from x instead of
// saving them.
//   forward          y     = W * cols(x)             [Cout, K] x [K, N*P]
//   backward input   stride 1: dx = the forward convolution of dy with W flipped and transposed;
//                    else dcols = W^T * dy, dx = col2im(dcols)
//   backward weight  dW    = dy * cols(x)^T,  db = sum dy
// with K = Cin*kH*kW and P = Ho*Wo; the columns of all N images sit side by side.
// Why not Eigen: one-threaded Eigen GEMM reaches about 145 GFLOP/s per core on these shapes here
// against 230 for a 6x64 register-blocked FMA kernel (the core's peak), and it needs the operands
// in its own packed form anyway; packing them ourselves lets im2col write that form directly.
// Threads: every kernel opens its own OpenMP parallel region and splits the work itself (columns,
// output channels, input channels or the reduction's K rows, whichever keeps writes disjoint and
// both cores busy at batch 1), so it never relies on a nested or library-internal thread pool.
// Layers with at most 4 output channels, stride 1 and no padding (the disparity heads) go to
// the direct loops of conv_few_outputs.h instead, where the GEMM would waste its vectors.
// What it is not: a direct (blocked-layout) convolution, nor grouped or asymmetric-stride
// convolution.
#pragma once

#include <cstdint>

namespace dd {

// How a convolution's products are computed. bf16 rounds both operands of every product to
// bfloat16 (8 significant bits) and accumulates in float32, as mixed-precision training does:
// twice the multiply-adds per cycle where the CPU has AVX512-BF16 (gemm_bf16.h). The kernels
// below do as told; the few-output direct loops (conv_few_outputs.h) stay float32 either way.
enum class ConvPrecision { fp32, bf16 };

// The geometry of one convolution and the precision of its products. Stride, zero padding and
// dilation are the same along H and W.
struct Conv2dShape {
  int64_t N = 1, Cin = 1, H = 1, W = 1;  // input x [N, Cin, H, W]
  int64_t Cout = 1, kH = 1, kW = 1;      // weight [Cout, Cin, kH, kW]
  int64_t stride = 1, padding = 0, dilation = 1;
  ConvPrecision precision = ConvPrecision::fp32;

  int64_t Ho() const { return (H + 2 * padding - dilation * (kH - 1) - 1) / stride + 1; }
  int64_t Wo() const { return (W + 2 * padding - dilation * (kW - 1) - 1) / stride + 1; }
  int64_t K() const { return Cin * kH * kW; }  // rows of the column matrix
  int64_t P() const { return Ho() * Wo(); }    // columns of the column matrix, per image
  // Multiply-adds counted as two, forward only; each backward pass (input, weight) costs the same.
  double flops() const { return 2.0 * N * Cout * P() * K(); }
};

// Whether bf16 makes a pass of this convolution faster (conv2d, the op, asks before each pass).
// The operands are converted to bfloat16 pairs on every call, and that pays only when each
// converted element feeds enough products: a reduction K of at least 256, the weights
// (converted whole) enough columns N*P, the batch's tiles enough channels (measured:
// docs/BENCHMARKS.md section 6).
enum class ConvPass { forward, input_grad, weight_grad };
bool conv2d_bf16_pays(const Conv2dShape& s, ConvPass pass);

// x [N, Cin, H, W], w [Cout, Cin, kH, kW], bias [Cout] or nullptr -> y [N, Cout, Ho, Wo]
// (overwritten).
void conv2d_forward(const float* x, const float* w, const float* bias, float* y,
                    const Conv2dShape& s);

// dy [N, Cout, Ho, Wo], w [Cout, Cin, kH, kW] -> dx [N, Cin, H, W] (overwritten).
void conv2d_backward_input(const float* dy, const float* w, float* dx, const Conv2dShape& s);

// dy [N, Cout, Ho, Wo], x [N, Cin, H, W] -> dw [Cout, Cin, kH, kW] (overwritten) and, if db is
// not nullptr, db [Cout] (overwritten). Summed over the batch.
void conv2d_backward_weight(const float* dy, const float* x, float* dw, float* db,
                            const Conv2dShape& s);

// dy [N, Cout, Ho, Wo] -> db [Cout] (overwritten): dy summed over N, Ho, Wo.
void conv2d_backward_bias(const float* dy, float* db, const Conv2dShape& s);

}  // namespace dd
