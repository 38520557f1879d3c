// concat, stack and masked_select.
#include "core/autograd.h"
#include "core/kernels/elementwise.h"
#include "core/ops.h"
#include "core/profile.h"

namespace dd {

Tensor concat(const std::vector<Tensor>& tensors, int64_t dim_in) {
  const profile::Scope profile_scope("concat");
  DD_CHECK(!tensors.empty(), "concat: needs at least one tensor");
  const Tensor& first = tensors[0];
  const int64_t dim = wrap_dim(dim_in, first.dim(), "concat");
  Shape out_shape = first.shape();
  out_shape[dim] = 0;
  for (size_t i = 0; i < tensors.size(); ++i) {
    const Tensor& t = tensors[i];
    bool same = t.dim() == first.dim();
    for (int64_t d = 0; same && d < t.dim(); ++d)
      same = d == dim || t.shape()[d] == first.shape()[d];
    DD_CHECK(same, "concat: tensor ", i, " has shape ", t.shape_str(), " but tensor 0 has ",
             first.shape_str(), "; all dims but ", dim, " must match");
    out_shape[dim] += t.shape()[dim];
  }
  Tensor out = Tensor::empty(out_shape);
  std::vector<int64_t> sizes;
  int64_t start = 0;
  for (const Tensor& t : tensors) {
    out.narrow(dim, start, t.shape()[dim]).copy_(t.detach());
    sizes.push_back(t.shape()[dim]);
    start += t.shape()[dim];
  }
  record("concat", out, tensors, [dim, sizes](const Tensor& g, const Needs& n) {
    Grads grads(sizes.size());
    int64_t s = 0;
    for (size_t i = 0; i < sizes.size(); ++i) {
      if (n[i]) grads[i] = g.narrow(dim, s, sizes[i]).contiguous();
      s += sizes[i];
    }
    return grads;
  });
  return out;
}

Tensor stack(const std::vector<Tensor>& tensors, int64_t dim_in) {
  const profile::Scope profile_scope("stack");
  DD_CHECK(!tensors.empty(), "stack: needs at least one tensor");
  const int64_t dim = wrap_dim(dim_in, tensors[0].dim() + 1, "stack");
  std::vector<Tensor> expanded;
  for (size_t i = 0; i < tensors.size(); ++i) {
    DD_CHECK(tensors[i].shape() == tensors[0].shape(), "stack: tensor ", i, " has shape ",
             tensors[i].shape_str(), " but tensor 0 has ", tensors[0].shape_str());
    expanded.push_back(tensors[i].unsqueeze(dim));
  }
  return concat(expanded, dim);
}

Tensor masked_select(const Tensor& a, const Tensor& mask) {
  const profile::Scope profile_scope("masked_select");
  DD_CHECK(broadcast_shapes(mask.shape(), a.shape(), "masked_select") == a.shape(),
           "masked_select: mask of shape ", mask.shape_str(), " does not broadcast to the input ",
           a.shape_str());
  const Tensor m = mask.detach().expand(a.shape()).contiguous();
  const Tensor x = a.detach().contiguous();
  const int64_t n = x.numel();
  std::vector<int64_t> picked;
  for (int64_t i = 0; i < n; ++i) {
    if (m.data()[i] != 0.f) picked.push_back(i);
  }
  Tensor out = Tensor::empty({static_cast<int64_t>(picked.size())});
  for (size_t j = 0; j < picked.size(); ++j) out.data()[j] = x.data()[picked[j]];
  record("masked_select", out, {a}, [picked, shape = a.shape()](const Tensor& g, const Needs&) {
    Tensor ga = Tensor::zeros(shape);
    const Tensor gc = g.contiguous();
    for (size_t j = 0; j < picked.size(); ++j) ga.data()[picked[j]] = gc.data()[j];
    return Grads{ga};
  });
  return out;
}

}  // namespace dd
