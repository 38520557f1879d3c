// Reductions: sum and mean over dims, min/max/argmin/argmax over one dim.
// Method: move the reduced dims to the end (a permuted view, copied only if not already there), so
// the work is `rows` independent contiguous rows of length `cols`. Sums accumulate in double so
// that a mean over a million pixels keeps float32 precision.
#include <algorithm>
#include <cmath>
#include <numeric>

#include "core/autograd.h"
#include "core/ops.h"
#include "core/profile.h"

namespace dd {
namespace {

struct RowLayout {
  Tensor rows;       // contiguous [rows, cols]
  Shape kept_shape;  // shape of the kept dims (output without keepdim)
  Shape keep_shape;  // output with keepdim (reduced dims = 1)
};

// dims: unique, wrapped, any order.
RowLayout to_rows(const Tensor& a, const Shape& dims) {
  std::vector<bool> reduced(a.dim(), false);
  for (int64_t d : dims) reduced[d] = true;
  Shape perm, kept_shape, keep_shape = a.shape();
  for (int64_t d = 0; d < a.dim(); ++d) {
    if (!reduced[d]) {
      perm.push_back(d);
      kept_shape.push_back(a.shape()[d]);
    } else {
      keep_shape[d] = 1;
    }
  }
  int64_t cols = 1;
  for (int64_t d = 0; d < a.dim(); ++d) {
    if (reduced[d]) {
      perm.push_back(d);
      cols *= a.shape()[d];
    }
  }
  int64_t rows = 1;  // the kept dims' product, also when a reduced dim is empty
  for (int64_t n : kept_shape) rows *= n;
  Tensor r = a.detach().permute(perm).contiguous().reshape({rows, cols});
  return {r, kept_shape, keep_shape};
}

Shape wrap_dims(const Shape& dims, int64_t ndim, const char* op) {
  Shape out;
  for (int64_t d : dims) {
    const int64_t w = wrap_dim(d, ndim, op);
    DD_CHECK(std::find(out.begin(), out.end(), w) == out.end(), op, ": dim ", d, " repeated in ",
             shape_str(dims));
    out.push_back(w);
  }
  return out;
}

// out[r] = scale * sum_c rows[r, c]
Tensor row_sums(const Tensor& rows, double scale) {
  const profile::Scope profile_scope("row_sums");
  const int64_t R = rows.size(0), C = rows.size(1);
  Tensor out = Tensor::empty({R});
  const float* x = rows.data();
  float* o = out.data();
  if (R != 1 || C < 65536) {  // R == 0 too: nothing to read or write
#pragma omp parallel for schedule(static) if (R * C >= 65536 && R >= 2)
    for (int64_t r = 0; r < R; ++r) {
      double acc = 0.0;
      const float* row = x + r * C;
      for (int64_t c = 0; c < C; ++c) acc += row[c];
      o[r] = static_cast<float>(acc * scale);
    }
  } else {
    // One long row: split it between the threads.
    double acc = 0.0;
#pragma omp parallel for reduction(+ : acc) schedule(static)
    for (int64_t c = 0; c < C; ++c) acc += x[c];
    o[0] = static_cast<float>(acc * scale);
  }
  return out;
}

Tensor reduce_sum(const Tensor& a, const Shape& dims_in, bool keepdim, bool average,
                  const char* name) {
  const profile::Scope profile_scope(name);
  const Shape dims = wrap_dims(dims_in, a.dim(), name);
  RowLayout L = to_rows(a, dims);
  const int64_t cols = L.rows.size(1);
  DD_CHECK(!average || cols > 0, name, ": mean over an empty set of elements of shape ",
           a.shape_str());
  Tensor out = row_sums(L.rows, average ? 1.0 / static_cast<double>(cols) : 1.0)
                   .reshape(keepdim ? L.keep_shape : L.kept_shape);
  record(name, out, {a},
         [in_shape = a.shape(), keep_shape = L.keep_shape, cols, average](const Tensor& g,
                                                                          const Needs&) {
           Tensor gk = g.reshape(keep_shape);
           if (average) gk = mul(gk, 1.f / static_cast<float>(cols));
           return Grads{gk.expand(in_shape).contiguous()};
         });
  return out;
}

Shape all_dims(const Tensor& a) {
  Shape d(a.dim());
  std::iota(d.begin(), d.end(), 0);
  return d;
}

// values and indices of the extremum along dim (first one on ties); `better(x, best)`. A NaN
// beats every number and the first NaN of a row wins, as in PyTorch: the NaN reaches the result
// instead of being skipped (a comparison with NaN is false, so `better` alone would skip it).
template <typename Better>
std::pair<Tensor, Tensor> extremum(const Tensor& a, int64_t dim_in, bool keepdim, Better better,
                                   const char* name) {
  const profile::Scope profile_scope(name);
  DD_CHECK(a.dim() >= 1, name, ": needs a tensor with at least 1 dim, got shape ", a.shape_str());
  const int64_t dim = wrap_dim(dim_in, a.dim(), name);
  DD_CHECK(a.shape()[dim] > 0, name, ": dim ", dim, " of shape ", a.shape_str(), " is empty");
  RowLayout L = to_rows(a, {dim});
  const int64_t R = L.rows.size(0), C = L.rows.size(1);
  Tensor values = Tensor::empty({R}), indices = Tensor::empty({R});
  const float* x = L.rows.data();
#pragma omp parallel for schedule(static) if (R * C >= 65536)
  for (int64_t r = 0; r < R; ++r) {
    const float* row = x + r * C;
    int64_t best = 0;
    for (int64_t c = 1; c < C && !std::isnan(row[best]); ++c) {
      if (better(row[c], row[best]) || std::isnan(row[c])) best = c;
    }
    values.data()[r] = row[best];
    indices.data()[r] = static_cast<float>(best);
  }
  const Shape& out_shape = keepdim ? L.keep_shape : L.kept_shape;
  values = values.reshape(out_shape);
  indices = indices.reshape(out_shape);
  record(
      name, values, {a},
      [in_shape = a.shape(), dim, idx = indices.reshape({R}), R, C](const Tensor& g, const Needs&) {
        // Scatter g into [R, C] at the argmin, then undo the permutation of to_rows.
        Tensor gr = Tensor::zeros({R, C});
        Tensor gc = g.contiguous();
        for (int64_t r = 0; r < R; ++r) {
          gr.data()[r * C + static_cast<int64_t>(idx.data()[r])] = gc.data()[r];
        }
        Shape permuted, perm;
        for (int64_t d = 0; d < static_cast<int64_t>(in_shape.size()); ++d) {
          if (d != dim) {
            permuted.push_back(in_shape[d]);
            perm.push_back(d);
          }
        }
        permuted.push_back(in_shape[dim]);
        perm.push_back(dim);
        Shape inverse(perm.size());
        for (size_t i = 0; i < perm.size(); ++i) inverse[perm[i]] = static_cast<int64_t>(i);
        return Grads{gr.reshape(permuted).permute(inverse).contiguous()};
      });
  return {values, indices};
}

}  // namespace

Tensor sum(const Tensor& a) {
  return reduce_sum(a, all_dims(a), false, false, "sum");
}
Tensor sum(const Tensor& a, const Shape& dims, bool keepdim) {
  return reduce_sum(a, dims, keepdim, false, "sum");
}
Tensor mean(const Tensor& a) {
  return reduce_sum(a, all_dims(a), false, true, "mean");
}
Tensor mean(const Tensor& a, const Shape& dims, bool keepdim) {
  return reduce_sum(a, dims, keepdim, true, "mean");
}

std::pair<Tensor, Tensor> min(const Tensor& a, int64_t dim, bool keepdim) {
  return extremum(
      a, dim, keepdim, [](float x, float best) { return x < best; }, "min");
}
std::pair<Tensor, Tensor> max(const Tensor& a, int64_t dim, bool keepdim) {
  return extremum(
      a, dim, keepdim, [](float x, float best) { return x > best; }, "max");
}
Tensor argmin(const Tensor& a, int64_t dim, bool keepdim) {
  NoGradGuard no_grad;
  return min(a, dim, keepdim).second;
}
Tensor argmax(const Tensor& a, int64_t dim, bool keepdim) {
  NoGradGuard no_grad;
  return max(a, dim, keepdim).second;
}

NonFinite first_non_finite(const std::vector<Tensor>& tensors) {
  const profile::Scope profile_scope("first_non_finite");
  std::vector<Tensor> flat;  // contiguous, made here: the threads below only read
  flat.reserve(tensors.size());
  for (const Tensor& t : tensors) flat.push_back(t.defined() ? t.detach().contiguous() : Tensor());
  const int64_t n = static_cast<int64_t>(flat.size());
  // x * 0 is 0 for a finite x and NaN for NaN or Inf, so a tensor's sum of x * 0 is NaN exactly
  // when it holds one: a reduction the compiler can vectorise, unlike a loop that stops early.
  std::vector<char> bad(static_cast<size_t>(n), 0);
#pragma omp parallel for schedule(dynamic)
  for (int64_t i = 0; i < n; ++i) {
    if (!flat[i].defined()) continue;
    const float* x = flat[i].data();
    const int64_t m = flat[i].numel();
    float acc = 0.f;
#pragma omp simd reduction(+ : acc)
    for (int64_t k = 0; k < m; ++k) acc += x[k] * 0.f;
    bad[static_cast<size_t>(i)] = std::isnan(acc);
  }
  for (int64_t i = 0; i < n; ++i) {
    if (!bad[static_cast<size_t>(i)]) continue;
    const float* x = flat[i].data();
    for (int64_t k = 0; k < flat[i].numel(); ++k)
      if (!std::isfinite(x[k])) return {i, x[k]};
  }
  return {};
}

}  // namespace dd
