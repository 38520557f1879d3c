// Differentiable pooling and reflection padding: argument checks, the kernels of
// core/kernels/pool.h, and the backward closures. Max pooling saves its argmax indices (one float
// per output) rather than recomputing them.
#include "core/kernels/pool.h"
#include "core/autograd.h"
#include "core/ops.h"
#include "core/profile.h"

namespace dd {
namespace {

struct PoolGeometry {
  int64_t P, H, W, Ho, Wo;
};

PoolGeometry pool_geometry(const char* op, const Tensor& x, int kernel, int stride, int padding) {
  DD_CHECK(x.dim() == 4, op, ": x must be 4-d [N, C, H, W], got ", x.shape_str());
  DD_CHECK(kernel >= 1 && stride >= 1 && padding >= 0, op,
           ": kernel and stride must be >= 1 and padding >= 0, got kernel ", kernel, ", stride ",
           stride, ", padding ", padding);
  // As PyTorch: a window must never lie entirely in the padding.
  DD_CHECK(padding <= kernel / 2, op, ": padding must be at most half the kernel, got padding ",
           padding, " for kernel ", kernel);
  const int64_t H = x.size(2), W = x.size(3);
  const int64_t Ho = (H + 2 * padding - kernel) / stride + 1;
  const int64_t Wo = (W + 2 * padding - kernel) / stride + 1;
  DD_CHECK(H + 2 * padding >= kernel && W + 2 * padding >= kernel, op,
           ": output would be empty for input ", x.shape_str(), " with kernel ", kernel,
           ", stride ", stride, ", padding ", padding);
  return {x.size(0) * x.size(1), H, W, Ho, Wo};
}

}  // namespace

Tensor max_pool2d(const Tensor& x_in, int kernel, int stride, int padding) {
  const profile::Scope profile_scope("max_pool2d");
  const PoolGeometry g = pool_geometry("max_pool2d", x_in, kernel, stride, padding);
  // The argmax is stored as an exact float: plane indices must stay below 2^24.
  DD_CHECK(g.H * g.W <= (int64_t{1} << 24), "max_pool2d: planes of more than 2^24 pixels are not ",
           "supported, got ", x_in.shape_str());
  const Tensor x = x_in.detach().contiguous();
  const Shape out_shape = {x.size(0), x.size(1), g.Ho, g.Wo};
  Tensor out = Tensor::empty(out_shape), argmax = Tensor::empty(out_shape);
  kernels::max_pool2d_forward(x.data(), out.data(), argmax.data(), g.P, g.H, g.W, g.Ho, g.Wo,
                              kernel, stride, padding);
  record("max_pool2d", out, {x_in},
         [argmax, g, in_shape = x.shape()](const Tensor& gr, const Needs&) {
           const Tensor dy = gr.contiguous();
           Tensor dx = Tensor::empty(in_shape);
           kernels::max_pool2d_backward(dy.data(), argmax.data(), dx.data(), g.P, g.H, g.W, g.Ho,
                                        g.Wo);
           return Grads{dx};
         });
  return out;
}

Tensor avg_pool2d(const Tensor& x_in, int kernel, int stride, int padding) {
  const profile::Scope profile_scope("avg_pool2d");
  const PoolGeometry g = pool_geometry("avg_pool2d", x_in, kernel, stride, padding);
  const Tensor x = x_in.detach().contiguous();
  Tensor out = Tensor::empty({x.size(0), x.size(1), g.Ho, g.Wo});
  kernels::avg_pool2d_forward(x.data(), out.data(), g.P, g.H, g.W, g.Ho, g.Wo, kernel, stride,
                              padding);
  record("avg_pool2d", out, {x_in},
         [g, kernel, stride, padding, in_shape = x.shape()](const Tensor& gr, const Needs&) {
           const Tensor dy = gr.contiguous();
           Tensor dx = Tensor::empty(in_shape);
           kernels::avg_pool2d_backward(dy.data(), dx.data(), g.P, g.H, g.W, g.Ho, g.Wo, kernel,
                                        stride, padding);
           return Grads{dx};
         });
  return out;
}

Tensor reflection_pad2d(const Tensor& x_in, int pad) {
  const profile::Scope profile_scope("reflection_pad2d");
  DD_CHECK(x_in.dim() == 4, "reflection_pad2d: x must be 4-d [N, C, H, W], got ", x_in.shape_str());
  const int64_t N = x_in.size(0), C = x_in.size(1), H = x_in.size(2), W = x_in.size(3);
  DD_CHECK(pad >= 0, "reflection_pad2d: pad must be >= 0, got ", pad);
  DD_CHECK(pad < H && pad < W, "reflection_pad2d: pad must be < H and < W, got pad ", pad,
           " for input ", x_in.shape_str(), " (H = ", H, ", W = ", W, ")");
  const Tensor x = x_in.detach().contiguous();
  Tensor out = Tensor::empty({N, C, H + 2 * pad, W + 2 * pad});
  kernels::reflection_pad2d_forward(x.data(), out.data(), N * C, H, W, pad);
  record("reflection_pad2d", out, {x_in},
         [pad, in_shape = x.shape()](const Tensor& gr, const Needs&) {
           const Tensor dy = gr.contiguous();
           Tensor dx = Tensor::empty(in_shape);
           kernels::reflection_pad2d_backward(dy.data(), dx.data(), in_shape[0] * in_shape[1],
                                              in_shape[2], in_shape[3], pad);
           return Grads{dx};
         });
  return out;
}

}  // namespace dd
