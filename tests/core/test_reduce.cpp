// Reductions, matmul, concat/stack/masked_select: values and gradients.
#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <limits>

#include "core/ops.h"
#include "gradcheck.h"

using namespace dd;
using test::check_gradients;

TEST_CASE("sum and mean over dims", "[reduce]") {
  Tensor t = Tensor::arange(24).reshape({2, 3, 4});
  CHECK(sum(t).item() == 276.f);  // 0 + 1 + ... + 23
  CHECK(mean(t).item() == 11.5f);
  Tensor s =
      sum(t, {0, 2});  // [3]: sum over i, k of 12 i + 4 j + k = 2*4*4j + 4*12 + 2*6 = 32 j + 60
  CHECK(s.to_vector() == std::vector<float>{60, 92, 124});
  CHECK(sum(t, {1}, true).shape() == Shape{2, 1, 4});
  CHECK(mean(t, {-1}).at({1, 2}) == 12 + 8 + 1.5f);
  Generator gen(21);
  Tensor x = Tensor::randn({2, 3, 4}, gen).set_requires_grad();
  check_gradients([](const std::vector<Tensor>& v) { return sum(v[0], {0, 2}, true); }, {x});
  check_gradients([](const std::vector<Tensor>& v) { return mean(v[0], {1}); }, {x});
  check_gradients([](const std::vector<Tensor>& v) { return mean(v[0]); }, {x});
  CHECK_THROWS_WITH(sum(t, {3}), Catch::Contains("sum: dim 3 is out of range"));
  // Empty sets: a sum over no elements is 0 (as torch.sum), a mean over none is refused, and
  // no kept rows give an empty result (also past the 65536 columns where one row is split
  // between the threads).
  CHECK(sum(Tensor::zeros({3, 0}), {1}).to_vector() == std::vector<float>{0, 0, 0});
  CHECK(sum(Tensor::zeros({0})).item() == 0.f);
  CHECK(sum(Tensor::zeros({0, 70000}), {1}).shape() == Shape{0});
  CHECK_THROWS_WITH(mean(Tensor::zeros({3, 0}), {1}),
                    Catch::Contains("mean: mean over an empty set of elements of shape [3, 0]"));
}

TEST_CASE("min, max, argmin, argmax over a dim", "[reduce]") {
  Tensor t = Tensor::from_vector({3, 1, 2, 1, 5, 0}, {2, 3});
  auto [v, i] = min(t, 1);
  CHECK(v.to_vector() == std::vector<float>{1, 0});
  CHECK(i.to_vector() == std::vector<float>{1, 2});
  CHECK(argmax(t, 0).to_vector() == std::vector<float>{0, 1, 0});  // first max on ties
  CHECK(max(t, 0, true).first.shape() == Shape{1, 3});
  Generator gen(22);
  // Distinct values 0.1 apart (a shuffled 0.1 * arange): no element changes rank under +-eps.
  std::vector<float> values(60);
  for (int i = 0; i < 60; ++i) values[i] = 0.1f * static_cast<float>(i);
  std::shuffle(values.begin(), values.end(), gen.engine());
  Tensor x = Tensor::from_vector(values, {3, 4, 5}).set_requires_grad();
  check_gradients([](const std::vector<Tensor>& v) { return min(v[0], 1).first; }, {x});
  check_gradients([](const std::vector<Tensor>& v) { return max(v[0], -1, true).first; }, {x});
}

TEST_CASE("min and max over a dim return the first NaN of a row as PyTorch", "[reduce]") {
  // torch.max(a, 1) on these rows: (3, 1), (nan, 1), (nan, 0); the gradient goes to that index. A
  // comparison with NaN is false, so without the rule row 1 would give 5 and hide the NaN.
  const float nan = std::numeric_limits<float>::quiet_NaN();
  Tensor a = Tensor::from_vector({1, 3, 3, 2, 2, nan, 5, nan, nan, 0, 0, 0}, {3, 4});
  a.set_requires_grad();
  auto [v, i] = max(a, 1);
  CHECK(v.to_vector()[0] == 3.f);
  CHECK(std::isnan(v.to_vector()[1]));
  CHECK(std::isnan(v.to_vector()[2]));
  CHECK(i.to_vector() == std::vector<float>{1, 1, 0});
  sum(v).backward();
  CHECK(a.grad().to_vector() == std::vector<float>{0, 1, 0, 0, 0, 1, 0, 0, 1, 0, 0, 0});
  CHECK(argmin(a, 1).to_vector() == std::vector<float>{0, 1, 0});
  CHECK(argmax(a.narrow(1, 2, 2), 1).to_vector() == std::vector<float>{0, 1, 0});
}

