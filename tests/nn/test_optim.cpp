// Adam and StepLR against hand-computed PyTorch semantics.
#include <catch2/catch.hpp>
#include <cmath>

#include "core/autograd.h"
#include "nn/optim.h"

using namespace dd;
using namespace dd::nn;

TEST_CASE("Adam's first steps match the formula of torch.optim.Adam", "[optim]") {
  Tensor p = Tensor::from_vector({1.f, -2.f}, {2}).set_requires_grad();
  Adam adam({{"p", p}}, AdamOptions{0.1f, 0.9f, 0.999f, 1e-8f, 0.f});
  // Step 1 with g = (0.5, -4): m = 0.1 g, v = 0.001 g^2, bias corrections 0.1 and 0.001, so the
  // update is lr * g / (|g| + eps) = 0.1 * sign(g): p = (0.9, -1.9).
  p.impl().grad = Tensor::from_vector({0.5f, -4.f}, {2}).impl_ptr();
  adam.step();
  CHECK(p.at({0}) == Approx(0.9f).epsilon(1e-6));
  CHECK(p.at({1}) == Approx(-1.9f).epsilon(1e-6));
  // Step 2 with g = (1, 0): m = 0.9 * 0.05 + 0.1 = 0.145; v = 0.999 * 0.00025 + 0.001 = 0.00124975;
  // p0 -= 0.1 / 0.19 * 0.145 / (sqrt(0.00124975) / sqrt(0.001999) + 1e-8).
  p.impl().grad = Tensor::from_vector({1.f, 0.f}, {2}).impl_ptr();
  adam.step();
  const double m = 0.145, v = 0.999 * 0.00025 + 0.001;
  const double expected =
      0.9 - 0.1 / 0.19 * m / (std::sqrt(v) / std::sqrt(1 - 0.999 * 0.999) + 1e-8);
  CHECK(p.at({0}) == Approx(expected).epsilon(1e-5));
}

TEST_CASE("Adam state round trips and is checked on load", "[optim]") {
  Tensor p = Tensor::ones({3}).set_requires_grad();
  Adam a({{"p", p}}, AdamOptions{});
  p.impl().grad = Tensor::ones({3}).impl_ptr();
  a.step();
  StateDict s = a.state_dict();
  CHECK(s.at("p.step").item() == 1.f);
  Tensor q = Tensor::ones({3}).set_requires_grad();
  Adam b({{"p", q}}, AdamOptions{});
  b.load_state_dict(s);
  CHECK(b.state_dict().at("p.exp_avg").to_vector() == s.at("p.exp_avg").to_vector());
  s["p.exp_avg"] = Tensor::zeros({4});
  CHECK_THROWS_WITH(b.load_state_dict(s, "ckpt"),
                    Catch::Contains("ckpt: optimizer state 'p.exp_avg' has shape [4]"));
}

TEST_CASE("StepLR divides the rate by 1/gamma every step_size epochs", "[optim]") {
  Tensor p = Tensor::ones({1}).set_requires_grad();
  Adam adam({{"p", p}}, AdamOptions{1e-4f});
  StepLR sched(adam, 15, 0.1f);
  for (int e = 0; e < 14; ++e) sched.step();
  CHECK(adam.lr() == Approx(1e-4f));  // epoch 14: still the base rate
  sched.step();
  CHECK(adam.lr() == Approx(1e-5f));  // epoch 15
  sched.set_epoch(31);
  CHECK(adam.lr() == Approx(1e-6f));  // 31 / 15 = 2 decays
}

TEST_CASE("cosine_annealing_lr falls along half a cosine from the base rate to the floor",
          "[optim]") {
  // lr = 1e-5 + 9e-5 * (1 + cos(pi k / 8)) / 2: k = 0 gives the base, k = 4 the midpoint
  // (cos(pi / 2) = 0), k = 8 the floor, and k = 2 1e-5 + 4.5e-5 * (1 + 1 / sqrt(2)).
  CHECK(cosine_annealing_lr(1e-4, 1e-5, 0, 8) == Approx(1e-4));
  CHECK(cosine_annealing_lr(1e-4, 1e-5, 2, 8) == Approx(1e-5 + 4.5e-5 * (1 + 1 / std::sqrt(2.0))));
  CHECK(cosine_annealing_lr(1e-4, 1e-5, 4, 8) == Approx(5.5e-5));
  CHECK(cosine_annealing_lr(1e-4, 1e-5, 8, 8) == Approx(1e-5));
  CHECK_THROWS_WITH(cosine_annealing_lr(1e-4, 1e-5, 9, 8),
                    Catch::Contains("step 9 is outside the run's 0..8"));
}
