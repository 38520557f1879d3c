// Differentiable resampling ops: grid_sample (bilinear), upsample_nearest2d (integer scale),
// upsample_bilinear2d (to a size). Each checks its arguments, runs the raw kernel of
// core/kernels/sample.h on contiguous copies and records a backward that calls the backward
// kernels.
#include "core/kernels/sample.h"
#include "core/autograd.h"
#include "core/ops.h"
#include "core/profile.h"

namespace dd {

Tensor grid_sample(const Tensor& x, const Tensor& grid, Padding padding, bool align_corners) {
  const profile::Scope profile_scope("grid_sample");
  DD_CHECK(x.dim() == 4, "grid_sample: input must be 4-d [N, C, H, W], got ", x.shape_str());
  const int64_t N = x.size(0), C = x.size(1), H = x.size(2), W = x.size(3);
  DD_CHECK(grid.dim() == 4 && grid.size(0) == N && grid.size(3) == 2,
           "grid_sample: grid must be [N, Ho, Wo, 2] with N = ", N, ", got ", grid.shape_str());
  DD_CHECK(H > 0 && W > 0, "grid_sample: input must have H, W > 0, got ", x.shape_str());
  const int64_t Ho = grid.size(1), Wo = grid.size(2);
  // The kernels index a plane with 32-bit offsets (gathers of 16 lanes); 2^30 leaves room for the
  // taps one row and one column past an offset.
  constexpr int64_t kMaxPlane = int64_t(1) << 30;
  DD_CHECK(H * W <= kMaxPlane && Ho * Wo <= kMaxPlane,
           "grid_sample: planes of at most 2^30 pixels ",
           "(the kernels' 32-bit offsets), got an input of ", x.shape_str(), " and a grid of ",
           grid.shape_str());
  const bool border = padding == Padding::Border;
  const Tensor xc = x.detach().contiguous(), gc = grid.detach().contiguous();
  Tensor out = Tensor::empty({N, C, Ho, Wo});
  kernels::grid_sample_forward(xc.data(), gc.data(), out.data(), N, C, H, W, Ho, Wo, border,
                               align_corners);
  record("grid_sample", out, {x, grid},
         [xc, gc, N, C, H, W, Ho, Wo, border, align_corners](const Tensor& g, const Needs& n) {
           const Tensor gy = g.contiguous();
           Grads grads(2);
           if (n[0]) grads[0] = Tensor::zeros({N, C, H, W});  // the kernel accumulates into dx
           if (n[1]) grads[1] = Tensor::empty({N, Ho, Wo, 2});
           kernels::grid_sample_backward(
               gy.data(), xc.data(), gc.data(), n[0] ? grads[0].data() : nullptr,
               n[1] ? grads[1].data() : nullptr, N, C, H, W, Ho, Wo, border, align_corners);
           return grads;
         });
  return out;
}

Tensor upsample_nearest2d(const Tensor& x, int scale) {
  const profile::Scope profile_scope("upsample_nearest2d");
  DD_CHECK(x.dim() == 4, "upsample_nearest2d: input must be 4-d [N, C, H, W], got ", x.shape_str());
  DD_CHECK(scale >= 1, "upsample_nearest2d: scale must be an integer >= 1, got ", scale);
  const int64_t N = x.size(0), C = x.size(1), H = x.size(2), W = x.size(3), s = scale;
  const Tensor xc = x.detach().contiguous();
  Tensor out = Tensor::empty({N, C, H * s, W * s});
  kernels::upsample_nearest2d_forward(xc.data(), out.data(), N, C, H, W, s);
  record("upsample_nearest2d", out, {x}, [N, C, H, W, s](const Tensor& g, const Needs&) {
    const Tensor gy = g.contiguous();
    Tensor dx = Tensor::empty({N, C, H, W});
    kernels::upsample_nearest2d_backward(gy.data(), dx.data(), N, C, H, W, s);
    return Grads{dx};
  });
  return out;
}

Tensor upsample_bilinear2d(const Tensor& x, int64_t out_h, int64_t out_w, bool align_corners) {
  const profile::Scope profile_scope("upsample_bilinear2d");
  DD_CHECK(x.dim() == 4, "upsample_bilinear2d: input must be 4-d [N, C, H, W], got ",
           x.shape_str());
  const int64_t N = x.size(0), C = x.size(1), H = x.size(2), W = x.size(3);
  DD_CHECK(H > 0 && W > 0, "upsample_bilinear2d: input must have H, W > 0, got ", x.shape_str());
  DD_CHECK(out_h > 0 && out_w > 0, "upsample_bilinear2d: output size must be > 0, got ", out_h,
           " x ", out_w);
  const Tensor xc = x.detach().contiguous();
  Tensor out = Tensor::empty({N, C, out_h, out_w});
  kernels::upsample_bilinear2d_forward(xc.data(), out.data(), N, C, H, W, out_h, out_w,
                                       align_corners);
  record("upsample_bilinear2d", out, {x},
         [N, C, H, W, out_h, out_w, align_corners](const Tensor& g, const Needs&) {
           const Tensor gy = g.contiguous();
           Tensor dx = Tensor::empty({N, C, H, W});
           kernels::upsample_bilinear2d_backward(gy.data(), dx.data(), N, C, H, W, out_h, out_w,
                                                 align_corners);
           return Grads{dx};
         });
  return out;
}

}  // namespace dd
