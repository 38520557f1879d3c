// Pointwise ops: values on hand-checkable inputs and finite-difference gradients.
#include <catch2/catch.hpp>
#include <cmath>
#include <limits>

#include "core/kernels/exp.h"
#include "core/ops.h"
#include "gradcheck.h"

using namespace dd;
using test::check_gradients;

namespace {
// Values in [0.2, 1.5] with random signs: away from 0, the kink of abs/relu/elu.
Tensor away_from_zero(const Shape& shape, Generator& gen) {
  Tensor t = Tensor::rand(shape, gen, 0.2f, 1.5f);
  for (int64_t i = 0; i < t.numel(); ++i) {
    if (gen.uniform() < 0.5f) t.data()[i] = -t.data()[i];
  }
  return t.set_requires_grad();
}
using Fn = std::function<Tensor(const std::vector<Tensor>&)>;
}  // namespace

TEST_CASE("pointwise values", "[elementwise]") {
  Tensor x = Tensor::from_vector({-2.f, -0.5f, 0.f, 0.5f, 2.f}, {5});
  CHECK(relu(x).to_vector() == std::vector<float>{0, 0, 0, 0.5f, 2});
  CHECK(clamp(x, -1.f, 1.f).to_vector() == std::vector<float>{-1, -0.5f, 0, 0.5f, 1});
  CHECK(abs(x).to_vector() == std::vector<float>{2, 0.5f, 0, 0.5f, 2});
  CHECK(elu(x).at({0}) == Approx(std::exp(-2.f) - 1.f));
  CHECK(sigmoid(x).at({2}) == 0.5f);
  CHECK(where(gt(x, 0.f), x, neg(x)).to_vector() == abs(x).to_vector());
  CHECK(minimum(x, Tensor::scalar(0.f)).to_vector() == std::vector<float>{-2, -0.5f, 0, 0, 0});
  CHECK(maximum(x, Tensor::scalar(0.f)).to_vector() == relu(x).to_vector());
  CHECK(pow(Tensor::full({1}, 4.f), 1.5f).item() == Approx(8.f));
  CHECK(pow(Tensor::full({1}, 4.f), -1.f).item() == 0.25f);
  CHECK(pow(Tensor::full({1}, 4.f), -2.f).item() == 0.0625f);
  CHECK(pow(Tensor::full({1}, -3.f), 2.f).item() == 9.f);
  CHECK(pow(Tensor::full({1}, -3.f), 0.f).item() == 1.f);
  CHECK(div(Tensor::full({1}, 3.f), Tensor::full({1}, 4.f)).item() == 0.75f);
  // x^0 is constant: its gradient is 0, also at x = 0 and infinity, where e x^(e-1) = 0 * inf.
  Tensor at_kinks = Tensor::from_vector({0.f, 1.f, INFINITY}, {3}).set_requires_grad();
  sum(pow(at_kinks, 0.f)).backward();
  CHECK(at_kinks.grad().to_vector() == std::vector<float>{0, 0, 0});
}

TEST_CASE("binary ops: gradients with broadcasting", "[elementwise]") {
  Generator gen(11);
  const std::vector<std::pair<const char*, Fn>> ops = {
      {"add", [](const std::vector<Tensor>& v) { return add(v[0], v[1]); }},
      {"sub", [](const std::vector<Tensor>& v) { return sub(v[0], v[1]); }},
      {"mul", [](const std::vector<Tensor>& v) { return mul(v[0], v[1]); }},
      {"div", [](const std::vector<Tensor>& v) { return div(v[0], v[1]); }},
  };
  for (const auto& [name, fn] : ops) {
    SECTION(name) {
      // [2, 3, 4] with [3, 1]: broadcast over dim 0 and dim 2.
      check_gradients(fn, {away_from_zero({2, 3, 4}, gen), away_from_zero({3, 1}, gen)});
    }
  }
}

