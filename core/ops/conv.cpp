// Differentiable 2-d convolution: checks the arguments, runs the kernels of core/kernels/conv.h on
// contiguous copies and records a backward that computes only the gradients asked for. It saves
// x only if the weight needs a gradient and the weight only if x does (the column matrix is
// recomputed in backward, never stored).
#include <atomic>
#include <chrono>
#include <string>

#include "core/autograd.h"
#include "core/kernels/conv.h"
#include "core/kernels/gemm_bf16.h"
#include "core/ops.h"
#include "core/profile.h"

namespace dd {
namespace {

// "N4 C64 64x192 > 128 k3 s2" (padding and dilation only where they differ from "same" and 1,
// " bf16" for bf16 products).
std::string shape_text(const Conv2dShape& s) {
  std::string t = "N" + std::to_string(s.N) + " C" + std::to_string(s.Cin) + " " +
                  std::to_string(s.H) + "x" + std::to_string(s.W) + " > " + std::to_string(s.Cout) +
                  " k" + std::to_string(s.kH);
  if (s.kW != s.kH) t += "x" + std::to_string(s.kW);
  t += " s" + std::to_string(s.stride);
  if (s.padding != (s.kH - 1) / 2) t += " p" + std::to_string(s.padding);
  if (s.dilation != 1) t += " d" + std::to_string(s.dilation);
  if (s.precision == ConvPrecision::bf16) t += " bf16";
  return t;
}

// Runs one kernel call and, while profiling, charges it to the detail table under its shape.
template <class Kernel>
void run_kernel(const char* kind, const Conv2dShape& s, double flops, Kernel&& kernel) {
  if (!profile::enabled()) {
    kernel();
    return;
  }
  const auto start = std::chrono::steady_clock::now();
  kernel();
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  profile::add_detail(kind, shape_text(s), seconds, flops);
}

std::atomic<ConvPrecision> g_precision{ConvPrecision::fp32};

}  // namespace

void require_conv_precision(ConvPrecision precision) {
#if defined(__x86_64__) || defined(__i386__)
  const bool cpu_has_it = __builtin_cpu_supports("avx512bf16");
#else
  const bool cpu_has_it = false;
#endif
  DD_CHECK(precision == ConvPrecision::fp32 || bf16::available(),
           "conv precision bf16: needs a CPU with AVX512-BF16 and a build for it (-march=native "
           "on such a CPU); this ",
           cpu_has_it ? "build has no bf16 kernels" : "CPU has no AVX512-BF16", "; use fp32");
}

ConvPrecisionGuard::ConvPrecisionGuard(ConvPrecision precision) : previous_(g_precision) {
  require_conv_precision(precision);
  g_precision = precision;
}

ConvPrecisionGuard::~ConvPrecisionGuard() {
  g_precision = previous_;
}

ConvPrecision conv_precision() {
  return g_precision;
}

ConvPrecision parse_conv_precision(const std::string& name) {
  if (name == "fp32") return ConvPrecision::fp32;
  if (name == "bf16") return ConvPrecision::bf16;
  throw_error("conv precision: expected \"fp32\" or \"bf16\", got \"", name, "\"");
}

Tensor conv2d(const Tensor& x_in, const Tensor& weight_in, const Tensor& bias_in, int stride,
              int padding, int dilation) {
  const profile::Scope profile_scope("conv2d");
  DD_CHECK(x_in.dim() == 4, "conv2d: input must be 4-d [N, Cin, H, W], got ", x_in.shape_str());
  DD_CHECK(weight_in.dim() == 4, "conv2d: weight must be 4-d [Cout, Cin, kH, kW], got ",
           weight_in.shape_str());
  DD_CHECK(x_in.size(1) == weight_in.size(1), "conv2d: input has ", x_in.size(1),
           " channels but weight expects ", weight_in.size(1), " (weight ", weight_in.shape_str(),
           ")");
  const int64_t Cout = weight_in.size(0);
  DD_CHECK(Cout >= 1 && weight_in.size(1) >= 1 && weight_in.size(2) >= 1 && weight_in.size(3) >= 1,
           "conv2d: weight must have every dimension >= 1, got ", weight_in.shape_str());
  DD_CHECK(!bias_in.defined() || (bias_in.dim() == 1 && bias_in.size(0) == Cout),
           "conv2d: bias must be [Cout] = [", Cout, "], got ",
           bias_in.defined() ? bias_in.shape_str() : std::string());
  DD_CHECK(stride >= 1 && dilation >= 1 && padding >= 0,
           "conv2d: stride and dilation must be >= 1 and padding >= 0, got stride ", stride,
           ", padding ", padding, ", dilation ", dilation);

  Conv2dShape s;
  s.N = x_in.size(0), s.Cin = x_in.size(1), s.H = x_in.size(2), s.W = x_in.size(3);
  s.Cout = Cout, s.kH = weight_in.size(2), s.kW = weight_in.size(3);
  s.stride = stride, s.padding = padding, s.dilation = dilation;
  // The span of the dilated kernel must fit in the padded input (else Ho or Wo would be < 1).
  DD_CHECK(s.H + 2 * s.padding >= dilation * (s.kH - 1) + 1 &&
               s.W + 2 * s.padding >= dilation * (s.kW - 1) + 1,
           "conv2d: output would be empty: input ", x_in.shape_str(), " with kernel ", s.kH, "x",
           s.kW, ", padding ", padding, ", dilation ", dilation, " (the dilated kernel spans ",
           dilation * (s.kH - 1) + 1, "x", dilation * (s.kW - 1) + 1, ")");

  // Each pass in bf16 where the setting asks for it and the pass gains by it.
  const ConvPrecision precision = g_precision;
  auto for_pass = [&](ConvPass pass) {
    Conv2dShape p = s;
    if (precision == ConvPrecision::bf16 && conv2d_bf16_pays(s, pass))
      p.precision = ConvPrecision::bf16;
    return p;
  };
  const Conv2dShape s_fwd = for_pass(ConvPass::forward), s_dx = for_pass(ConvPass::input_grad),
                    s_dw = for_pass(ConvPass::weight_grad);

  const Tensor x = x_in.detach().contiguous(), w = weight_in.detach().contiguous();
  const Tensor b = bias_in.defined() ? bias_in.detach().contiguous() : Tensor();
  Tensor out = Tensor::empty({s.N, Cout, s.Ho(), s.Wo()});
  // 2 FLOPs per multiply-add; each of the forward, dx and dW is one such product.
  const double flops = 2.0 * double(s.N) * double(Cout) * double(s.Ho()) * double(s.Wo()) *
                       double(s.Cin) * double(s.kH) * double(s.kW);
  profile::add_flops(flops);
  run_kernel("conv2d forward", s_fwd, flops, [&] {
    conv2d_forward(x.data(), w.data(), b.defined() ? b.data() : nullptr, out.data(), s_fwd);
  });

  // What backward will read: x for dW, W for dx (dy comes in; db needs neither).
  const Tensor x_saved = weight_in.requires_grad() ? x : Tensor();
  const Tensor w_saved = x_in.requires_grad() ? w : Tensor();
  record("conv2d", out, {x_in, weight_in, bias_in},
         [x_saved, w_saved, s, s_dx, s_dw, flops](const Tensor& g, const Needs& needs) {
           const Tensor dy = g.contiguous();
           Grads grads(3);
           if (needs[0]) {
             grads[0] = Tensor::empty({s.N, s.Cin, s.H, s.W});
             run_kernel("conv2d dx", s_dx, flops, [&] {
               conv2d_backward_input(dy.data(), w_saved.data(), grads[0].data(), s_dx);
             });
             profile::add_flops(flops);
           }
           if (needs[2]) grads[2] = Tensor::empty({s.Cout});
           if (needs[1]) {
             grads[1] = Tensor::empty({s.Cout, s.Cin, s.kH, s.kW});
             run_kernel("conv2d dW", s_dw, flops, [&] {
               conv2d_backward_weight(dy.data(), x_saved.data(), grads[1].data(),
                                      needs[2] ? grads[2].data() : nullptr, s_dw);
             });
             profile::add_flops(flops);
           } else if (needs[2]) {
             conv2d_backward_bias(dy.data(), grads[2].data(), s);
           }
           return grads;
         });
  return out;
}

}  // namespace dd