TEST_CASE("matmul 2-d and batched", "[reduce]") {
  Tensor a = Tensor::from_vector({1, 2, 3, 4, 5, 6}, {2, 3});
  Tensor b = Tensor::from_vector({1, 0, 0, 1, 1, 1}, {3, 2});
  CHECK(matmul(a, b).to_vector() == std::vector<float>{4, 5, 10, 11});
  Generator gen(23);
  check_gradients([](const std::vector<Tensor>& v) { return matmul(v[0], v[1]); },
                  {Tensor::randn({3, 4}, gen).set_requires_grad(),
                   Tensor::randn({4, 2}, gen).set_requires_grad()});
  check_gradients([](const std::vector<Tensor>& v) { return matmul(v[0], v[1]); },
                  {Tensor::randn({2, 3, 4}, gen).set_requires_grad(),
                   Tensor::randn({2, 4, 5}, gen).set_requires_grad()});
  CHECK_THROWS_WITH(matmul(a, a), Catch::Contains("matmul: inner sizes differ: [2, 3] x [2, 3]"));
}

TEST_CASE("concat, stack, masked_select", "[reduce]") {
  Tensor a = Tensor::arange(4).reshape({2, 2}), b = Tensor::full({2, 1}, 9.f);
  CHECK(concat({a, b}, 1).to_vector() == std::vector<float>{0, 1, 9, 2, 3, 9});
  CHECK(stack({a, a}, 0).shape() == Shape{2, 2, 2});
  CHECK(masked_select(a, gt(a, 1.5f)).to_vector() == std::vector<float>{2, 3});
  CHECK_THROWS_WITH(concat({a, Tensor::zeros({3, 1})}, 1),
                    Catch::Contains("concat: tensor 1 has shape [3, 1] but tensor 0 has [2, 2]"));
  Generator gen(24);
  check_gradients(
      [](const std::vector<Tensor>& v) {
        return concat({v[0], v[1]}, 1);
      },
      {Tensor::randn({2, 3, 2}, gen).set_requires_grad(),
       Tensor::randn({2, 1, 2}, gen).set_requires_grad()});
  check_gradients(
      [](const std::vector<Tensor>& v) {
        return stack({v[0], v[1]}, 2);
      },
      {Tensor::randn({2, 3}, gen).set_requires_grad(),
       Tensor::randn({2, 3}, gen).set_requires_grad()});
  Tensor mask = gt(Tensor::rand({3, 4}, gen), 0.5f);
  check_gradients([mask](const std::vector<Tensor>& v) { return masked_select(v[0], mask); },
                  {Tensor::randn({3, 4}, gen).set_requires_grad()});
}

TEST_CASE("first_non_finite names the first tensor with a NaN or Inf and that element",
          "[reduce]") {
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const float inf = std::numeric_limits<float>::infinity();
  // Finite values whose sum overflows float are still finite elements: a sum would flag them.
  const Tensor big = Tensor::full({4}, 3e38f);
  const Tensor with_inf = Tensor::from_vector({1.f, 2.f, -inf, 4.f}, {2, 2});
  Tensor with_nan = Tensor::zeros({1000});
  with_nan.data()[777] = nan;
  CHECK(first_non_finite({big, Tensor(), Tensor::ones({3})}).tensor == -1);
  // In order: tensor 2 holds the -Inf, tensor 3 a NaN; tensor 1 is undefined and skipped.
  const NonFinite f = first_non_finite({big, Tensor(), with_inf, with_nan});
  CHECK(f.tensor == 2);
  CHECK(f.value == -inf);
  const NonFinite g = first_non_finite({with_nan, with_inf});
  CHECK(g.tensor == 0);
  CHECK(std::isnan(g.value));
  // A non-contiguous view is read by value, not by its storage order.
  const Tensor t = Tensor::from_vector({1.f, nan, 3.f, 4.f}, {2, 2}).permute({1, 0});
  CHECK(first_non_finite({t.narrow(0, 0, 1)}).tensor == -1);  // column 0: 1, 3
  CHECK(first_non_finite({t.narrow(0, 1, 1)}).tensor == 0);   // column 1: NaN, 4
}
