// Loops over n-d strided operands: the one place that knows how to walk views that are not
// contiguous (permuted, narrowed, broadcast with stride 0).
//
// strided_for_each<K>(shape, strides, offsets, body) calls
//   body(const int64_t* off, int64_t n, const int64_t* inner)
// for every run along the innermost dim: off[k] is the element offset of operand k at the start of
// the run, n its length and inner[k] operand k's stride along it. Runs are split between threads
// when there are many elements (and a run is cut into pieces when there are fewer runs than
// threads); runs never overlap in the output operand, so writes don't race.
#pragma once

#include <omp.h>

#include <algorithm>
#include <array>
#include <cstdint>
#include <utility>
#include <vector>

namespace dd {

namespace detail {

// The loop layout after simplification: size-1 dims dropped, neighbouring dims merged where every
// operand is contiguous across them, and a short innermost dim (e.g. the 2 of a [B, H, W, 2] grid)
// swapped with the longest one, so that runs are long. The visiting order changes, never the set
// of elements, so an elementwise map gives the same result.
template <int K>
struct LoopLayout {
  std::vector<int64_t> shape;
  std::array<std::vector<int64_t>, K> strides;
};

template <int K>
LoopLayout<K> simplify(const std::vector<int64_t>& shape,
                       const std::array<const std::vector<int64_t>*, K>& strides) {
  LoopLayout<K> L;
  for (size_t d = 0; d < shape.size(); ++d) {
    if (shape[d] == 1) continue;
    const bool merge = !L.shape.empty() && [&] {
      for (int k = 0; k < K; ++k) {
        if (L.strides[k].back() != (*strides[k])[d] * shape[d]) return false;
      }
      return true;
    }();
    if (merge) {
      L.shape.back() *= shape[d];
      for (int k = 0; k < K; ++k) L.strides[k].back() = (*strides[k])[d];
    } else {
      L.shape.push_back(shape[d]);
      for (int k = 0; k < K; ++k) L.strides[k].push_back((*strides[k])[d]);
    }
  }
  const size_t n = L.shape.size();
  if (n >= 2 && L.shape[n - 1] < 16) {
    size_t longest = 0;
    for (size_t d = 1; d + 1 < n; ++d) {
      if (L.shape[d] > L.shape[longest]) longest = d;
    }
    if (L.shape[longest] > L.shape[n - 1]) {
      std::swap(L.shape[longest], L.shape[n - 1]);
      for (int k = 0; k < K; ++k) std::swap(L.strides[k][longest], L.strides[k][n - 1]);
    }
  }
  return L;
}

}  // namespace detail

template <int K, typename Body>
void strided_for_each(const std::vector<int64_t>& full_shape,
                      const std::array<const std::vector<int64_t>*, K>& full_strides, Body body) {
  for (int64_t s : full_shape) {
    if (s == 0) return;
  }
  const detail::LoopLayout<K> L = detail::simplify<K>(full_shape, full_strides);
  const std::vector<int64_t>& shape = L.shape;
  std::array<const std::vector<int64_t>*, K> strides;
  for (int k = 0; k < K; ++k) strides[k] = &L.strides[k];
  const int64_t ndim = static_cast<int64_t>(shape.size());
  if (ndim == 0) {
    std::array<int64_t, K> off{}, inner{};
    body(off.data(), 1, inner.data());
    return;
  }
  int64_t numel = 1;
  for (int64_t s : shape) numel *= s;
  const int64_t inner_n = shape[ndim - 1];
  const int64_t runs = numel / inner_n;
  std::array<int64_t, K> inner{};
  for (int k = 0; k < K; ++k) inner[k] = (*strides[k])[ndim - 1];

  // Parallel only when it pays: spawning threads costs about a microsecond.
  const bool parallel = numel >= 32768;
  auto offsets_of_run = [&](int64_t r, std::array<int64_t, K>& off) {
    off = {};
    for (int64_t d = ndim - 2; d >= 0; --d) {
      const int64_t i = r % shape[d];
      r /= shape[d];
      for (int k = 0; k < K; ++k) off[k] += i * (*strides[k])[d];
    }
  };
  const int max_threads = omp_get_max_threads();
  if (parallel && runs < max_threads) {
    // Fewer runs than threads (contiguous operands merge into one run): cut each run into
    // pieces, each a run of its own for the body, so that every thread has work.
    const int64_t pieces = (max_threads + runs - 1) / runs;
    const int64_t piece = (inner_n + pieces - 1) / pieces;
#pragma omp parallel for schedule(static)
    for (int64_t w = 0; w < runs * pieces; ++w) {
      const int64_t start = (w % pieces) * piece, len = std::min(piece, inner_n - start);
      if (len <= 0) continue;
      std::array<int64_t, K> off;
      offsets_of_run(w / pieces, off);
      for (int k = 0; k < K; ++k) off[k] += start * inner[k];
      body(off.data(), len, inner.data());
    }
    return;
  }
#pragma omp parallel if (parallel)
  {
    const int nt = omp_get_num_threads(), t = omp_get_thread_num();
    const int64_t begin = runs * t / nt, end = runs * (t + 1) / nt;
    if (begin < end) {
      // Decode the multi-index of run `begin` over the outer dims.
      std::vector<int64_t> idx(ndim > 1 ? ndim - 1 : 1, 0);
      int64_t rest = begin;
      for (int64_t d = ndim - 2; d >= 0; --d) {
        idx[d] = rest % shape[d];
        rest /= shape[d];
      }
      std::array<int64_t, K> off;
      offsets_of_run(begin, off);
      for (int64_t r = begin; r < end; ++r) {
        body(off.data(), inner_n, inner.data());
        // Advance the outer multi-index like an odometer.
        for (int64_t d = ndim - 2; d >= 0; --d) {
          idx[d]++;
          for (int k = 0; k < K; ++k) off[k] += (*strides[k])[d];
          if (idx[d] < shape[d]) break;
          for (int k = 0; k < K; ++k) off[k] -= shape[d] * (*strides[k])[d];
          idx[d] = 0;
        }
      }
    }
  }
}

}  // namespace dd
