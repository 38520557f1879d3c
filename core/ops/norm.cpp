// Differentiable batch normalisation: argument checks, the kernels of core/kernels/norm.h, and the
// backward closure. The backward saves x (the input tensor, alive anyway), the output when fused
// with a ReLU (for its mask), and two floats per channel: mean and rstd.
#include "core/kernels/norm.h"
#include "core/autograd.h"
#include "core/ops.h"
#include "core/profile.h"

#include <cmath>

namespace dd {
namespace {

void check_channel_vector(const Tensor& t, const char* op, const char* name, int64_t C) {
  DD_CHECK(t.dim() == 1 && t.size(0) == C, op, ": ", name, " must be [C] with C = ", C, ", got ",
           t.shape_str());
}

Tensor bn(const char* op, const Tensor& x_in, const Tensor& gamma_in, const Tensor& beta_in,
          Tensor& running_mean, Tensor& running_var, bool training, float momentum, float eps,
          bool relu) {
  const profile::Scope profile_scope(op);
  DD_CHECK(x_in.dim() == 4, op, ": x must be 4-d [N, C, H, W], got ", x_in.shape_str());
  const int64_t N = x_in.size(0), C = x_in.size(1), HW = x_in.size(2) * x_in.size(3);
  if (gamma_in.defined()) check_channel_vector(gamma_in, op, "gamma", C);
  if (beta_in.defined()) check_channel_vector(beta_in, op, "beta", C);
  if (running_mean.defined()) check_channel_vector(running_mean, op, "running_mean", C);
  if (running_var.defined()) check_channel_vector(running_var, op, "running_var", C);
  DD_CHECK(training || (running_mean.defined() && running_var.defined()), op,
           ": eval mode needs running_mean and running_var");
  DD_CHECK(!training || N * HW > 1, op,
           ": expected more than 1 value per channel when training, got input ", x_in.shape_str());
  // The buffers are updated through their data pointers: they must be plain contiguous buffers.
  for (const Tensor* b : {&running_mean, &running_var}) {
    DD_CHECK(!b->defined() || (b->is_contiguous() && !b->requires_grad()), op,
             ": running_mean and running_var must be contiguous buffers that do not require grad");
  }

  const Tensor x = x_in.detach().contiguous();
  const Tensor gamma = gamma_in.defined() ? gamma_in.detach().contiguous() : Tensor();
  const Tensor beta = beta_in.defined() ? beta_in.detach().contiguous() : Tensor();
  const float* gp = gamma.defined() ? gamma.data() : nullptr;
  const float* bp = beta.defined() ? beta.data() : nullptr;
  Tensor out = Tensor::empty(x.shape());
  Tensor mean = Tensor::empty({C}), rstd = Tensor::empty({C});
  if (training) {
    kernels::batch_norm2d_forward_train(
        x.data(), gp, bp, running_mean.defined() ? running_mean.data() : nullptr,
        running_var.defined() ? running_var.data() : nullptr, out.data(), mean.data(), rstd.data(),
        N, C, HW, momentum, eps, relu);
  } else {
    kernels::batch_norm2d_forward_eval(x.data(), gp, bp, running_mean.data(), running_var.data(),
                                       out.data(), N, C, HW, eps, relu);
    // Copies of the statistics used, so that a later update of the buffers cannot change the
    // backward of this forward.
    for (int64_t c = 0; c < C; ++c) {
      mean.data()[c] = running_mean.data()[c];
      rstd.data()[c] =
          static_cast<float>(1.0 / std::sqrt(static_cast<double>(running_var.data()[c]) + eps));
    }
  }

  record(op, out, {x_in, gamma_in, beta_in},
         [x, gamma, mean, rstd, y = relu ? out.detach() : Tensor(), N, C, HW, training, relu](
             const Tensor& g_in, const Needs& needs) {
           const Tensor g = g_in.contiguous();
           Tensor dx = needs[0] ? Tensor::empty(x.shape()) : Tensor();
           Tensor dgamma = needs[1] ? Tensor::empty({C}) : Tensor();
           Tensor dbeta = needs[2] ? Tensor::empty({C}) : Tensor();
           kernels::batch_norm2d_backward(
               g.data(), x.data(), relu ? y.data() : nullptr,
               gamma.defined() ? gamma.data() : nullptr, mean.data(), rstd.data(),
               needs[0] ? dx.data() : nullptr, needs[1] ? dgamma.data() : nullptr,
               needs[2] ? dbeta.data() : nullptr, N, C, HW, training, relu);
           return Grads{dx, dgamma, dbeta};
         });
  return out;
}

}  // namespace

Tensor batch_norm2d(const Tensor& x, const Tensor& gamma, const Tensor& beta, Tensor& running_mean,
                    Tensor& running_var, bool training, float momentum, float eps) {
  return bn("batch_norm2d", x, gamma, beta, running_mean, running_var, training, momentum, eps,
            false);
}

Tensor batch_norm2d_relu(const Tensor& x, const Tensor& gamma, const Tensor& beta,
                         Tensor& running_mean, Tensor& running_var, bool training, float momentum,
                         float eps) {
  return bn("batch_norm2d_relu", x, gamma, beta, running_mean, running_var, training, momentum, eps,
            true);
}

}  // namespace dd
