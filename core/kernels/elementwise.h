// Elementwise maps over tensors: the raw loops behind every pointwise op and its backward.
// Contiguous operands of one shape take a flat loop (vectorised by the compiler, split between
// threads); anything else (broadcast, permuted or narrowed views) goes through strided_for_each,
// whose runs take a vectorisable loop too when every operand is unit-stride along them (or, for
// binary maps, one operand is broadcast along them).
// These take Tensors but only to read their layout; they do no autograd.
#pragma once

#include <cstdint>

#include "core/kernels/strided.h"
#include "core/tensor.h"

namespace dd {

// Threads pay off above about this many elements for a cheap pointwise op.
constexpr int64_t kParallelElements = 32768;

// The broadcast shape of a and b (NumPy rules); throws naming `op` and both shapes.
Shape broadcast_shapes(const Shape& a, const Shape& b, const char* op);

// out[i] = f(a[i]); out is a new contiguous tensor of a's shape.
template <typename F>
Tensor unary_map(const Tensor& a, F f) {
  Tensor out = Tensor::empty(a.shape());
  float* o = out.data();
  if (a.is_contiguous()) {
    const float* x = a.data();
    const int64_t n = a.numel();
#pragma omp parallel for simd schedule(static) if (n >= kParallelElements)
    for (int64_t i = 0; i < n; ++i) o[i] = f(x[i]);
    return out;
  }
  const float* x = a.data();
  strided_for_each<2>(a.shape(), {&out.strides(), &a.strides()},
                      [&](const int64_t* off, int64_t n, const int64_t* inner) {
                        if (inner[0] == 1 && inner[1] == 1) {
                          float* op = o + off[0];
                          const float* xp = x + off[1];
#pragma omp simd
                          for (int64_t i = 0; i < n; ++i) op[i] = f(xp[i]);
                          return;
                        }
                        for (int64_t i = 0; i < n; ++i) {
                          o[off[0] + i * inner[0]] = f(x[off[1] + i * inner[1]]);
                        }
                      });
  return out;
}

// out[i] = f(a[i], b[i]) with a and b broadcast to their common shape (named `op` in errors).
template <typename F>
Tensor binary_map(const Tensor& a, const Tensor& b, F f, const char* op) {
  const Shape shape = broadcast_shapes(a.shape(), b.shape(), op);
  Tensor out = Tensor::empty(shape);
  float* o = out.data();
  if (a.shape() == shape && b.shape() == shape && a.is_contiguous() && b.is_contiguous()) {
    const float* x = a.data();
    const float* y = b.data();
    const int64_t n = out.numel();
#pragma omp parallel for simd schedule(static) if (n >= kParallelElements)
    for (int64_t i = 0; i < n; ++i) o[i] = f(x[i], y[i]);
    return out;
  }
  const Tensor ae = a.detach().expand(shape), be = b.detach().expand(shape);
  const float* x = ae.data();
  const float* y = be.data();
  strided_for_each<3>(shape, {&out.strides(), &ae.strides(), &be.strides()},
                      [&](const int64_t* off, int64_t n, const int64_t* inner) {
                        float* op = o + off[0];
                        const float* xp = x + off[1];
                        const float* yp = y + off[2];
                        if (inner[0] == 1 && inner[1] == 1 && inner[2] == 1) {
#pragma omp simd
                          for (int64_t i = 0; i < n; ++i) op[i] = f(xp[i], yp[i]);
                        } else if (inner[0] == 1 && inner[1] == 1 && inner[2] == 0) {
                          const float yv = *yp;  // b broadcast along the run
#pragma omp simd
                          for (int64_t i = 0; i < n; ++i) op[i] = f(xp[i], yv);
                        } else if (inner[0] == 1 && inner[1] == 0 && inner[2] == 1) {
                          const float xv = *xp;  // a broadcast along the run
#pragma omp simd
                          for (int64_t i = 0; i < n; ++i) op[i] = f(xv, yp[i]);
                        } else {
                          for (int64_t i = 0; i < n; ++i)
                            op[i * inner[0]] = f(xp[i * inner[1]], yp[i * inner[2]]);
                        }
                      });
  return out;
}

// out[i] = f(a[i], b[i], c[i]), all three broadcast to a common shape.
template <typename F>
Tensor ternary_map(const Tensor& a, const Tensor& b, const Tensor& c, F f, const char* op) {
  const Shape shape = broadcast_shapes(broadcast_shapes(a.shape(), b.shape(), op), c.shape(), op);
  Tensor out = Tensor::empty(shape);
  float* o = out.data();
  if (a.shape() == shape && b.shape() == shape && c.shape() == shape && a.is_contiguous() &&
      b.is_contiguous() && c.is_contiguous()) {
    const float* x = a.data();
    const float* y = b.data();
    const float* z = c.data();
    const int64_t n = out.numel();
#pragma omp parallel for simd schedule(static) if (n >= kParallelElements)
    for (int64_t i = 0; i < n; ++i) o[i] = f(x[i], y[i], z[i]);
    return out;
  }
  const Tensor ae = a.detach().expand(shape), be = b.detach().expand(shape),
               ce = c.detach().expand(shape);
  const float* x = ae.data();
  const float* y = be.data();
  const float* z = ce.data();
  strided_for_each<4>(shape, {&out.strides(), &ae.strides(), &be.strides(), &ce.strides()},
                      [&](const int64_t* off, int64_t n, const int64_t* inner) {
                        float* op = o + off[0];
                        const float* xp = x + off[1];
                        const float* yp = y + off[2];
                        const float* zp = z + off[3];
                        if (inner[0] == 1 && inner[1] == 1 && inner[2] == 1 && inner[3] == 1) {
#pragma omp simd
                          for (int64_t i = 0; i < n; ++i) op[i] = f(xp[i], yp[i], zp[i]);
                          return;
                        }
                        for (int64_t i = 0; i < n; ++i) {
                          op[i * inner[0]] =
                              f(xp[i * inner[1]], yp[i * inner[2]], zp[i * inner[3]]);
                        }
                      });
  return out;
}

}  // namespace dd
