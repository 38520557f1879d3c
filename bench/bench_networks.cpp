// Whole-network benchmarks: the ResNet18 encoder alone and encoder + Monodepth2 depth decoder,
// through the engine's autograd (not raw kernels), in training mode (BatchNorm batch statistics),
// as a training step runs them. Names "<family>/<fwd|fwdbwd>/N<b>_H<h>_W<w>" as
// bench/compare_torch.py expects:
//   encoder/*    : features = ResNet18Encoder(x); fwdbwd backpropagates sum(f_i * g_i) over the
//                  five maps (fixed random g_i) into every parameter.
//   depthnet/*   : disparities = DepthDecoder(ResNet18Encoder(x)) at 128x416 and 64x192 (the
//                  decoder needs multiples of 32; 208 is not); fwdbwd backpropagates
//                  sum(d_s * g_s) over the four scales.
//   encoder_bf16/*, depthnet_bf16/* : the same with ConvPrecision::bf16 set (each convolution
//                  pass in bf16 where conv2d_bf16_pays), against torch.autocast's bfloat16.
// fwd runs under NoGradGuard (no graph is recorded), as torch.no_grad() on the PyTorch side.
#include <benchmark/benchmark.h>

#include <string>
#include <vector>

#include "bench/bench_util.h"
#include "core/autograd.h"
#include "core/kernels/gemm_bf16.h"
#include "core/ops.h"
#include "nn/decoders.h"
#include "nn/resnet.h"

namespace {

using dd::Tensor;

void network(benchmark::State& state, int64_t N, int64_t H, int64_t W, bool with_decoder,
             bool backward, dd::ConvPrecision precision) {
  const dd::ConvPrecisionGuard guard(precision);
  dd::Generator gen(1);
  dd::nn::ResNet18Encoder encoder(1, gen);
  dd::nn::DepthDecoder decoder(gen);
  const Tensor x = Tensor::rand({N, 3, H, W}, gen);
  // Output shapes, then one fixed random seed gradient per output.
  std::vector<Tensor> seeds;
  {
    dd::NoGradGuard no_grad;
    std::vector<Tensor> outs = encoder.forward(x);
    if (with_decoder) outs = decoder.forward(outs);
    for (const Tensor& o : outs) seeds.push_back(Tensor::rand(o.shape(), gen, -1.f, 1.f));
  }
  auto step = [&] {
    if (!backward) {
      dd::NoGradGuard no_grad;
      std::vector<Tensor> outs = encoder.forward(x);
      if (with_decoder) outs = decoder.forward(outs);
      benchmark::DoNotOptimize(outs.back().data());
      return;
    }
    encoder.zero_grad();
    decoder.zero_grad();
    std::vector<Tensor> outs = encoder.forward(x);
    if (with_decoder) outs = decoder.forward(outs);
    Tensor loss = dd::sum(dd::mul(outs[0], seeds[0]));
    for (size_t i = 1; i < outs.size(); ++i) {
      loss = dd::add(loss, dd::sum(dd::mul(outs[i], seeds[i])));
    }
    loss.backward();
    benchmark::DoNotOptimize(encoder.conv1->weight.grad().data());
  };
  // One untimed step first: a step of 0.2-0.8 s runs only once or twice in the minimum time, and
  // the first one pays the storage pool's first allocations (page faults), which a training step
  // after the first never does.
  step();
  for (auto _ : state) step();
}

}  // namespace

int main(int argc, char** argv) {
  for (const std::string family : {"encoder", "depthnet", "encoder_bf16", "depthnet_bf16"}) {
    const dd::ConvPrecision precision = family.find("_bf16") != std::string::npos
                                            ? dd::ConvPrecision::bf16
                                            : dd::ConvPrecision::fp32;
    if (precision == dd::ConvPrecision::bf16 && !dd::bf16::available()) continue;
    for (const char* mode : {"fwd", "fwdbwd"}) {
      const bool dec = family.rfind("depthnet", 0) == 0;
      // The decoder needs H and W divisible by 32 (five x2 upsamplings meet the encoder maps), so
      // the small depthnet case is 64x192 where the encoder alone runs at 64x208.
      const std::pair<int64_t, int64_t> small =
          dec ? std::pair<int64_t, int64_t>{64, 192} : std::pair<int64_t, int64_t>{64, 208};
      for (auto [H, W] : {std::pair<int64_t, int64_t>{128, 416}, small}) {
        for (int64_t N : {1, 4}) {
          const bool bwd = std::string(mode) == "fwdbwd";
          const std::string name = family + "/" + mode + "/N" + std::to_string(N) + "_H" +
                                   std::to_string(H) + "_W" + std::to_string(W);
          dd::bench::add(
              name, [=](benchmark::State& s) { network(s, N, H, W, dec, bwd, precision); }, 0.5);
        }
      }
    }
  }
  return dd::bench::run(argc, argv);
}
