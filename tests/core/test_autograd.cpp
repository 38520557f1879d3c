// The autograd engine: accumulation, no-grad, detach, freed saved tensors, views in the graph.
#include <catch2/catch.hpp>

#include "core/autograd.h"
#include "core/ops.h"
#include "gradcheck.h"

using namespace dd;

TEST_CASE("gradients that meet at one input are summed", "[autograd]") {
  // y = x*x + 3x at x = 2: dy/dx = 2x + 3 = 7, reached through two paths.
  Tensor x = Tensor::full({1}, 2.f).set_requires_grad();
  Tensor y = add(mul(x, x), mul(x, 3.f));
  y.backward(Tensor::ones({1}));
  CHECK(x.grad().item() == Approx(7.f));
}

TEST_CASE("backward twice accumulates, zero_grad clears", "[autograd]") {
  Tensor x = Tensor::full({2}, 1.5f).set_requires_grad();
  sum(mul(x, 2.f)).backward();
  sum(mul(x, 2.f)).backward();
  CHECK(x.grad().to_vector() == std::vector<float>{4.f, 4.f});  // 2 + 2
  x.zero_grad();
  CHECK(!x.grad().defined());
}

TEST_CASE("every leaf gets a gradient of its own, never an alias", "[autograd]") {
  // add hands one gradient tensor to both of its inputs, and the seed is the caller's tensor.
  // Writing into one .grad must leave every other tensor alone.
  Tensor a = Tensor::ones({3}).set_requires_grad();
  Tensor b = Tensor::ones({3}).set_requires_grad();
  Tensor c = Tensor::full({3}, 2.f).set_requires_grad();
  Tensor seed = Tensor::ones({3});
  add(add(a, b), mul(c, 3.f)).backward(seed);
  a.grad().data()[0] = 5.f;
  CHECK(b.grad().to_vector() == std::vector<float>{1.f, 1.f, 1.f});
  CHECK(c.grad().to_vector() == std::vector<float>{3.f, 3.f, 3.f});
  c.grad().data()[0] = 7.f;
  CHECK(seed.to_vector() == std::vector<float>{1.f, 1.f, 1.f});
  // A leaf as the root: its .grad is a copy of the seed, not the seed.
  Tensor d = Tensor::ones({3}).set_requires_grad();
  d.backward(seed);
  d.grad().data()[1] = 9.f;
  CHECK(seed.to_vector() == std::vector<float>{1.f, 1.f, 1.f});
  // A second backward adds into the existing .grad.
  mul(c, 3.f).backward(seed);
  CHECK(c.grad().to_vector() == std::vector<float>{10.f, 6.f, 6.f});
}

TEST_CASE("a leaf keeps a gradient nobody else holds and copies one that is shared", "[autograd]") {
  // Two ops with the same forward (a copy of x) and backward value (2 g): "fresh" returns a tensor
  // only the engine holds, which the leaf may keep as its .grad (no copy of a weight's gradient);
  // "kept" returns one that the test still holds, which the leaf must copy.
  Tensor x = Tensor::full({4}, 1.f).set_requires_grad();
  const float* fresh_data = nullptr;
  Tensor kept;
  auto op = [&x](const char* name, BackwardFn backward) {
    Tensor out = x.detach().clone();
    record(name, out, {x}, std::move(backward));
    return out;
  };
  Tensor y = op("fresh", [&fresh_data](const Tensor& g, const Needs&) {
    Tensor d = mul(g, 2.f);
    fresh_data = d.data();
    return Grads{d};
  });
  sum(y).backward();
  REQUIRE(fresh_data != nullptr);
  CHECK(x.grad().data() == fresh_data);  // kept, not copied
  CHECK(x.grad().to_vector() == std::vector<float>{2.f, 2.f, 2.f, 2.f});

  x.zero_grad();
  Tensor z = op("kept", [&kept](const Tensor& g, const Needs&) {
    kept = mul(g, 2.f);
    return Grads{kept};
  });
  sum(z).backward();
  CHECK(x.grad().data() != kept.data());  // a copy
  kept.data()[0] = 9.f;
  CHECK(x.grad().to_vector() == std::vector<float>{2.f, 2.f, 2.f, 2.f});
  // A kept gradient accumulates like any other.
  sum(op("fresh", [](const Tensor& g, const Needs&) { return Grads{mul(g, 2.f)}; })).backward();
  CHECK(x.grad().to_vector() == std::vector<float>{4.f, 4.f, 4.f, 4.f});
}

