// Benchmark of the optimiser step (nn/optim.h): Adam over one parameter of P floats with a fixed
// gradient, as bench/compare_torch.py times torch.optim.Adam on the same.
//
//  adam/step/P42000000: about the demo's three networks (42 M parameters, in 246 tensors there);
//  adam/step/P1000000: a small model (16 MB of state: the four arrays of a million floats).
//  bytes_per_second counts the compulsory traffic: parameter, gradient and both moments read,
//  parameter and both moments written (7 x 4 bytes per parameter).
#include <benchmark/benchmark.h>

#include <random>
#include <string>

#include "bench/bench_util.h"
#include "core/ops.h"
#include "nn/optim.h"

namespace {

void adam_step(benchmark::State& state, int64_t P) {
  std::mt19937_64 rng(1);
  dd::Tensor p = dd::Tensor::from_vector(dd::bench::uniform(size_t(P), rng), {P});
  const dd::Tensor g =
      dd::Tensor::from_vector(dd::bench::uniform(size_t(P), rng, -1e-3f, 1e-3f), {P});
  p.set_requires_grad();
  dd::sum(dd::mul(p, g)).backward();  // p.grad = g
  dd::nn::Adam adam({{"p", p}}, dd::nn::AdamOptions{});
  for (auto _ : state) {
    adam.step();
    benchmark::ClobberMemory();
  }
  state.SetBytesProcessed(int64_t(state.iterations()) * P * 7 * int64_t(sizeof(float)));
}

}  // namespace

int main(int argc, char** argv) {
  for (int64_t P : {int64_t(42000000), int64_t(1000000)}) {
    dd::bench::add("adam/step/P" + std::to_string(P),
                   [P](benchmark::State& st) { adam_step(st, P); });
  }
  return dd::bench::run(argc, argv);
}
