// The differentiable plane-sweep cost (core/plane_sweep.h) over the raw kernels of
// core/kernels/plane_sweep.h.
#include "core/plane_sweep.h"

#include "core/autograd.h"
#include "core/kernels/plane_sweep.h"
#include "core/profile.h"

namespace dd {

Tensor plane_sweep_cost(const Tensor& f_t, const Tensor& f_s, const Tensor& pos) {
  const profile::Scope profile_scope("plane_sweep_cost");
  DD_CHECK(f_t.dim() == 4, "plane_sweep_cost: f_t must be 4-d [B, C, h, w], got ", f_t.shape_str());
  DD_CHECK(f_s.shape() == f_t.shape(), "plane_sweep_cost: f_s must have f_t's shape ",
           f_t.shape_str(), ", got ", f_s.shape_str());
  const int64_t B = f_t.size(0), C = f_t.size(1), H = f_t.size(2), W = f_t.size(3);
  DD_CHECK(C > 0 && H > 0 && W > 0, "plane_sweep_cost: f_t must have C, h, w > 0, got ",
           f_t.shape_str());
  DD_CHECK(pos.dim() == 5 && pos.size(0) == B && pos.size(2) == H && pos.size(3) == W &&
               pos.size(4) == 2,
           "plane_sweep_cost: pos must be [B, P, h, w, 2] with B = ", B, ", h = ", H, ", w = ", W,
           ", got ", pos.shape_str());
  DD_CHECK(!(pos.requires_grad() && grad_enabled()),
           "plane_sweep_cost: pos carries no gradient; pass pos.detach()");
  const int64_t P = pos.size(1);
  const Tensor tc = f_t.detach().contiguous(), sc = f_s.detach().contiguous();
  const Tensor pc = pos.detach().contiguous();
  Tensor out = Tensor::empty({B, P, H, W});
  kernels::plane_sweep_forward(tc.data(), sc.data(), pc.data(), out.data(), B, C, P, H, W);
  record("plane_sweep_cost", out, {f_t, f_s},
         [tc, sc, pc, B, C, P, H, W](const Tensor& g, const Needs& n) {
           const Tensor gc = g.contiguous();
           Grads grads(2);
           if (n[0]) grads[0] = Tensor::empty({B, C, H, W});
           if (n[1]) grads[1] = Tensor::empty({B, C, H, W});
           kernels::plane_sweep_backward(gc.data(), tc.data(), sc.data(), pc.data(),
                                         n[0] ? grads[0].data() : nullptr,
                                         n[1] ? grads[1].data() : nullptr, B, C, P, H, W);
           return grads;
         });
  return out;
}

}  // namespace dd
