// Convolution kernels on every ResNet18 convolution shape of the DynamicDepth encoder (the 7x7/2
// stem and the 3x3 layers) at inputs 128x416 and 192x640, batch 1 and 4.
//   conv2d/fwd/<shape>     conv2d_forward
//   conv2d/fwdbwd/<shape>  conv2d_forward + conv2d_backward_input + conv2d_backward_weight
//   conv2d_bf16/...        the same with bf16 products (ConvPrecision::bf16) in every pass
// Shapes: the encoder's at 128x416 and 192x640, the demo's (192x64) deepest and decoder layers,
// and the disparity head.
// The raw kernels are timed (no Tensor, no autograd), so the numbers are the kernel's own.
// GFLOPs is a rate: 2*N*Cout*Ho*Wo*Cin*k*k per forward, three times that for fwdbwd.
// Names follow bench/compare_torch.py ("N1_C64_H32_W104_O64_k3_s1", padding k/2).
#include <benchmark/benchmark.h>

#include <random>
#include <string>
#include <vector>

#include "bench/bench_util.h"
#include "core/kernels/conv.h"
#include "core/kernels/gemm_bf16.h"

namespace {

std::vector<float> random_vector(size_t n, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  std::vector<float> v(n);
  for (float& e : v) e = u(rng);
  return v;
}

void run(benchmark::State& state, const dd::Conv2dShape& s, bool backward) {
  auto x = random_vector(s.N * s.Cin * s.H * s.W, 1);
  auto w = random_vector(s.Cout * s.K(), 2);
  auto dy = random_vector(s.N * s.Cout * s.P(), 3);
  std::vector<float> y(dy.size()), dx(x.size()), dw(w.size());
  for (auto _ : state) {
    dd::conv2d_forward(x.data(), w.data(), nullptr, y.data(), s);
    if (backward) {
      dd::conv2d_backward_input(dy.data(), w.data(), dx.data(), s);
      dd::conv2d_backward_weight(dy.data(), x.data(), dw.data(), nullptr, s);
    }
    benchmark::DoNotOptimize(y.data());
    benchmark::DoNotOptimize(dx.data());
    benchmark::DoNotOptimize(dw.data());
    benchmark::ClobberMemory();
  }
  const double flops = s.flops() * (backward ? 3 : 1) * static_cast<double>(state.iterations());
  state.counters["GFLOPs"] = benchmark::Counter(flops * 1e-9, benchmark::Counter::kIsRate);
}

dd::Conv2dShape shape(int64_t n, int64_t c, int64_t h, int64_t w, int64_t o, int64_t k,
                      int64_t stride) {
  dd::Conv2dShape s;
  s.N = n, s.Cin = c, s.H = h, s.W = w, s.Cout = o, s.kH = s.kW = k;
  s.stride = stride, s.padding = k / 2, s.dilation = 1;
  return s;
}

// conv2d/<fwd|fwdbwd>/<tag> and conv2d_bf16/<fwd|fwdbwd>/<tag> for one shape (the bf16 ones only
// where this build and CPU have the bf16 kernels).
void add_both_precisions(const dd::Conv2dShape& s, const std::string& tag) {
  for (bool backward : {false, true}) {
    const std::string mode = backward ? "fwdbwd/" : "fwd/";
    dd::bench::add("conv2d/" + mode + tag,
                   [s, backward](benchmark::State& st) { run(st, s, backward); });
    if (!dd::bf16::available()) continue;
    dd::Conv2dShape h = s;
    h.precision = dd::ConvPrecision::bf16;
    dd::bench::add("conv2d_bf16/" + mode + tag,
                   [h, backward](benchmark::State& st) { run(st, h, backward); });
  }
}

void register_all() {
  const int64_t sizes[][2] = {{128, 416}, {192, 640}};
  for (const auto& hw : sizes) {
    const int64_t H = hw[0], W = hw[1];
    for (int64_t n : {1, 4}) {
      const dd::Conv2dShape shapes[] = {shape(n, 3, H, W, 64, 7, 2),                // stem
                                        shape(n, 64, H / 4, W / 4, 64, 3, 1),       // layer1
                                        shape(n, 64, H / 4, W / 4, 128, 3, 2),      // layer2, first
                                        shape(n, 128, H / 8, W / 8, 128, 3, 1),     // layer2
                                        shape(n, 128, H / 8, W / 8, 256, 3, 2),     // layer3, first
                                        shape(n, 256, H / 16, W / 16, 256, 3, 1),   // layer3
                                        shape(n, 256, H / 16, W / 16, 512, 3, 2),   // layer4, first
                                        shape(n, 512, H / 32, W / 32, 512, 3, 1)};  // layer4
      for (const auto& s : shapes) {
        const std::string tag = "N" + std::to_string(s.N) + "_C" + std::to_string(s.Cin) + "_H" +
                                std::to_string(s.H) + "_W" + std::to_string(s.W) + "_O" +
                                std::to_string(s.Cout) + "_k" + std::to_string(s.kH) + "_s" +
                                std::to_string(s.stride);
        add_both_precisions(s, tag);
      }
    }
  }
  // The demo's (192x64, batch 4) shapes where the two precisions part ways (conv2d_bf16_pays):
  // the deepest encoder layers (48 and 192 columns) and the decoder's 32- and 16-channel layers
  // (reflection-padded by the decoder itself, so no padding here).
  {
    struct DemoShape {
      int64_t c, h, w, o, pad;
    };
    const DemoShape demo[] = {{512, 2, 6, 512, 1},
                              {256, 4, 12, 256, 1},
                              {96, 34, 98, 32, 0},
                              {32, 34, 98, 16, 0},
                              {16, 66, 194, 16, 0}};
    for (const DemoShape& d : demo) {
      dd::Conv2dShape s = shape(4, d.c, d.h, d.w, d.o, 3, 1);
      s.padding = d.pad;
      const std::string tag = "N4_C" + std::to_string(d.c) + "_H" + std::to_string(d.h) + "_W" +
                              std::to_string(d.w) + "_O" + std::to_string(d.o) + "_k3_s1" +
                              (d.pad == 0 ? "_p0" : "");
      add_both_precisions(s, tag);
    }
  }
  // The disparity head at full resolution: Monodepth2's decoder pads by reflection itself, then a
  // 3x3 convolution without padding takes its 16 channels to 1 (conv_few_outputs.h's path).
  for (int64_t n : {1, 4}) {
    dd::Conv2dShape s = shape(n, 16, 130, 418, 1, 3, 1);
    s.padding = 0;
    const std::string tag = "N" + std::to_string(n) + "_C16_H130_W418_O1_k3_s1_p0";
    for (bool backward : {false, true}) {
      dd::bench::add("conv2d/" + std::string(backward ? "fwdbwd/" : "fwd/") + tag,
                     [s, backward](benchmark::State& st) { run(st, s, backward); });
    }
  }
}

}  // namespace

int main(int argc, char** argv) {
  register_all();
  return dd::bench::run(argc, argv);
}