TEST_CASE("minimum and maximum send the gradient to the chosen side", "[elementwise]") {
  Generator gen(12);
  Tensor a = away_from_zero({3, 4}, gen), b = away_from_zero({3, 4}, gen);
  // Keep |a - b| > 2 eps so no element switches side under the finite difference.
  for (int64_t i = 0; i < a.numel(); ++i) {
    if (std::fabs(a.data()[i] - b.data()[i]) < 0.05f) b.data()[i] += 0.1f;
  }
  check_gradients([](const std::vector<Tensor>& v) { return minimum(v[0], v[1]); }, {a, b});
  check_gradients([](const std::vector<Tensor>& v) { return maximum(v[0], v[1]); }, {a, b});
}

TEST_CASE("minimum and maximum split a tie and carry a NaN as PyTorch", "[elementwise]") {
  // PyTorch (derivatives.yaml): a side gets the gradient unless the other wins strictly, so a
  // tie gives each side half, and a NaN on either side is the result and sends the whole gradient
  // to both sides (every comparison with it is false).
  const float nan = std::numeric_limits<float>::quiet_NaN();
  Tensor a = Tensor::from_vector({1, 2, 3, nan, 5}, {5}).set_requires_grad();
  Tensor b = Tensor::from_vector({1, 1, 4, 0, nan}, {5}).set_requires_grad();
  const Tensor big = maximum(a, b);
  const std::vector<float> v = big.to_vector();
  CHECK(v[0] == 1.f);
  CHECK(v[1] == 2.f);
  CHECK(v[2] == 4.f);
  CHECK(std::isnan(v[3]));
  CHECK(std::isnan(v[4]));
  sum(big).backward();
  CHECK(a.grad().to_vector() == std::vector<float>{0.5f, 1, 0, 1, 1});
  CHECK(b.grad().to_vector() == std::vector<float>{0.5f, 0, 1, 1, 1});
  a.zero_grad();
  b.zero_grad();
  const Tensor small = minimum(a, b);
  CHECK(small.to_vector()[1] == 1.f);
  CHECK(std::isnan(small.to_vector()[3]));
  sum(small).backward();
  CHECK(a.grad().to_vector() == std::vector<float>{0.5f, 0, 1, 1, 1});
  CHECK(b.grad().to_vector() == std::vector<float>{0.5f, 1, 0, 1, 1});
}

TEST_CASE("clamp passes the gradient at its bounds as PyTorch", "[elementwise]") {
  // torch.clamp's backward keeps the gradient where lo <= x <= hi: 1 at -0.5 and 0.5 themselves.
  Tensor x = Tensor::from_vector({-1, -0.5f, 0, 0.5f, 1}, {5}).set_requires_grad();
  sum(clamp(x, -0.5f, 0.5f)).backward();
  CHECK(x.grad().to_vector() == std::vector<float>{0, 1, 1, 1, 0});
}

TEST_CASE("unary ops: gradients", "[elementwise]") {
  Generator gen(13);
  const std::vector<std::pair<const char*, Fn>> ops = {
      {"neg", [](const std::vector<Tensor>& v) { return neg(v[0]); }},
      {"exp", [](const std::vector<Tensor>& v) { return exp(v[0]); }},
      {"log", [](const std::vector<Tensor>& v) { return log(abs(v[0])); }},
      {"abs", [](const std::vector<Tensor>& v) { return abs(v[0]); }},
      {"sqrt", [](const std::vector<Tensor>& v) { return sqrt(abs(v[0])); }},
      {"pow", [](const std::vector<Tensor>& v) { return pow(abs(v[0]), 2.5f); }},
      // The exponents that take plain arithmetic instead of std::pow, forward and backward.
      {"pow -1", [](const std::vector<Tensor>& v) { return pow(abs(v[0]), -1.f); }},
      {"pow 2", [](const std::vector<Tensor>& v) { return pow(v[0], 2.f); }},
      {"pow 1", [](const std::vector<Tensor>& v) { return pow(v[0], 1.f); }},
      {"pow 0", [](const std::vector<Tensor>& v) { return pow(abs(v[0]), 0.f); }},
      {"clamp", [](const std::vector<Tensor>& v) { return clamp(v[0], -1.f, 0.9f); }},
      {"relu", [](const std::vector<Tensor>& v) { return relu(v[0]); }},
      {"elu", [](const std::vector<Tensor>& v) { return elu(v[0]); }},
      {"sigmoid", [](const std::vector<Tensor>& v) { return sigmoid(v[0]); }},
      {"scalar", [](const std::vector<Tensor>& v) { return mul(add(v[0], 2.f), 3.f); }},
  };
  for (const auto& [name, fn] : ops) {
    SECTION(name) {
      Tensor x = away_from_zero({2, 3, 5}, gen);
      // clamp: keep clear of the bounds -1 and 0.9.
      for (int64_t i = 0; i < x.numel(); ++i) {
        float& v = x.data()[i];
        if (std::fabs(v + 1.f) < 0.05f || std::fabs(v - 0.9f) < 0.05f) v *= 0.8f;
      }
      check_gradients(fn, {x});
    }
  }
}

