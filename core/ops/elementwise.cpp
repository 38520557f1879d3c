// Pointwise ops and their backward. Each backward is one fused map over (grad, saved input or
// output), so it is one pass over memory, never a chain of generic ops.
#include <cmath>

#include "core/autograd.h"
#include "core/kernels/elementwise.h"
#include "core/kernels/exp.h"
#include "core/ops.h"
#include "core/profile.h"

namespace dd {

Shape broadcast_shapes(const Shape& a, const Shape& b, const char* op) {
  const size_t n = std::max(a.size(), b.size());
  Shape out(n);
  for (size_t i = 0; i < n; ++i) {
    const int64_t da = i < n - a.size() ? 1 : a[i - (n - a.size())];
    const int64_t db = i < n - b.size() ? 1 : b[i - (n - b.size())];
    DD_CHECK(da == db || da == 1 || db == 1, op, ": shapes ", shape_str(a), " and ", shape_str(b),
             " do not broadcast (dim ", i, ": ", da, " vs ", db, ")");
    out[i] = da == 1 ? db : da;
  }
  return out;
}

Tensor sum_to(const Tensor& grad, const Shape& shape) {
  if (grad.shape() == shape) return grad;
  const int64_t lead = grad.dim() - static_cast<int64_t>(shape.size());
  DD_CHECK(lead >= 0, "sum_to: cannot sum ", grad.shape_str(), " to the larger ", shape_str(shape));
  Shape dims;
  for (int64_t d = 0; d < grad.dim(); ++d) {
    if (d < lead || (shape[d - lead] == 1 && grad.shape()[d] != 1)) dims.push_back(d);
  }
  Tensor reduced = dims.empty() ? grad : sum(grad, dims, /*keepdim=*/true);
  return reduced.reshape(shape);
}

// ---- binary ----

Tensor add(const Tensor& a, const Tensor& b) {
  const profile::Scope profile_scope("add");
  Tensor out = binary_map(
      a, b, [](float x, float y) { return x + y; }, "add");
  record("add", out, {a, b}, [sa = a.shape(), sb = b.shape()](const Tensor& g, const Needs& n) {
    return Grads{n[0] ? sum_to(g, sa) : Tensor(), n[1] ? sum_to(g, sb) : Tensor()};
  });
  return out;
}

Tensor sub(const Tensor& a, const Tensor& b) {
  const profile::Scope profile_scope("sub");
  Tensor out = binary_map(
      a, b, [](float x, float y) { return x - y; }, "sub");
  record("sub", out, {a, b}, [sa = a.shape(), sb = b.shape()](const Tensor& g, const Needs& n) {
    return Grads{n[0] ? sum_to(g, sa) : Tensor(), n[1] ? sum_to(neg(g), sb) : Tensor()};
  });
  return out;
}

Tensor mul(const Tensor& a, const Tensor& b) {
  const profile::Scope profile_scope("mul");
  Tensor out = binary_map(
      a, b, [](float x, float y) { return x * y; }, "mul");
  record("mul", out, {a, b}, [a = a.detach(), b = b.detach()](const Tensor& g, const Needs& n) {
    return Grads{n[0] ? sum_to(mul(g, b), a.shape()) : Tensor(),
                 n[1] ? sum_to(mul(g, a), b.shape()) : Tensor()};
  });
  return out;
}

Tensor div(const Tensor& a, const Tensor& b) {
  const profile::Scope profile_scope("div");
  Tensor out = binary_map(
      a, b, [](float x, float y) { return x / y; }, "div");
  record("div", out, {a, b}, [a = a.detach(), b = b.detach()](const Tensor& g, const Needs& n) {
    Grads grads(2);
    if (n[0]) grads[0] = sum_to(div(g, b), a.shape());
    if (n[1]) {
      // d(a/b)/db = -a / b^2
      Tensor gb = ternary_map(
          g, a, b, [](float gg, float x, float y) { return -gg * x / (y * y); }, "div backward");
      grads[1] = sum_to(gb, b.shape());
    }
    return grads;
  });
  return out;
}

namespace {

// minimum/maximum with PyTorch's forward and backward (derivatives.yaml): the result is NaN when
// either side is; a gets the gradient unless b wins strictly, b unless a wins strictly, and a tie
// gives each half. `a_wins(x, y)` is x < y for minimum, x > y for maximum (false for NaN, so a NaN
// side gets the whole gradient, as in PyTorch).
template <typename AWins>
Tensor select_binary(const Tensor& a, const Tensor& b, AWins a_wins, const char* name) {
  const profile::Scope profile_scope(name);
  Tensor out = binary_map(
      a, b,
      [a_wins](float x, float y) { return (x != x || y != y) ? x + y : (a_wins(y, x) ? y : x); },
      name);
  record(name, out, {a, b},
         [a = a.detach(), b = b.detach(), a_wins, name](const Tensor& g, const Needs& n) {
           Grads grads(2);
           if (n[0]) {
             Tensor ga = ternary_map(
                 g, a, b,
                 [a_wins](float gg, float x, float y) {
                   return x == y ? 0.5f * gg : (a_wins(y, x) ? 0.f : gg);
                 },
                 name);
             grads[0] = sum_to(ga, a.shape());
           }
           if (n[1]) {
             Tensor gb = ternary_map(
                 g, a, b,
                 [a_wins](float gg, float x, float y) {
                   return x == y ? 0.5f * gg : (a_wins(x, y) ? 0.f : gg);
                 },
                 name);
             grads[1] = sum_to(gb, b.shape());
           }
           return grads;
         });
  return out;
}

}  // namespace

Tensor minimum(const Tensor& a, const Tensor& b) {
  return select_binary(
      a, b, [](float x, float y) { return x < y; }, "minimum");
}

Tensor maximum(const Tensor& a, const Tensor& b) {
  return select_binary(
      a, b, [](float x, float y) { return x > y; }, "maximum");
}

Tensor where(const Tensor& cond, const Tensor& a, const Tensor& b) {
  const profile::Scope profile_scope("where");
  Tensor out = ternary_map(
      cond, a, b, [](float c, float x, float y) { return c != 0.f ? x : y; }, "where");
  record("where", out, {a, b},
         [cond = cond.detach(), sa = a.shape(), sb = b.shape()](const Tensor& g, const Needs& n) {
           Grads grads(2);
           if (n[0]) {
             grads[0] = sum_to(
                 binary_map(
                     g, cond, [](float gg, float c) { return c != 0.f ? gg : 0.f; }, "where"),
                 sa);
           }
           if (n[1]) {
             grads[1] = sum_to(
                 binary_map(
                     g, cond, [](float gg, float c) { return c != 0.f ? 0.f : gg; }, "where"),
                 sb);
           }
           return grads;
         });
  return out;
}

Tensor gt(const Tensor& a, const Tensor& b) {
  const profile::Scope profile_scope("compare");
  return binary_map(
      a.detach(), b.detach(), [](float x, float y) { return x > y ? 1.f : 0.f; }, "gt");
}
Tensor lt(const Tensor& a, const Tensor& b) {
  const profile::Scope profile_scope("compare");
  return binary_map(
      a.detach(), b.detach(), [](float x, float y) { return x < y ? 1.f : 0.f; }, "lt");
}
Tensor gt(const Tensor& a, float b) {
  const profile::Scope profile_scope("compare");
  return unary_map(a, [b](float x) { return x > b ? 1.f : 0.f; });
}
Tensor lt(const Tensor& a, float b) {
  const profile::Scope profile_scope("compare");
  return unary_map(a, [b](float x) { return x < b ? 1.f : 0.f; });
}

// ---- with a scalar ----

Tensor add(const Tensor& a, float b) {
  const profile::Scope profile_scope("add_scalar");
  Tensor out = unary_map(a, [b](float x) { return x + b; });
  record("add_scalar", out, {a}, [](const Tensor& g, const Needs&) { return Grads{g}; });
  return out;
}

Tensor mul(const Tensor& a, float b) {
  const profile::Scope profile_scope("mul_scalar");
  Tensor out = unary_map(a, [b](float x) { return x * b; });
  record("mul_scalar", out, {a}, [b](const Tensor& g, const Needs&) { return Grads{mul(g, b)}; });
  return out;
}

namespace {

// Calls body(power) with a functor power(x) = x^e, specialised for the exponents the method uses
// (depth = disparity^-1, and its derivative's -2) as plain arithmetic: std::pow is a scalar libm
// call that keeps the whole loop scalar.
template <typename Body>
Tensor with_power(float e, Body body) {
  if (e == -1.f) return body([](float x) { return 1.f / x; });
  if (e == -2.f) return body([](float x) { return 1.f / (x * x); });
  if (e == 2.f) return body([](float x) { return x * x; });
  if (e == 1.f) return body([](float x) { return x; });
  if (e == 0.f) return body([](float) { return 1.f; });
  return body([e](float x) { return std::pow(x, e); });
}

}  // namespace

Tensor pow(const Tensor& a, float e) {
  const profile::Scope profile_scope("pow");
  Tensor out = with_power(e, [&](auto power) { return unary_map(a, power); });
  record("pow", out, {a}, [a = a.detach(), e](const Tensor& g, const Needs&) {
    // x^0 is constant: its gradient is 0 everywhere, also where x^-1 is not finite (0, +-inf).
    if (e == 0.f) return Grads{Tensor::zeros(a.shape())};
    // d(x^e)/dx = e x^(e-1), one fused map
    return Grads{with_power(e - 1.f, [&](auto power) {
      return binary_map(
          g, a, [power, e](float gg, float x) { return gg * e * power(x); }, "pow backward");
    })};
  });
  return out;
}

// ---- unary ----

namespace {

// A unary op whose derivative is a function of the input x and output y: grad_in = g * dfdx(x, y).
// A derivative that selects by a condition does so with select_bits (exp.h): from `c ? 1 : 0` GCC
// moves the multiplication by g under the condition (g * 0 does not fold), and without AVX-512
// the loop then stays scalar (ReLU's backward: 7.3 ms a step on AVX2).
template <typename F, typename D>
Tensor unary_op(const Tensor& a, F f, D dfdx, const char* name) {
  const profile::Scope profile_scope(name);
  Tensor out = unary_map(a, f);
  record(name, out, {a},
         [a = a.detach(), y = out.detach(), dfdx, name](const Tensor& g, const Needs&) {
           return Grads{ternary_map(
               g, a, y, [dfdx](float gg, float x, float yy) { return gg * dfdx(x, yy); }, name)};
         });
  return out;
}

}  // namespace

Tensor neg(const Tensor& a) {
  const profile::Scope profile_scope("neg");
  Tensor out = unary_map(a, [](float x) { return -x; });
  record("neg", out, {a}, [](const Tensor& g, const Needs&) { return Grads{neg(g)}; });
  return out;
}

Tensor exp(const Tensor& a) {
  return unary_op(
      a, [](float x) { return exp_f32(x); }, [](float, float y) { return y; }, "exp");
}

Tensor log(const Tensor& a) {
  return unary_op(
      a, [](float x) { return std::log(x); }, [](float x, float) { return 1.f / x; }, "log");
}

Tensor abs(const Tensor& a) {
  return unary_op(
      a, [](float x) { return std::fabs(x); },
      [](float x, float) { return select_bits(x > 0.f, 1.f, select_bits(x < 0.f, -1.f, 0.f)); },
      "abs");
}

Tensor sqrt(const Tensor& a) {
  return unary_op(
      a, [](float x) { return std::sqrt(x); }, [](float, float y) { return 0.5f / y; }, "sqrt");
}

Tensor clamp(const Tensor& a, float lo, float hi) {
  DD_CHECK(lo <= hi, "clamp: lo must be <= hi, got lo = ", lo, ", hi = ", hi);
  return unary_op(
      a, [lo, hi](float x) { return x < lo ? lo : (x > hi ? hi : x); },
      [lo, hi](float x, float) { return select_bits(x >= lo && x <= hi, 1.f, 0.f); }, "clamp");
}

Tensor relu(const Tensor& a) {
  // The backward reads the sign of the output only (as an in-place ReLU would allow).
  return unary_op(
      a, [](float x) { return x > 0.f ? x : 0.f; },
      [](float, float y) { return select_bits(y > 0.f, 1.f, 0.f); }, "relu");
}

Tensor elu(const Tensor& a, float alpha) {
  return unary_op(
      a,
      [alpha](float x) {
        // Computed for every x, then selected by bits: with the call under the condition GCC 12
        // does not vectorise the loop (a tenth of the speed; exp.h).
        const float negative = alpha * expm1_f32(x);
        return select_bits(x > 0.f, x, negative);
      },
      [alpha](float x, float y) { return select_bits(x > 0.f, 1.f, y + alpha); }, "elu");
}

Tensor sigmoid(const Tensor& a) {
  return unary_op(
      a, [](float x) { return 1.f / (1.f + exp_f32(-x)); },
      [](float, float y) { return y * (1.f - y); }, "sigmoid");
}

}  // namespace dd
