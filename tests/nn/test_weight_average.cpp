// The exponential weight average: its update rule on numbers checked by hand, the counters it
// copies, its state for checkpoints, and the scope that lends the average to a model.
#include <catch2/catch.hpp>

#include "core/autograd.h"
#include "nn/weight_average.h"

using namespace dd;
using namespace dd::nn;

namespace {
// One parameter w [2] and two buffers: a running statistic and a counter.
struct TwoWeights : Module {
  Tensor w, stat, count;
  TwoWeights() {
    w = register_parameter("w", Tensor::zeros({2}).set_requires_grad());
    stat = register_buffer("bn.running_mean", Tensor::zeros({1}));
    count = register_buffer("bn.num_batches_tracked", Tensor::zeros({}));
  }
  void set(float w0, float w1, float s, float c) {
    NoGradGuard no_grad;
    w.data()[0] = w0;
    w.data()[1] = w1;
    stat.data()[0] = s;
    count.data()[0] = c;
  }
};
}  // namespace

TEST_CASE("the weight average's decay starts at 0.1 and rises to its cap", "[weight_average]") {
  TwoWeights m;
  const WeightAverage average(m, 0.5);
  // d = min(decay, (1 + n) / (10 + n)): 1/10, 2/11, then 0.5 once (1 + n)/(10 + n) passes it,
  // which is at n = 8 (9/18 = 0.5 exactly) and after.
  CHECK(average.decay_at(0) == Approx(0.1));
  CHECK(average.decay_at(1) == Approx(2.0 / 11.0));
  CHECK(average.decay_at(7) == Approx(8.0 / 17.0));
  CHECK(average.decay_at(8) == Approx(0.5));
  CHECK(average.decay_at(1000) == Approx(0.5));
  CHECK_THROWS_WITH(WeightAverage(m, 1.0), Catch::Contains("[0, 1)"));
}

TEST_CASE("the weight average follows a <- d a + (1 - d) w and copies counters",
          "[weight_average]") {
  TwoWeights m;
  m.set(1.f, -2.f, 4.f, 3.f);
  WeightAverage average(m, 0.5);  // starts as a copy: a = (1, -2), stat 4
  m.set(11.f, 8.f, 0.f, 7.f);
  average.update(m);  // d = 0.1: a = 0.1 (1, -2) + 0.9 (11, 8) = (10, 7); stat 0.4; count 7
  const StateDict& a = average.averaged();
  CHECK(a.at("w").at({0}) == Approx(10.f));
  CHECK(a.at("w").at({1}) == Approx(7.f));
  CHECK(a.at("bn.running_mean").at({0}) == Approx(0.4f));
  CHECK(a.at("bn.num_batches_tracked").item() == 7.f);  // copied, not averaged
  average.update(m);  // d = 2/11: a = 2/11 * 10 + 9/11 * 11 = 119/11 = 10.8182
  CHECK(a.at("w").at({0}) == Approx(119.0 / 11.0).epsilon(1e-6));
  CHECK(average.updates() == 2);
  // The model's own values are untouched.
  CHECK(m.w.at({0}) == 11.f);
}

TEST_CASE("the weight average's state round trips and is checked on load", "[weight_average]") {
  TwoWeights m;
  m.set(1.f, 2.f, 3.f, 0.f);
  WeightAverage average(m, 0.9);
  m.set(5.f, 6.f, 7.f, 1.f);
  average.update(m);
  average.update(m);
  const StateDict saved = average.state_dict();
  CHECK(saved.size() == 4);  // three tensors and num_updates
  CHECK(saved.at("num_updates").item() == 2.f);

  TwoWeights other;
  WeightAverage restored(other, 0.9);
  restored.load_state_dict(saved, "ck.safetensors");
  CHECK(restored.updates() == 2);
  CHECK(restored.averaged().at("w").at({1}) == saved.at("w").at({1}));
  // The next update uses the restored count: d = 3/12.
  CHECK(restored.decay_at(restored.updates()) == Approx(0.25));

  StateDict missing = saved;
  missing.erase("bn.running_mean");
  CHECK_THROWS_WITH(restored.load_state_dict(missing, "ck.safetensors"),
                    Catch::Contains("ck.safetensors") && Catch::Contains("bn.running_mean"));
  StateDict no_count = saved;
  no_count.erase("num_updates");
  CHECK_THROWS_WITH(restored.load_state_dict(no_count, "ck.safetensors"),
                    Catch::Contains("num_updates"));
  StateDict wrong = saved;
  wrong["w"] = Tensor::zeros({3});
  CHECK_THROWS_WITH(restored.load_state_dict(wrong, "ck.safetensors"),
                    Catch::Contains("'w' has shape"));
  CHECK(restored.averaged().at("w").at({1}) == saved.at("w").at({1}));  // nothing changed
}

TEST_CASE("AveragedWeightsScope lends the average and gives the weights back", "[weight_average]") {
  TwoWeights m;
  m.set(0.f, 0.f, 0.f, 0.f);
  WeightAverage average(m, 0.5);
  m.set(10.f, 20.f, 1.f, 5.f);
  average.update(m);  // a = (9, 18), stat 0.9, count 5
  {
    const AveragedWeightsScope scope(m, average);
    CHECK(m.w.at({0}) == Approx(9.f));
    CHECK(m.w.at({1}) == Approx(18.f));
    CHECK(m.stat.at({0}) == Approx(0.9f));
  }
  CHECK(m.w.at({0}) == 10.f);
  CHECK(m.w.at({1}) == 20.f);
  CHECK(m.stat.at({0}) == 1.f);
  CHECK(m.w.requires_grad());
}