TEST_CASE("no-grad scope and detach cut the graph", "[autograd]") {
  Tensor x = Tensor::ones({3}).set_requires_grad();
  {
    NoGradGuard ng;
    Tensor y = mul(x, 2.f);
    CHECK(!y.requires_grad());
    CHECK(y.grad_fn() == nullptr);
  }
  Tensor z = mul(x.detach(), 2.f);
  CHECK(!z.requires_grad());
  // detach shares storage.
  CHECK(x.detach().data() == x.data());
  // A mix: only the attached path gives a gradient. d/dx sum(x * detach(x)) = detach(x) = 1.
  sum(mul(x, x.detach())).backward();
  CHECK(x.grad().to_vector() == std::vector<float>{1.f, 1.f, 1.f});
}

TEST_CASE("saved tensors are freed after backward unless the graph is retained", "[autograd]") {
  const int64_t nodes_before = live_node_count();
  const PoolStats before = pool_stats();
  {
    Tensor x = Tensor::ones({256, 256}).set_requires_grad();  // 256 KiB
    Tensor y = sum(exp(mul(x, 0.5f)));
    CHECK(live_node_count() == nodes_before + 3);
    const int64_t in_use_with_graph = pool_stats().bytes_in_use;
    y.backward();
    // exp saved its input and output (2 x 256 KiB): backward releases them, and what stays is
    // x's new gradient (256 KiB).
    CHECK(pool_stats().bytes_in_use <= in_use_with_graph - 2 * 256 * 1024 + 256 * 1024);
    CHECK_THROWS_WITH(y.backward(), Catch::Contains("already freed"));
  }
  CHECK(live_node_count() == nodes_before);
  CHECK(pool_stats().bytes_in_use == before.bytes_in_use);

  Tensor x = Tensor::full({1}, 3.f).set_requires_grad();
  Tensor y = mul(x, x);
  y.backward(Tensor::ones({1}), /*retain_graph=*/true);
  y.backward(Tensor::ones({1}));
  CHECK(x.grad().item() == Approx(12.f));  // 2 * (2 x) at x = 3
}

TEST_CASE("gradients flow through views", "[autograd]") {
  Generator gen(3);
  Tensor x = Tensor::randn({2, 3, 4}, gen).set_requires_grad();
  test::check_gradients(
      [](const std::vector<Tensor>& in) {
        const Tensor& v = in[0];
        Tensor a = v.permute({2, 0, 1}).narrow(0, 1, 2);  // [2, 2, 3]
        Tensor b = v.select(2, 0).unsqueeze(0).expand({2, 2, 3});
        Tensor c = sum(v.reshape({4, 6}).transpose(0, 1).contiguous(), {0});  // [4]
        return add(mul(a, b), c.reshape({2, 2, 1}));
      },
      {x});
}

TEST_CASE("backward checks the root", "[autograd]") {
  Tensor x = Tensor::ones({2}).set_requires_grad();
  CHECK_THROWS_WITH(mul(x, 2.f).backward(), Catch::Contains("non-scalar root of shape [2]"));
  CHECK_THROWS_WITH(Tensor::ones({2}).backward(), Catch::Contains("does not require grad"));
  CHECK_THROWS_WITH(mul(x, 2.f).backward(Tensor::ones({3})),
                    Catch::Contains("gradient of shape [3] for a root of shape [2]"));
}

TEST_CASE("backward refuses a saved tensor that was written in place after its op", "[autograd]") {
  // y = x * c saves c; with c filled with 5 after the op, the gradient would be 5 instead of 2.
  Tensor x = Tensor::ones({2}).set_requires_grad();
  Tensor c = Tensor::full({2}, 2.f);
  Tensor y = sum(mul(x, c));
  c.fill_(5.f);
  CHECK_THROWS_WITH(y.backward(), Catch::Contains("input 1 of 'mul' was written in place") &&
                                      Catch::Contains("version 0, now 1"));
  // Through a view: exp saves its output; a write into a detached view of it is seen too.
  Tensor e = exp(x);
  {
    NoGradGuard no_grad;
    e.detach().narrow(0, 0, 1).add_(Tensor::ones({1}));
  }
  CHECK_THROWS_WITH(e.backward(Tensor::ones({2})),
                    Catch::Contains("the output of 'exp' was written in place"));
  // Written into a clone instead, the graph stays usable: d(x * 2)/dx = 2.
  Tensor c2 = Tensor::full({2}, 2.f);
  Tensor y2 = sum(mul(x, c2));
  c2.clone().fill_(5.f);
  y2.backward();
  CHECK(x.grad().to_vector() == std::vector<float>{2.f, 2.f});
}
