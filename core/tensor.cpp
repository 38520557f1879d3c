// Tensor: factories, metadata, views and their backward, in-place updates.
#include "core/tensor.h"

#include <algorithm>
#include <cstring>
#include <numeric>

#include "core/autograd.h"
#include "core/kernels/strided.h"
#include "core/ops.h"
#include "core/profile.h"

namespace dd {

Shape contiguous_strides(const Shape& shape) {
  Shape strides(shape.size());
  int64_t s = 1;
  for (int64_t d = static_cast<int64_t>(shape.size()) - 1; d >= 0; --d) {
    strides[d] = s;
    s *= shape[d];
  }
  return strides;
}

int64_t shape_numel(const Shape& shape) {
  int64_t n = 1;
  for (int64_t s : shape) n *= s;
  return n;
}

int64_t wrap_dim(int64_t dim, int64_t ndim, const char* op) {
  const int64_t wrapped = dim < 0 ? dim + ndim : dim;
  DD_CHECK(wrapped >= 0 && wrapped < std::max<int64_t>(ndim, 1), op, ": dim ", dim,
           " is out of range for a tensor with ", ndim, " dims");
  return wrapped;
}

namespace {

std::shared_ptr<TensorImpl> make_impl(std::shared_ptr<Storage> storage, Shape shape, Shape strides,
                                      int64_t offset) {
  auto impl = std::make_shared<TensorImpl>();
  impl->storage = std::move(storage);
  impl->shape = std::move(shape);
  impl->strides = std::move(strides);
  impl->offset = offset;
  return impl;
}

// A view of `src` sharing its storage, with its own shape/strides/offset.
Tensor make_view(const Tensor& src, Shape shape, Shape strides, int64_t offset) {
  return Tensor(make_impl(src.impl().storage, std::move(shape), std::move(strides), offset));
}

// dst (any strides) = src (any strides, same shape).
void strided_copy(const Tensor& dst, const Tensor& src) {
  float* d = dst.impl().storage->data() + dst.impl().offset;
  const float* s = src.impl().storage->data() + src.impl().offset;
  strided_for_each<2>(dst.shape(), {&dst.strides(), &src.strides()},
                      [&](const int64_t* off, int64_t n, const int64_t* inner) {
                        float* dp = d + off[0];
                        const float* sp = s + off[1];
                        if (inner[0] == 1 && inner[1] == 1) {
                          std::memcpy(dp, sp, static_cast<size_t>(n) * sizeof(float));
                        } else {
                          for (int64_t i = 0; i < n; ++i) dp[i * inner[0]] = sp[i * inner[1]];
                        }
                      });
}

// Every in-place method starts here: refuses a tensor of the graph, and counts the write on the
// storage so that backward refuses to use a saved value that it changed (core/autograd.h).
void begin_inplace(const Tensor& t, const char* op) {
  DD_CHECK(!(grad_enabled() && (t.requires_grad() || t.grad_fn())), op,
           ": in-place update of a tensor that is part of the autograd graph; use a NoGradGuard "
           "or an out-of-place op");
  t.impl().storage->bump_version();
}

}  // namespace

// ---- factories ----

Tensor Tensor::empty(const Shape& shape) {
  for (int64_t s : shape)
    DD_CHECK(s >= 0, "Tensor::empty: negative size in ", dd::shape_str(shape));
  return Tensor(
      make_impl(Storage::allocate(shape_numel(shape)), shape, contiguous_strides(shape), 0));
}

Tensor Tensor::zeros(const Shape& shape) {
  return full(shape, 0.f);
}
Tensor Tensor::ones(const Shape& shape) {
  return full(shape, 1.f);
}

Tensor Tensor::full(const Shape& shape, float value) {
  Tensor t = empty(shape);
  std::fill_n(t.data(), t.numel(), value);
  return t;
}

Tensor Tensor::from_vector(const std::vector<float>& values, const Shape& shape) {
  DD_CHECK(static_cast<int64_t>(values.size()) == shape_numel(shape),
           "Tensor::from_vector: ", values.size(), " values do not fill shape ",
           dd::shape_str(shape));
  Tensor t = empty(shape);
  std::copy(values.begin(), values.end(), t.data());
  return t;
}

Tensor Tensor::arange(int64_t n) {
  Tensor t = empty({n});
  for (int64_t i = 0; i < n; ++i) t.data()[i] = static_cast<float>(i);
  return t;
}

Tensor Tensor::linspace(float lo, float hi, int64_t n) {
  DD_CHECK(n >= 1, "Tensor::linspace: n must be >= 1, got ", n);
  Tensor t = empty({n});
  for (int64_t i = 0; i < n; ++i) {
    t.data()[i] = n == 1 ? lo : lo + (hi - lo) * static_cast<float>(i) / static_cast<float>(n - 1);
  }
  return t;
}

Tensor Tensor::rand(const Shape& shape, Generator& gen, float lo, float hi) {
  Tensor t = empty(shape);
  for (int64_t i = 0; i < t.numel(); ++i) t.data()[i] = gen.uniform(lo, hi);
  return t;
}

Tensor Tensor::randn(const Shape& shape, Generator& gen, float mean, float std) {
  Tensor t = empty(shape);
  for (int64_t i = 0; i < t.numel(); ++i) t.data()[i] = gen.normal(mean, std);
  return t;
}

// ---- metadata ----

TensorImpl& Tensor::impl() const {
  DD_CHECK(impl_ != nullptr, "Tensor: use of an undefined tensor");
  return *impl_;
}

int64_t Tensor::size(int64_t d) const {
  return shape()[wrap_dim(d, dim(), "Tensor::size")];
}

int64_t Tensor::numel() const {
  return shape_numel(shape());
}

bool Tensor::is_contiguous() const {
  int64_t expected = 1;
  for (int64_t d = dim() - 1; d >= 0; --d) {
    if (shape()[d] == 1) continue;  // the stride of a size-1 dim never matters
    if (strides()[d] != expected) return false;
    expected *= shape()[d];
  }
  return true;
}

float Tensor::item() const {
  DD_CHECK(numel() == 1, "Tensor::item: tensor must have one element, got shape ", shape_str());
  return data()[0];
}

float Tensor::at(std::initializer_list<int64_t> index) const {
  DD_CHECK(static_cast<int64_t>(index.size()) == dim(), "Tensor::at: index has ", index.size(),
           " entries for a tensor of shape ", shape_str());
  int64_t off = 0, d = 0;
  for (int64_t i : index) {
    DD_CHECK(i >= 0 && i < shape()[d], "Tensor::at: index ", i, " out of range for dim ", d,
             " of shape ", shape_str());
    off += i * strides()[d++];
  }
  return data()[off];
}

std::vector<float> Tensor::to_vector() const {
  Tensor c = contiguous();
  return std::vector<float>(c.data(), c.data() + c.numel());
}

// ---- views ----

Tensor Tensor::reshape(const Shape& new_shape) const {
  Shape shape_out = new_shape;
  int64_t known = 1, infer = -1;
  for (size_t i = 0; i < shape_out.size(); ++i) {
    if (shape_out[i] == -1) {
      DD_CHECK(infer < 0, "reshape: more than one -1 in ", dd::shape_str(new_shape));
      infer = static_cast<int64_t>(i);
    } else {
      DD_CHECK(shape_out[i] >= 0, "reshape: negative size in ", dd::shape_str(new_shape));
      known *= shape_out[i];
    }
  }
  if (infer >= 0) {
    DD_CHECK(known > 0 && numel() % known == 0, "reshape: cannot reshape ", shape_str(), " into ",
             dd::shape_str(new_shape));
    shape_out[infer] = numel() / known;
  }
  DD_CHECK(shape_numel(shape_out) == numel(), "reshape: cannot reshape ", shape_str(), " (",
           numel(), " elements) into ", dd::shape_str(new_shape));
  if (!is_contiguous()) return contiguous().reshape(shape_out);
  Tensor out = make_view(*this, shape_out, contiguous_strides(shape_out), impl().offset);
  record("reshape", out, {*this}, [in_shape = shape()](const Tensor& g, const Needs&) {
    return Grads{g.reshape(in_shape)};
  });
  return out;
}

Tensor Tensor::view(const Shape& new_shape) const {
  DD_CHECK(is_contiguous(), "view: tensor of shape ", shape_str(),
           " is not contiguous; use reshape() or contiguous()");
  return reshape(new_shape);
}

Tensor Tensor::permute(const Shape& dims) const {
  DD_CHECK(static_cast<int64_t>(dims.size()) == dim(), "permute: ", dims.size(),
           " dims given for a tensor of shape ", shape_str());
  Shape shape_out(dims.size()), strides_out(dims.size()), inverse(dims.size());
  std::vector<bool> seen(dims.size(), false);
  for (size_t i = 0; i < dims.size(); ++i) {
    const int64_t d = wrap_dim(dims[i], dim(), "permute");
    DD_CHECK(!seen[d], "permute: dim ", d, " repeated in ", dd::shape_str(dims));
    seen[d] = true;
    shape_out[i] = shape()[d];
    strides_out[i] = strides()[d];
    inverse[d] = static_cast<int64_t>(i);
  }
  Tensor out = make_view(*this, shape_out, strides_out, impl().offset);
  record("permute", out, {*this},
         [inverse](const Tensor& g, const Needs&) { return Grads{g.permute(inverse)}; });
  return out;
}

Tensor Tensor::transpose(int64_t d0, int64_t d1) const {
  Shape dims(dim());
  std::iota(dims.begin(), dims.end(), 0);
  std::swap(dims[wrap_dim(d0, dim(), "transpose")], dims[wrap_dim(d1, dim(), "transpose")]);
  return permute(dims);
}

Tensor Tensor::narrow(int64_t d, int64_t start, int64_t length) const {
  d = wrap_dim(d, dim(), "narrow");
  DD_CHECK(start >= 0 && length >= 0 && start + length <= shape()[d], "narrow: range [", start,
           ", ", start + length, ") is outside dim ", d, " of shape ", shape_str());
  Shape shape_out = shape();
  shape_out[d] = length;
  Tensor out = make_view(*this, shape_out, strides(), impl().offset + start * strides()[d]);
  record("narrow", out, {*this},
         [in_shape = shape(), d, start, length](const Tensor& g, const Needs&) {
           Tensor full_grad = Tensor::zeros(in_shape);
           full_grad.narrow(d, start, length).copy_(g);
           return Grads{full_grad};
         });
  return out;
}

Tensor Tensor::select(int64_t d, int64_t index) const {
  d = wrap_dim(d, dim(), "select");
  return narrow(d, index, 1).squeeze(d);
}

Tensor Tensor::expand(const Shape& new_shape) const {
  DD_CHECK(static_cast<int64_t>(new_shape.size()) >= dim(), "expand: cannot expand ", shape_str(),
           " to fewer dims ", dd::shape_str(new_shape));
  const int64_t lead = static_cast<int64_t>(new_shape.size()) - dim();
  Shape shape_out(new_shape.size()), strides_out(new_shape.size());
  for (int64_t i = 0; i < static_cast<int64_t>(new_shape.size()); ++i) {
    const int64_t src = i - lead;
    const int64_t have = src >= 0 ? shape()[src] : 1;
    const int64_t want = new_shape[i] == -1 ? have : new_shape[i];
    DD_CHECK(have == want || have == 1, "expand: cannot expand ", shape_str(), " to ",
             dd::shape_str(new_shape), " (dim ", i, ": ", have, " vs ", want, ")");
    shape_out[i] = want;
    strides_out[i] = (src >= 0 && have == want) ? strides()[src] : 0;
  }
  Tensor out = make_view(*this, shape_out, strides_out, impl().offset);
  record("expand", out, {*this}, [in_shape = shape()](const Tensor& g, const Needs&) {
    return Grads{sum_to(g, in_shape)};
  });
  return out;
}

Tensor Tensor::squeeze(int64_t d) const {
  d = wrap_dim(d, dim(), "squeeze");
  DD_CHECK(shape()[d] == 1, "squeeze: dim ", d, " of shape ", shape_str(), " is not 1");
  Shape shape_out = shape(), strides_out = strides();
  shape_out.erase(shape_out.begin() + d);
  strides_out.erase(strides_out.begin() + d);
  Tensor out = make_view(*this, shape_out, strides_out, impl().offset);
  record("squeeze", out, {*this},
         [d](const Tensor& g, const Needs&) { return Grads{g.unsqueeze(d)}; });
  return out;
}

Tensor Tensor::unsqueeze(int64_t d) const {
  d = wrap_dim(d, dim() + 1, "unsqueeze");
  Shape shape_out = shape(), strides_out = strides();
  const int64_t stride = d < dim() ? strides()[d] * shape()[d] : 1;
  shape_out.insert(shape_out.begin() + d, 1);
  strides_out.insert(strides_out.begin() + d, stride);
  Tensor out = make_view(*this, shape_out, strides_out, impl().offset);
  record("unsqueeze", out, {*this},
         [d](const Tensor& g, const Needs&) { return Grads{g.squeeze(d)}; });
  return out;
}

Tensor Tensor::contiguous() const {
  if (is_contiguous()) return *this;
  return clone();
}

Tensor Tensor::clone() const {
  const profile::Scope profile_scope("copy");
  Tensor out = empty(shape());
  strided_copy(out, *this);
  record("clone", out, {*this}, [](const Tensor& g, const Needs&) { return Grads{g}; });
  return out;
}

// ---- autograd ----

Tensor& Tensor::set_requires_grad(bool value) {
  DD_CHECK(is_leaf(), "set_requires_grad: only leaf tensors can change requires_grad");
  impl().requires_grad = value;
  return *this;
}

Tensor Tensor::grad() const {
  return impl().grad ? Tensor(impl().grad) : Tensor();
}

void Tensor::zero_grad() {
  impl().grad.reset();
}

void Tensor::backward(const Tensor& gradient, bool retain_graph) const {
  run_backward(*this, gradient, retain_graph);
}

Tensor Tensor::detach() const {
  return make_view(*this, shape(), strides(), impl().offset);
}

// ---- in place ----

Tensor& Tensor::fill_(float value) {
  begin_inplace(*this, "fill_");
  if (is_contiguous()) {
    std::fill_n(data(), numel(), value);
  } else {
    copy_(Tensor::scalar(value));
  }
  return *this;
}

Tensor& Tensor::copy_(const Tensor& src) {
  begin_inplace(*this, "copy_");
  strided_copy(*this, src.detach().expand(shape()));
  return *this;
}

Tensor& Tensor::add_(const Tensor& other, float alpha) {
  begin_inplace(*this, "add_");
  DD_CHECK(is_contiguous(), "add_: target must be contiguous, got strides ",
           dd::shape_str(strides()));
  Tensor o = other.detach().expand(shape()).contiguous();
  float* d = data();
  const float* s = o.data();
  const int64_t n = numel();
#pragma omp parallel for schedule(static) if (n > 65536)
  for (int64_t i = 0; i < n; ++i) d[i] += alpha * s[i];
  return *this;
}

Tensor& Tensor::mul_(float value) {
  begin_inplace(*this, "mul_");
  DD_CHECK(is_contiguous(), "mul_: target must be contiguous");
  float* d = data();
  const int64_t n = numel();
#pragma omp parallel for schedule(static) if (n > 65536)
  for (int64_t i = 0; i < n; ++i) d[i] *= value;
  return *this;
}

}  // namespace dd
