// matmul [M, K] x [K, N] and batched [B, M, K] x [B, K, N], with dA = g B^T and dB = A^T g.
#include "core/kernels/matmul.h"
#include "core/autograd.h"
#include "core/ops.h"
#include "core/profile.h"

namespace dd {
namespace {

// out[b] = op(a[b]) op(b[b]) for contiguous 3-d operands; trans flags as in gemm.
Tensor batched_gemm(const Tensor& a, bool ta, const Tensor& b, bool tb) {
  const profile::Scope profile_scope("matmul");
  const int64_t B = a.size(0);
  const int64_t M = ta ? a.size(2) : a.size(1), K = ta ? a.size(1) : a.size(2);
  const int64_t N = tb ? b.size(1) : b.size(2);
  Tensor out = Tensor::empty({B, M, N});
  profile::add_flops(2.0 * double(B) * double(M) * double(N) * double(K));
  for (int64_t i = 0; i < B; ++i) {
    gemm_parallel(ta, tb, M, N, K, 1.f, a.data() + i * a.size(1) * a.size(2), a.size(2),
                  b.data() + i * b.size(1) * b.size(2), b.size(2), 0.f, out.data() + i * M * N, N);
  }
  return out;
}

}  // namespace

Tensor matmul(const Tensor& a, const Tensor& b) {
  DD_CHECK((a.dim() == 2 && b.dim() == 2) || (a.dim() == 3 && b.dim() == 3),
           "matmul: expects [M, K] x [K, N] or [B, M, K] x [B, K, N], got ", a.shape_str(), " x ",
           b.shape_str());
  const bool batched = a.dim() == 3;
  DD_CHECK(a.size(-1) == b.size(-2), "matmul: inner sizes differ: ", a.shape_str(), " x ",
           b.shape_str());
  DD_CHECK(!batched || a.size(0) == b.size(0), "matmul: batch sizes differ: ", a.shape_str(), " x ",
           b.shape_str());
  const Tensor a3 = (batched ? a : a.unsqueeze(0)).detach().contiguous();
  const Tensor b3 = (batched ? b : b.unsqueeze(0)).detach().contiguous();
  Tensor out3 = batched_gemm(a3, false, b3, false);
  Tensor out = batched ? out3 : out3.squeeze(0);
  record("matmul", out, {a, b}, [a3, b3, batched](const Tensor& g, const Needs& n) {
    const Tensor g3 = (batched ? g : g.unsqueeze(0)).contiguous();
    Grads grads(2);
    if (n[0]) {
      Tensor ga = batched_gemm(g3, false, b3, true);  // g B^T
      grads[0] = batched ? ga : ga.squeeze(0);
    }
    if (n[1]) {
      Tensor gb = batched_gemm(a3, true, g3, false);  // A^T g
      grads[1] = batched ? gb : gb.squeeze(0);
    }
    return grads;
  });
  return out;
}

}  // namespace dd