TEST_CASE("where routes the gradient by the condition", "[elementwise]") {
  Generator gen(14);
  Tensor cond = gt(Tensor::rand({3, 4}, gen), 0.5f);
  check_gradients([cond](const std::vector<Tensor>& v) { return where(cond, v[0], v[1]); },
                  {away_from_zero({3, 4}, gen), away_from_zero({4}, gen)});
}

TEST_CASE("large maps take every element once on every path", "[elementwise]") {
  // 3 x 50000 elements: above the size at which the maps split work between threads, so each
  // path below runs in parallel. Expected values are computed element by element here.
  const int64_t R = 3, C = 50000;
  Generator gen(7);
  const Tensor a = Tensor::rand({R, C}, gen, -1.f, 1.f);
  const Tensor b = Tensor::rand({R, C}, gen, -1.f, 1.f);
  const Tensor c = Tensor::rand({R, C}, gen, 0.5f, 1.5f);
  const Tensor row = Tensor::rand({1, C}, gen, -1.f, 1.f);  // broadcast along the rows
  const Tensor col = Tensor::rand({R, 1}, gen, -1.f, 1.f);  // broadcast along each row's run
  auto at = [](const Tensor& t, int64_t r, int64_t k) {
    return t.data()[std::min(r, t.size(0) - 1) * t.size(1) + std::min(k, t.size(1) - 1)];
  };
  // where() is a ternary map: contiguous operands (the flat loop), then a transposed view of
  // each (strided runs, not unit stride).
  const Tensor w = where(gt(c, 1.f), a, b);
  const Tensor wt = where(gt(c.transpose(0, 1), 1.f), a.transpose(0, 1), b.transpose(0, 1));
  // Binary maps: both operands along the run, b broadcast along it, a broadcast along it, and a
  // row broadcast over rows (unit-stride runs, fewer runs than elements).
  const Tensor s_col = add(a, col), s_col2 = sub(col, a), s_row = mul(a, row);
  // A unary map over a narrowed view: rows of C - 1 unit-stride elements, not one flat block.
  const Tensor narrowed = exp(a.narrow(1, 1, C - 1));
  // A copy of a transposed view and back (strided runs both ways).
  const Tensor copied = a.transpose(0, 1).contiguous().transpose(0, 1).contiguous();
  // One run only (all of a, with a one-element tensor broadcast along it): cut between threads.
  const Tensor two = Tensor::from_vector({2.f}, {1});
  const Tensor flat = mul(a.reshape({R * C}), two);
  int64_t wrong = 0;
  for (int64_t r = 0; r < R; ++r) {
    for (int64_t k = 0; k < C; ++k) {
      const float want_w = at(c, r, k) > 1.f ? at(a, r, k) : at(b, r, k);
      wrong += w.data()[r * C + k] != want_w;
      wrong += wt.data()[k * R + r] != want_w;
      wrong += s_col.data()[r * C + k] != at(a, r, k) + at(col, r, 0);
      wrong += s_col2.data()[r * C + k] != at(col, r, 0) - at(a, r, k);
      wrong += s_row.data()[r * C + k] != at(a, r, k) * at(row, 0, k);
      wrong += copied.data()[r * C + k] != at(a, r, k);
      wrong += flat.data()[r * C + k] != 2.f * at(a, r, k);
      if (k >= 1) wrong += narrowed.data()[r * (C - 1) + k - 1] != exp_f32(at(a, r, k));
    }
  }
  CHECK(wrong == 0);
}
