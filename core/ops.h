// The differentiable ops of the engine. Each pairs a raw kernel (core/kernels/) with its backward
// (core/ops/). Shapes are NCHW; broadcasting follows NumPy/PyTorch rules.
// Every op checks its arguments and throws dd::Error naming the op, the expected and the received
// shapes.
#pragma once

#include <utility>
#include <vector>

#include "core/kernels/conv.h"
#include "core/tensor.h"

namespace dd {

// ---- elementwise (broadcasting) : core/ops/elementwise.cpp ----
Tensor add(const Tensor& a, const Tensor& b);
Tensor sub(const Tensor& a, const Tensor& b);
Tensor mul(const Tensor& a, const Tensor& b);
Tensor div(const Tensor& a, const Tensor& b);
// minimum/maximum as PyTorch's: a NaN on either side gives NaN; the gradient goes to the smaller
// (larger) side, split in halves on a tie (each side gets the whole gradient where either is NaN).
Tensor minimum(const Tensor& a, const Tensor& b);
Tensor maximum(const Tensor& a, const Tensor& b);
Tensor pow(const Tensor& a, float exponent);
Tensor add(const Tensor& a, float b);
Tensor mul(const Tensor& a, float b);
Tensor neg(const Tensor& a);
Tensor exp(const Tensor& a);
Tensor log(const Tensor& a);
Tensor abs(const Tensor& a);  // subgradient 0 at 0
Tensor sqrt(const Tensor& a);
// clamp's gradient is 1 on [lo, hi], the bounds included (PyTorch's), and 0 outside.
Tensor clamp(const Tensor& a, float lo, float hi);
Tensor relu(const Tensor& a);
Tensor elu(const Tensor& a, float alpha = 1.f);
Tensor sigmoid(const Tensor& a);
// where(cond, a, b): a where cond != 0, else b. cond carries no gradient.
Tensor where(const Tensor& cond, const Tensor& a, const Tensor& b);
// Comparisons give 0/1 masks, not differentiable.
Tensor gt(const Tensor& a, const Tensor& b);
Tensor lt(const Tensor& a, const Tensor& b);
Tensor gt(const Tensor& a, float b);
Tensor lt(const Tensor& a, float b);

inline Tensor operator+(const Tensor& a, const Tensor& b) {
  return add(a, b);
}
inline Tensor operator-(const Tensor& a, const Tensor& b) {
  return sub(a, b);
}
inline Tensor operator*(const Tensor& a, const Tensor& b) {
  return mul(a, b);
}
inline Tensor operator/(const Tensor& a, const Tensor& b) {
  return div(a, b);
}
inline Tensor operator-(const Tensor& a) {
  return neg(a);
}
inline Tensor operator+(const Tensor& a, float b) {
  return add(a, b);
}
inline Tensor operator-(const Tensor& a, float b) {
  return add(a, -b);
}
inline Tensor operator*(const Tensor& a, float b) {
  return mul(a, b);
}
inline Tensor operator/(const Tensor& a, float b) {
  return mul(a, 1.f / b);
}
inline Tensor operator*(float a, const Tensor& b) {
  return mul(b, a);
}
inline Tensor operator+(float a, const Tensor& b) {
  return add(b, a);
}
inline Tensor operator-(float a, const Tensor& b) {
  return add(neg(b), a);
}

// Sums `grad` over the broadcast dims so that it has `shape` (the backward of broadcasting).
Tensor sum_to(const Tensor& grad, const Shape& shape);

// ---- reductions : core/ops/reduce.cpp ----
Tensor sum(const Tensor& a);  // all elements -> scalar []
Tensor sum(const Tensor& a, const Shape& dims, bool keepdim = false);
Tensor mean(const Tensor& a);
Tensor mean(const Tensor& a, const Shape& dims, bool keepdim = false);
// min/max over one dim: values (differentiable, gradient to the first extremum) and indices
// (float holding exact integers, no gradient). As in PyTorch, a NaN wins: the first NaN of a row is
// its value and index.
std::pair<Tensor, Tensor> min(const Tensor& a, int64_t dim, bool keepdim = false);
std::pair<Tensor, Tensor> max(const Tensor& a, int64_t dim, bool keepdim = false);
Tensor argmin(const Tensor& a, int64_t dim, bool keepdim = false);
Tensor argmax(const Tensor& a, int64_t dim, bool keepdim = false);
// The first of `tensors` (in order) that holds a NaN or an Inf, and that element; tensor -1 when
// every element is finite (a sum would also flag finite values whose total overflows). One pass
// over the elements, the tensors shared among the threads; no gradient. Undefined tensors are
// skipped.
struct NonFinite {
  int64_t tensor = -1;
  float value = 0.f;
};
NonFinite first_non_finite(const std::vector<Tensor>& tensors);

// ---- linear algebra : core/ops/matmul.cpp ----
// [M, K] x [K, N] -> [M, N], or batched [B, M, K] x [B, K, N] -> [B, M, N].
Tensor matmul(const Tensor& a, const Tensor& b);

// ---- joining and indexing : core/ops/join.cpp ----
Tensor concat(const std::vector<Tensor>& tensors, int64_t dim);
Tensor stack(const std::vector<Tensor>& tensors, int64_t dim);
// The elements of `a` where mask != 0, as a 1-d tensor in row-major order. mask has a's shape
// (or broadcasts to it); the gradient scatters back.
Tensor masked_select(const Tensor& a, const Tensor& mask);

// ---- convolution : core/ops/conv.cpp ----
// x [N, Cin, H, W], weight [Cout, Cin, kH, kW], bias [Cout] or undefined -> [N, Cout, Ho, Wo].
// With conv_precision() bf16 (see ConvPrecision in core/kernels/conv.h) each pass for which
// conv2d_bf16_pays runs with bf16 products, the others in float32; chosen at the forward call,
// for its backward too.
Tensor conv2d(const Tensor& x, const Tensor& weight, const Tensor& bias = Tensor(), int stride = 1,
              int padding = 0, int dilation = 1);

// The process-wide precision of conv2d's products: fp32 unless a ConvPrecisionGuard is alive.
ConvPrecision conv_precision();
// Throws for bf16 on a build or CPU without AVX512-BF16, naming what is missing.
void require_conv_precision(ConvPrecision precision);
// Sets the precision for its scope (after require_conv_precision) and restores the previous one
// on leaving it.
class ConvPrecisionGuard {
 public:
  explicit ConvPrecisionGuard(ConvPrecision precision);
  ~ConvPrecisionGuard();
  ConvPrecisionGuard(const ConvPrecisionGuard&) = delete;
  ConvPrecisionGuard& operator=(const ConvPrecisionGuard&) = delete;

