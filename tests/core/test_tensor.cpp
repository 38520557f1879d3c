// Tensors: factories, views without copies, contiguous(), broadcasting, in-place rules, the pool.
#include <catch2/catch.hpp>

#include "core/autograd.h"
#include "core/ops.h"
#include "core/storage.h"

using namespace dd;

TEST_CASE("views share storage and index like PyTorch", "[tensor]") {
  Tensor t = Tensor::arange(24).reshape({2, 3, 4});  // t[i][j][k] = 12 i + 4 j + k
  CHECK(t.data() == t.reshape({6, 4}).data());       // a view, not a copy
  Tensor p = t.permute({2, 0, 1});                   // [4, 2, 3]
  CHECK(p.shape() == Shape{4, 2, 3});
  CHECK(p.data() == t.data());
  CHECK(!p.is_contiguous());
  CHECK(p.at({3, 1, 2}) == 12 * 1 + 4 * 2 + 3);  // = t[1][2][3] = 23
  Tensor n = t.narrow(2, 1, 2);                  // columns 1..2
  CHECK(n.shape() == Shape{2, 3, 2});
  CHECK(n.at({1, 0, 1}) == 12 + 0 + 2);
  CHECK(n.data() == t.data() + 1);
  Tensor s = t.select(1, 2);  // [2, 4], t[:, 2, :]
  CHECK(s.at({1, 3}) == 12 + 8 + 3);
  Tensor e = Tensor::from_vector({1, 2, 3}, {3, 1}).expand({3, 4});
  CHECK(e.strides() == Shape{1, 0});
  CHECK(e.at({2, 3}) == 3);
  // contiguous() copies a permuted view into row-major order.
  Tensor c = p.contiguous();
  CHECK(c.is_contiguous());
  CHECK(c.to_vector()[1 * 6 + 0 * 3 + 2] == t.at({0, 2, 1}));
  CHECK(t.unsqueeze(0).shape() == Shape{1, 2, 3, 4});
  CHECK(t.unsqueeze(0).squeeze(0).shape() == Shape{2, 3, 4});
  CHECK(t.reshape({-1, 4}).shape() == Shape{6, 4});
}

TEST_CASE("reshape of a non-contiguous tensor copies, view refuses", "[tensor]") {
  Tensor p = Tensor::arange(6).reshape({2, 3}).transpose(0, 1);  // [3, 2]
  Tensor r = p.reshape({6});
  CHECK(r.to_vector() == std::vector<float>{0, 3, 1, 4, 2, 5});
  CHECK_THROWS_WITH(p.view({6}), Catch::Contains("not contiguous"));
  CHECK_THROWS_WITH(p.reshape({4}), Catch::Contains("cannot reshape [3, 2]"));
}

TEST_CASE("broadcasting follows NumPy rules and names the shapes when it cannot", "[tensor]") {
  Tensor a = Tensor::arange(6).reshape({2, 3});
  Tensor b = Tensor::from_vector({10, 20}, {2, 1});
  Tensor c = add(a, b);  // row i gets 10 (i+1)
  CHECK(c.to_vector() == std::vector<float>{10, 11, 12, 23, 24, 25});
  Tensor d = mul(a, Tensor::from_vector({1, 0, -1}, {3}));
  CHECK(d.to_vector() == std::vector<float>{0, 0, -2, 3, 0, -5});
  CHECK_THROWS_WITH(add(a, Tensor::zeros({4})),
                    Catch::Contains("add: shapes [2, 3] and [4] do not broadcast"));
}

TEST_CASE("in-place updates are refused on tensors in the graph", "[tensor]") {
  Tensor x = Tensor::ones({3}).set_requires_grad();
  CHECK_THROWS_WITH(x.add_(Tensor::ones({3})), Catch::Contains("add_: in-place update"));
  {
    NoGradGuard ng;
    x.add_(Tensor::ones({3}), 0.5f);  // what an optimiser step does
  }
  CHECK(x.to_vector() == std::vector<float>{1.5f, 1.5f, 1.5f});
}

TEST_CASE("a repeated step is served from the pool", "[tensor]") {
  auto step = [] {
    Generator gen(1);
    Tensor x = Tensor::randn({4, 8, 16, 16}, gen).set_requires_grad();
    Tensor y = sum(mul(relu(x), x));
    y.backward();
    return x.grad().at({0, 0, 0, 0});
  };
  step();  // the first run fills the pool
  const PoolStats before = pool_stats();
  step();
  const PoolStats after = pool_stats();
  // Every allocation of the second run reuses a block freed by the first: zero system allocations.
  CHECK(after.system_allocs == before.system_allocs);
  CHECK(after.pool_hits > before.pool_hits);
  // 64-byte alignment of every buffer.
  CHECK(reinterpret_cast<uintptr_t>(Tensor::empty({3}).data()) % 64 == 0);
}

TEST_CASE("factories and element access check their arguments", "[tensor]") {
  CHECK_THROWS_WITH(Tensor::from_vector({1, 2, 3}, {2, 2}),
                    Catch::Contains("3 values do not fill shape [2, 2]"));
  Tensor t = Tensor::zeros({2, 2});
  CHECK_THROWS_WITH(t.at({2, 0}), Catch::Contains("index 2 out of range for dim 0"));
  CHECK_THROWS_WITH(t.item(), Catch::Contains("one element"));
  CHECK_THROWS_WITH(t.permute({0, 0}), Catch::Contains("repeated"));
  CHECK_THROWS_WITH(t.narrow(1, 1, 2), Catch::Contains("outside dim 1"));
  CHECK(Tensor::linspace(1.f, 2.f, 5).to_vector() == std::vector<float>{1, 1.25f, 1.5f, 1.75f, 2});
}
