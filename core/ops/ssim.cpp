// Differentiable SSIM loss map: one fused forward kernel and one fused backward kernel
// (core/kernels/ssim.h). The backward recomputes the window statistics from x and y instead of
// saving five maps: that is cheaper than the memory traffic of keeping them.
#include "core/kernels/ssim.h"
#include "core/autograd.h"
#include "core/ops.h"
#include "core/profile.h"

namespace dd {

Tensor ssim_loss(const Tensor& x_in, const Tensor& y_in) {
  const profile::Scope profile_scope("ssim_loss");
  DD_CHECK(x_in.dim() == 4, "ssim_loss: x must be 4-d [N, C, H, W], got ", x_in.shape_str());
  DD_CHECK(x_in.shape() == y_in.shape(), "ssim_loss: x and y must have the same shape, got x ",
           x_in.shape_str(), " and y ", y_in.shape_str());
  const int64_t P = x_in.size(0) * x_in.size(1), H = x_in.size(2), W = x_in.size(3);
  // ReflectionPad2d(1) needs a row and a column to reflect onto.
  DD_CHECK(H >= 2 && W >= 2, "ssim_loss: H and W must be >= 2 (reflection padding of 1), got ",
           x_in.shape_str());
  const Tensor x = x_in.detach().contiguous(), y = y_in.detach().contiguous();
  Tensor out = Tensor::empty(x.shape());
  kernels::ssim_loss_forward(x.data(), y.data(), out.data(), P, H, W);
  record("ssim_loss", out, {x_in, y_in}, [x, y, P, H, W](const Tensor& g_in, const Needs& needs) {
    const Tensor g = g_in.contiguous();
    Tensor dx = needs[0] ? Tensor::empty(x.shape()) : Tensor();
    Tensor dy = needs[1] ? Tensor::empty(y.shape()) : Tensor();
    kernels::ssim_loss_backward(x.data(), y.data(), g.data(), needs[0] ? dx.data() : nullptr,
                                needs[1] ? dy.data() : nullptr, P, H, W);
    return Grads{dx, dy};
  });
  return out;
}

}  // namespace dd