 private:
  ConvPrecision previous_;
};
// "fp32" or "bf16" -> the precision; anything else throws, naming the accepted values.
ConvPrecision parse_conv_precision(const std::string& name);

// ---- normalisation : core/ops/norm.cpp ----
// x [N, C, H, W]; gamma, beta, running_mean, running_var [C]. training: batch statistics (biased
// variance for normalising, unbiased for the running update, as PyTorch) and the running buffers
// updated in place with `momentum`; eval: the running statistics.
Tensor batch_norm2d(const Tensor& x, const Tensor& gamma, const Tensor& beta, Tensor& running_mean,
                    Tensor& running_var, bool training, float momentum = 0.1f, float eps = 1e-5f);
// relu(batch_norm2d(...)) in one pass over memory, with the backward of both in one pass.
Tensor batch_norm2d_relu(const Tensor& x, const Tensor& gamma, const Tensor& beta,
                         Tensor& running_mean, Tensor& running_var, bool training,
                         float momentum = 0.1f, float eps = 1e-5f);

// ---- pooling and padding : core/ops/pool.cpp ----
Tensor max_pool2d(const Tensor& x, int kernel, int stride, int padding);  // padding is -inf
Tensor avg_pool2d(const Tensor& x, int kernel, int stride, int padding);  // zero pad, counted
Tensor reflection_pad2d(const Tensor& x, int pad);                        // pad < H and pad < W

// ---- resampling : core/ops/sample.cpp ----
Tensor upsample_nearest2d(const Tensor& x, int scale);  // integer factor
Tensor upsample_bilinear2d(const Tensor& x, int64_t out_h, int64_t out_w, bool align_corners);
enum class Padding { Zeros, Border };
// x [N, C, H, W], grid [N, Ho, Wo, 2] of (x, y) in [-1, 1] -> [N, C, Ho, Wo], bilinear.
// Gradients flow to x and to grid.
Tensor grid_sample(const Tensor& x, const Tensor& grid, Padding padding, bool align_corners);

// ---- SSIM : core/ops/ssim.cpp ----
// Monodepth2's SSIM loss map, one fused kernel: clamp((1 - SSIM(x, y)) / 2, 0, 1) per pixel and
// channel, with 3x3 mean windows over a reflection padding of 1, C1 = 0.01^2, C2 = 0.03^2.
// x, y [N, C, H, W] -> [N, C, H, W]. Gradients to both.
Tensor ssim_loss(const Tensor& x, const Tensor& y);

}  // namespace dd
