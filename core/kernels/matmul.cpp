// GCC 12 reports false -Wmaybe-uninitialized inside Eigen's AVX-512 packet code (a known GCC/Eigen
// issue; at -O2, as in the sanitizer build, the same placeholders are reported as -Wuninitialized);
// both are silenced for this file only, which holds no uninitialised state of its own.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"

#include "core/kernels/matmul.h"

#include <omp.h>

#include <Eigen/Core>
#include <algorithm>

namespace dd {
namespace {

using RowMat = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using ConstMap = Eigen::Map<const RowMat, Eigen::Unaligned, Eigen::OuterStride<>>;
using Map = Eigen::Map<RowMat, Eigen::Unaligned, Eigen::OuterStride<>>;

}  // namespace

void gemm(bool trans_a, bool trans_b, int64_t M, int64_t N, int64_t K, float alpha, const float* A,
          int64_t lda, const float* B, int64_t ldb, float beta, float* C, int64_t ldc) {
  if (M == 0 || N == 0) return;
  Map c(C, M, N, Eigen::OuterStride<>(ldc));
  if (beta == 0.f) {
    c.setZero();
  } else if (beta != 1.f) {
    c *= beta;
  }
  if (K == 0) return;
  ConstMap a(A, trans_a ? K : M, trans_a ? M : K, Eigen::OuterStride<>(lda));
  ConstMap b(B, trans_b ? N : K, trans_b ? K : N, Eigen::OuterStride<>(ldb));
  if (!trans_a && !trans_b) c.noalias() += alpha * a * b;
  if (trans_a && !trans_b) c.noalias() += alpha * a.transpose() * b;
  if (!trans_a && trans_b) c.noalias() += alpha * a * b.transpose();
  if (trans_a && trans_b) c.noalias() += alpha * a.transpose() * b.transpose();
}

void gemm_parallel(bool trans_a, bool trans_b, int64_t M, int64_t N, int64_t K, float alpha,
                   const float* A, int64_t lda, const float* B, int64_t ldb, float beta, float* C,
                   int64_t ldc) {
  const bool parallel = M * N * std::max<int64_t>(K, 1) >= (1 << 18);
#pragma omp parallel if (parallel)
  {
    const int nt = omp_get_num_threads(), t = omp_get_thread_num();
    // Split the larger output side so each thread gets a wide block.
    if (M >= N) {
      const int64_t m0 = M * t / nt, m1 = M * (t + 1) / nt;
      const float* a = trans_a ? A + m0 : A + m0 * lda;
      gemm(trans_a, trans_b, m1 - m0, N, K, alpha, a, lda, B, ldb, beta, C + m0 * ldc, ldc);
    } else {
      const int64_t n0 = N * t / nt, n1 = N * (t + 1) / nt;
      const float* b = trans_b ? B + n0 * ldb : B + n0;
      gemm(trans_a, trans_b, M, n1 - n0, K, alpha, A, lda, b, ldb, beta, C + n0, ldc);
    }
  }
}

}  // namespace dd
