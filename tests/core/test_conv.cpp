// Convolution: the raw kernels against a naive 7-loop convolution (double accumulators) on small
// odd shapes chosen to reach every code path of core/kernels/conv.cpp, then the op's
// finite-difference gradients, its Needs handling and its argument checks.
#include <omp.h>

#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <cstring>
#include <random>
#include <sstream>
#include <vector>

#include "bf16_build.h"
#include "core/kernels/conv.h"
#include "core/kernels/conv_few_outputs.h"
#include "core/kernels/gemm_bf16.h"
#include "core/ops.h"
#include "gradcheck.h"

using namespace dd;

namespace {

std::vector<float> rand_vec(int64_t n, std::mt19937& rng) {
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  std::vector<float> v(n);
  for (auto& e : v) e = u(rng);
  return v;
}

Conv2dShape make_shape(int64_t n, int64_t cin, int64_t h, int64_t w, int64_t cout, int64_t k,
                       int64_t stride, int64_t pad, int64_t dil) {
  Conv2dShape s;
  s.N = n, s.Cin = cin, s.H = h, s.W = w, s.Cout = cout, s.kH = s.kW = k;
  s.stride = stride, s.padding = pad, s.dilation = dil;
  return s;
}

// The definition, one output (or one gradient term) at a time.
struct Naive {
  std::vector<double> y, dx, dw, db;
};

Naive naive_conv(const std::vector<float>& x, const std::vector<float>& w, const float* bias,
                 const std::vector<float>& dy, const Conv2dShape& s) {
  const int64_t Ho = s.Ho(), Wo = s.Wo();
  Naive r;
  r.y.assign(s.N * s.Cout * Ho * Wo, 0.0);
  r.dx.assign(x.size(), 0.0);
  r.dw.assign(w.size(), 0.0);
  r.db.assign(s.Cout, 0.0);
  for (int64_t n = 0; n < s.N; ++n)
    for (int64_t o = 0; o < s.Cout; ++o)
      for (int64_t oh = 0; oh < Ho; ++oh)
        for (int64_t ow = 0; ow < Wo; ++ow) {
          const int64_t yi = ((n * s.Cout + o) * Ho + oh) * Wo + ow;
          double acc = bias ? bias[o] : 0.0;
          const double g = dy[yi];
          r.db[o] += g;
          for (int64_t c = 0; c < s.Cin; ++c)
            for (int64_t kh = 0; kh < s.kH; ++kh)
              for (int64_t kw = 0; kw < s.kW; ++kw) {
                const int64_t ih = oh * s.stride - s.padding + kh * s.dilation;
                const int64_t iw = ow * s.stride - s.padding + kw * s.dilation;
                if (ih < 0 || ih >= s.H || iw < 0 || iw >= s.W) continue;
                const int64_t xi = ((n * s.Cin + c) * s.H + ih) * s.W + iw;
                const int64_t wi = ((o * s.Cin + c) * s.kH + kh) * s.kW + kw;
                acc += static_cast<double>(x[xi]) * w[wi];
                r.dx[xi] += g * w[wi];
                r.dw[wi] += g * x[xi];
              }
          r.y[yi] = acc;
        }
  return r;
}

// Largest |a - b| over the elements, relative to the number of terms each element sums: float32
// accumulation of `terms` products of numbers in [-1, 1] errs by about 1e-7 * terms at worst.
double max_err(const std::vector<float>& a, const std::vector<double>& b) {
  double m = 0.0;
  for (size_t i = 0; i < a.size(); ++i) m = std::max(m, std::fabs(a[i] - b[i]));
  return m;
}

struct Case {
  const char* what;
  Conv2dShape s;
  bool bias;
};

std::string name_of(const Conv2dShape& s) {
  std::ostringstream o;
  o << "x [" << s.N << ", " << s.Cin << ", " << s.H << ", " << s.W << "] w [" << s.Cout << ", "
    << s.Cin << ", " << s.kH << ", " << s.kW << "] stride " << s.stride << " pad " << s.padding
    << " dil " << s.dilation;
  return o.str();
}

// Shapes chosen to reach every code path of conv.cpp; each case names the path it is there for.
std::vector<Case> kernel_cases() {
  return {
      {"1x1, identity im2col and col2im", make_shape(2, 3, 5, 7, 5, 1, 1, 0, 1), true},
      {"1x1 stride 2 (not the identity path)", make_shape(2, 6, 9, 11, 5, 1, 2, 0, 1), false},
      {"3x3/1 pad 1, N=3", make_shape(3, 5, 9, 11, 7, 3, 1, 1, 1), false},
      {"3x3/2 pad 1", make_shape(1, 5, 9, 11, 13, 3, 2, 1, 1), true},
      {"7x7/2 pad 3 (stem), few input channels", make_shape(2, 3, 17, 19, 8, 7, 2, 3, 1), true},
      {"dilation 2 pad 2", make_shape(1, 4, 10, 9, 6, 3, 1, 2, 2), false},
      {"stride 3 (the generic-stride copies)", make_shape(2, 3, 11, 13, 5, 3, 3, 1, 1), true},
      {"many columns: forward split by columns, dx as the flipped convolution",
       make_shape(3, 20, 13, 70, 70, 3, 1, 1, 1), true},
      {"stride 2, odd sizes, columns split", make_shape(1, 40, 33, 67, 33, 3, 2, 1, 1), true},
      {"few columns, many outputs: forward split by output channels, dW along K",
       make_shape(1, 64, 4, 5, 200, 3, 1, 1, 1), true},
      {"Cout not a multiple of 16, dW along Cout", make_shape(2, 64, 8, 26, 130, 3, 1, 1, 1), true},
      {"dilation 2 with columns spanning images", make_shape(2, 33, 20, 90, 17, 3, 1, 2, 2), true},
      {"single channel, single output", make_shape(1, 1, 9, 9, 1, 3, 1, 1, 1), true},
      {"1x1 output pixel", make_shape(1, 2, 1, 1, 5, 1, 1, 0, 1), false},
      {"7x7/2 stem at 64x80: vector im2col/col2im with stride 2",
       make_shape(1, 3, 64, 80, 16, 7, 2, 3, 1), false},
      {"1x1 with many channels, tiles spanning images", make_shape(2, 20, 9, 13, 7, 1, 1, 0, 1),
       true},
      {"3x3/2 with rows >= 16 wide and channels split", make_shape(2, 24, 40, 37, 9, 3, 2, 1, 1),
       true},
      {"stride 1, padding wider than the kernel: dx by col2im although the batch has many columns",
       make_shape(1, 16, 20, 30, 8, 3, 1, 3, 1), false},
      // conv_few_outputs.h: Cout <= 4, stride 1, padding 0 (a disparity head is 16 -> 1).
      {"few outputs: a disparity head, rows of 1.5 vectors",
       make_shape(2, 16, 7, 26, 1, 3, 1, 0, 1), true},
      {"few outputs: 4 channels, rows shorter than a vector", make_shape(3, 5, 6, 9, 4, 3, 1, 0, 1),
       false},
      {"few outputs: 1x1 taps", make_shape(1, 7, 5, 40, 2, 1, 1, 0, 1), true},
      {"few outputs: one output pixel", make_shape(2, 3, 3, 3, 3, 3, 1, 0, 1), true},
      {"five outputs stay on the GEMM path", make_shape(2, 16, 7, 26, 5, 3, 1, 0, 1), true},
      {"an odd number of columns in the last tile (bf16: a half-empty pair), dW along Cout",
       make_shape(1, 8, 5, 109, 20, 3, 1, 1, 1), true},
  };
}

}  // namespace

TEST_CASE("conv2d kernels match a naive convolution", "[conv]") {
  const std::vector<Case> cases = kernel_cases();
  std::mt19937 rng(42);
  for (int threads : {1, 2, 3}) {
    const int saved = omp_get_max_threads();
    omp_set_num_threads(threads);
    for (const Case& c : cases) {
      const Conv2dShape& s = c.s;
      INFO(c.what << ": " << name_of(s) << ", " << threads << " threads");
      const auto x = rand_vec(s.N * s.Cin * s.H * s.W, rng);
      const auto w = rand_vec(s.Cout * s.K(), rng);
      const auto b = rand_vec(s.Cout, rng);
      const auto dy = rand_vec(s.N * s.Cout * s.P(), rng);
      const Naive ref = naive_conv(x, w, c.bias ? b.data() : nullptr, dy, s);
      // Output buffers start as NaN: every element must be overwritten.
      const float nan = std::nanf("");
      std::vector<float> y(dy.size(), nan), dx(x.size(), nan), dw(w.size(), nan), db(b.size(), nan);
      conv2d_forward(x.data(), w.data(), c.bias ? b.data() : nullptr, y.data(), s);
      conv2d_backward_input(dy.data(), w.data(), dx.data(), s);
      conv2d_backward_weight(dy.data(), x.data(), dw.data(), db.data(), s);
      // Terms per element: K for y, Cout*kH*kW for dx, N*P for dw and db; 1e-6 per term is ten
      // times the float32 worst case and far below any indexing mistake (errors of order 1).
      CHECK(max_err(y, ref.y) <= 1e-6 * s.K() + 1e-6);
      CHECK(max_err(dx, ref.dx) <= 1e-6 * s.Cout * s.kH * s.kW + 1e-6);
      CHECK(max_err(dw, ref.dw) <= 1e-6 * s.N * s.P() + 1e-6);
      CHECK(max_err(db, ref.db) <= 1e-6 * s.N * s.P() + 1e-6);
      std::vector<float> db_only(b.size(), nan);
      conv2d_backward_bias(dy.data(), db_only.data(), s);
      CHECK(max_err(db_only, ref.db) <= 1e-6 * s.N * s.P() + 1e-6);
    }
    omp_set_num_threads(saved);
  }
}

// bf16 products: with inputs that bfloat16 represents exactly, every product is exact in float32
// (8 x 8 significant bits fit in 24), so the bf16 kernels must meet the naive convolution as
// closely as the float32 ones do; any pairing or packing mistake is an error of order 1.
// With general inputs each product errs by at most |a||b| (2 * 2^-9 + 2^-18) from rounding both
// operands to nearest, so 2^-8 per term (|a|, |b| <= 1) bounds the error; and some element must
// err by more than float32 would (1e-5), or the bf16 path was not taken.
TEST_CASE("conv2d kernels in bf16 match a naive convolution", "[conv]") {
  if (!dd_test::bf16_kernels_built()) return;
  const std::vector<Case> cases = kernel_cases();
  std::mt19937 rng(7);
  for (bool exact : {true, false}) {
    for (int threads : {1, 2, 3}) {
      const int saved = omp_get_max_threads();
      omp_set_num_threads(threads);
      for (const Case& c : cases) {
        Conv2dShape s = c.s;
        s.precision = ConvPrecision::bf16;
        INFO(c.what << ": " << name_of(s) << ", " << threads << " threads, "
                    << (exact ? "bf16-exact inputs" : "general inputs"));
        auto x = rand_vec(s.N * s.Cin * s.H * s.W, rng);
        auto w = rand_vec(s.Cout * s.K(), rng);
        auto dy = rand_vec(s.N * s.Cout * s.P(), rng);
        const auto b = rand_vec(s.Cout, rng);
        if (exact) {
          for (auto* v : {&x, &w, &dy})
            for (float& e : *v) e = bf16::round(e);
        }
        const Naive ref = naive_conv(x, w, c.bias ? b.data() : nullptr, dy, s);
        const float nan = std::nanf("");
        std::vector<float> y(dy.size(), nan), dx(x.size(), nan), dw(w.size(), nan);
        std::vector<float> db(b.size(), nan);
        conv2d_forward(x.data(), w.data(), c.bias ? b.data() : nullptr, y.data(), s);
        conv2d_backward_input(dy.data(), w.data(), dx.data(), s);
        conv2d_backward_weight(dy.data(), x.data(), dw.data(), db.data(), s);
        const double per_term = exact ? 1e-6 : std::ldexp(1.0, -8) + 1e-6;
        CHECK(max_err(y, ref.y) <= per_term * s.K() + 1e-6);
        CHECK(max_err(dx, ref.dx) <= per_term * s.Cout * s.kH * s.kW + 1e-6);
        CHECK(max_err(dw, ref.dw) <= per_term * s.N * s.P() + 1e-6);
        CHECK(max_err(db, ref.db) <= 1e-6 * s.N * s.P() + 1e-6);  // the bias sum stays float32
        // The few-output direct loops are float32 whatever the precision (conv.h).
        if (!exact && !conv2d_few_outputs_applies(s) && s.K() >= 8) {
          CHECK(max_err(y, ref.y) > 1e-5);
        }
      }
      omp_set_num_threads(saved);
    }
  }
}

// The op's policy: with the setting bf16, a pass runs in bf16 where conv2d_bf16_pays says so and
// bit for bit as float32 elsewhere; a backward keeps the precision of its forward even when the
// setting has changed since.
TEST_CASE("conv2d takes bf16 only where it pays", "[conv]") {
  if (!dd_test::bf16_kernels_built()) return;
  Generator gen(11);
  struct Grads {
    std::vector<float> y, dx, dw;
  };
  auto run = [](const Tensor& x0, const Tensor& w0, const Tensor& g, ConvPrecision precision) {
    Tensor x = x0.detach(), w = w0.detach();
    x.set_requires_grad();
    w.set_requires_grad();
    Tensor y;
    {
      const ConvPrecisionGuard guard(precision);
      y = conv2d(x, w, Tensor(), 1, 1, 1);
    }
    CHECK(conv_precision() == ConvPrecision::fp32);  // the guard restored it
    sum(mul(y, g)).backward();                       // outside the guard
    return Grads{y.to_vector(), x.grad().to_vector(), w.grad().to_vector()};
  };
  auto max_diff = [](const std::vector<float>& a, const std::vector<float>& b) {
    double m = 0, scale = 0;
    for (size_t i = 0; i < a.size(); ++i) {
      m = std::max(m, double(std::fabs(a[i] - b[i])));
      scale = std::max(scale, double(std::fabs(b[i])));
    }
    return m / scale;  // relative to the largest value
  };
  for (int64_t channels : {64, 16}) {
    // 64 -> 64 over 16 x 32 = 512 columns pays in all three passes; 16 -> 16 in none.
    INFO(channels << " channels in and out");
    const Tensor x = Tensor::randn({1, channels, 16, 32}, gen);
    const Tensor w = Tensor::randn({channels, channels, 3, 3}, gen, 0.f, 0.1f);
    const Tensor g = Tensor::randn({1, channels, 16, 32}, gen);
    const Grads fp32 = run(x, w, g, ConvPrecision::fp32);
    const Grads half = run(x, w, g, ConvPrecision::bf16);
    const std::vector<float>* pairs[][2] = {
        {&fp32.y, &half.y}, {&fp32.dx, &half.dx}, {&fp32.dw, &half.dw}};
    for (const auto& p : pairs) {
      if (channels == 64) {
        // bfloat16 keeps 8 significant bits: errors of order 2^-9 of the values, not 2^-24.
        CHECK(max_diff(*p[1], *p[0]) > 1e-5);
        CHECK(max_diff(*p[1], *p[0]) < std::ldexp(1.0, -6));
      } else {
        CHECK(*p[1] == *p[0]);
      }
    }
  }
}

TEST_CASE("conv precision: names parse and bad ones are refused", "[conv]") {
  CHECK(parse_conv_precision("fp32") == ConvPrecision::fp32);
  CHECK(parse_conv_precision("bf16") == ConvPrecision::bf16);
  CHECK_THROWS_WITH(parse_conv_precision("fp16"),
                    Catch::Contains("expected \"fp32\" or \"bf16\", got \"fp16\""));
}

TEST_CASE("bf16 rounding is to nearest with ties to even", "[conv]") {
  // 1 + 2^-8 is halfway between 1 and 1 + 2^-7: the tie goes to the even 1; 1 + 3 * 2^-8 is
  // halfway between 1 + 2^-7 and 1 + 2^-6 and goes to the even 1 + 2^-6.
  CHECK(bf16::round(1.f + std::ldexp(1.f, -8)) == 1.f);
  CHECK(bf16::round(1.f + 3 * std::ldexp(1.f, -8)) == 1.f + std::ldexp(1.f, -6));
  CHECK(bf16::round(1.f + std::ldexp(1.f, -8) + std::ldexp(1.f, -20)) == 1.f + std::ldexp(1.f, -7));
  CHECK(bf16::round(-3.f) == -3.f);
  CHECK(bf16::round(0.1f) == 0.10009765625f);  // 0x3DCD: the nearest bfloat16 of 0.1
  CHECK(std::isnan(bf16::round(std::nanf(""))));
  CHECK(bf16::round(1e-40f) == 0.f);  // denormals flush to zero, as the hardware conversion does
}

// The packers against bf16::round, element by element: the hardware conversion must round as the
// scalar function does (ties to even, the values below included), each pair must hold index 2q
// in its low half and 2q + 1 in its high half, and an odd count must be padded with +0.
TEST_CASE("bf16 pair packing rounds as bf16::round and lays pairs out as gemm_bf16.h says",
          "[conv]") {
  if (!dd_test::bf16_kernels_built()) return;
  std::mt19937 rng(5);
  const int64_t rows = 3, R = 37;  // odd, and more than one 32-wide step of the row packer
  std::vector<float> src = rand_vec(rows * R, rng);
  src[0] = 1.f + std::ldexp(1.f, -8);      // a tie, to the even 1
  src[1] = 1.f + 3 * std::ldexp(1.f, -8);  // a tie, to the even 1 + 2^-6
  src[2] = -0.f;
  auto bits = [](float v) {
    uint32_t b;
    std::memcpy(&b, &v, sizeof b);
    return b >> 16;  // the bfloat16 of a float that bfloat16 represents
  };
  // Along rows: src [rows, R] -> [rows, 19] pairs.
  std::vector<uint32_t> along(rows * 19, 0xDEADBEEF);
  bf16::pack_pairs_along_rows(src.data(), rows, R, R, along.data(), 19);
  for (int64_t i = 0; i < rows; ++i)
    for (int64_t r = 0; r < R + 1; ++r) {
      INFO("row " << i << ", element " << r);
      const uint32_t pair = along[i * 19 + r / 2], half = r % 2 ? pair >> 16 : pair & 0xFFFF;
      CHECK(half == (r < R ? bits(bf16::round(src[i * R + r])) : 0u));
    }
  // Across rows: the same numbers read as src [R, rows] -> [19, rows] pairs.
  std::vector<uint32_t> across(19 * rows, 0xDEADBEEF);
  bf16::pack_pairs_across_rows(src.data(), R, rows, rows, across.data(), rows);
  for (int64_t r = 0; r < R + 1; ++r)
    for (int64_t j = 0; j < rows; ++j) {
      INFO("reduction index " << r << ", column " << j);
      const uint32_t pair = across[r / 2 * rows + j], half = r % 2 ? pair >> 16 : pair & 0xFFFF;
      CHECK(half == (r < R ? bits(bf16::round(src[r * rows + j])) : 0u));
    }
}

TEST_CASE("conv2d kernels: an empty batch gives an empty output and zero weight gradients",
          "[conv]") {
  Conv2dShape s = make_shape(0, 3, 5, 5, 4, 3, 1, 1, 1);
  std::vector<float> x, w(4 * 27, 1.f), dw(w.size(), 7.f), db(4, 7.f);
  conv2d_backward_weight(nullptr, nullptr, dw.data(), db.data(), s);
  CHECK(std::all_of(dw.begin(), dw.end(), [](float v) { return v == 0.f; }));
  CHECK(std::all_of(db.begin(), db.end(), [](float v) { return v == 0.f; }));
}

TEST_CASE("conv2d gradients match finite differences", "[conv]") {
  // conv2d is linear in each input, so central differences are exact up to float rounding
  // (about 1e-5 here); the default tolerances (atol 1e-3, rtol 1e-2) leave a wide margin.
  Generator gen(3);
  struct G {
    Shape x, w;
    int stride, pad, dil;
    bool bias;
  };
  const G cases[] = {
      {{2, 3, 5, 6}, {4, 3, 3, 3}, 1, 1, 1, true},   // 3x3/1
      {{1, 2, 7, 6}, {3, 2, 3, 3}, 2, 1, 1, true},   // 3x3/2
      {{2, 3, 4, 5}, {2, 3, 1, 1}, 1, 0, 1, false},  // 1x1
      {{1, 2, 7, 7}, {2, 2, 3, 3}, 1, 2, 2, true},   // dilation 2
  };
  for (const G& c : cases) {
    INFO("x " << shape_str(c.x) << " w " << shape_str(c.w) << " stride " << c.stride << " pad "
              << c.pad << " dil " << c.dil);
    Tensor x = Tensor::randn(c.x, gen).set_requires_grad();
    Tensor w = Tensor::randn(c.w, gen, 0.f, 0.5f).set_requires_grad();
    Tensor b = c.bias ? Tensor::randn({c.w[0]}, gen).set_requires_grad() : Tensor();
    test::check_gradients(
        [&](const std::vector<Tensor>& in) {
          return conv2d(in[0], in[1], in[2], c.stride, c.pad, c.dil);
        },
        {x, w, b});
  }
}

TEST_CASE("conv2d computes only the gradients that are needed", "[conv]") {
  Generator gen(5);
  Tensor x = Tensor::randn({1, 2, 5, 5}, gen);
  Tensor w = Tensor::randn({3, 2, 3, 3}, gen).set_requires_grad();
  Tensor b = Tensor::randn({3}, gen).set_requires_grad();
  sum(conv2d(x, w, b, 1, 1, 1)).backward();
  CHECK(w.grad().defined());
  CHECK(b.grad().defined());
  // d(sum y)/db[o] = Ho*Wo = 25 per image.
  for (float v : b.grad().to_vector()) CHECK(v == Approx(25.f));

  // Only the bias trains: db comes from dy alone.
  Tensor w2 = Tensor::randn({3, 2, 3, 3}, gen);
  Tensor b2 = Tensor::zeros({3}).set_requires_grad();
  Tensor x2 = Tensor::randn({2, 2, 4, 4}, gen);
  sum(conv2d(x2, w2, b2, 2, 1, 1)).backward();
  for (float v : b2.grad().to_vector()) CHECK(v == Approx(2.f * 2 * 2));  // N * Ho * Wo = 8
}

TEST_CASE("conv2d rejects bad arguments with a message naming them", "[conv]") {
  const Tensor x = Tensor::zeros({1, 3, 8, 8});
  const Tensor w = Tensor::zeros({8, 4, 3, 3});
  CHECK_THROWS_WITH(conv2d(x, w),
                    Catch::Contains("conv2d: input has 3 channels but weight expects 4 (weight "
                                    "[8, 4, 3, 3])"));
  CHECK_THROWS_WITH(conv2d(Tensor::zeros({3, 8, 8}), w),
                    Catch::Contains("conv2d: input must be 4-d [N, Cin, H, W], got [3, 8, 8]"));
  CHECK_THROWS_WITH(conv2d(x, Tensor::zeros({3, 3})),
                    Catch::Contains("conv2d: weight must be 4-d [Cout, Cin, kH, kW], got [3, 3]"));
  const Tensor w3 = Tensor::zeros({8, 3, 3, 3});
  CHECK_THROWS_WITH(conv2d(x, w3, Tensor::zeros({4})),
                    Catch::Contains("conv2d: bias must be [Cout] = [8], got [4]"));
  CHECK_THROWS_WITH(conv2d(x, w3, Tensor(), 0),
                    Catch::Contains("stride and dilation must be >= 1 and padding >= 0, got "
                                    "stride 0, padding 0, dilation 1"));
  CHECK_THROWS_WITH(conv2d(x, w3, Tensor(), 1, -1), Catch::Contains("padding -1"));
  CHECK_THROWS_WITH(conv2d(x, w3, Tensor(), 1, 0, 0), Catch::Contains("dilation 0"));
  // A 3x3 kernel with dilation 4 spans 9x9 > 8x8.
  CHECK_THROWS_WITH(conv2d(x, w3, Tensor(), 1, 0, 4),
                    Catch::Contains("conv2d: output would be empty: input [1, 3, 8, 8] with kernel "
                                    "3x3, padding 0, dilation 4"));
  CHECK_THROWS_WITH(conv2d(x, Tensor::zeros({0, 3, 3, 3})),
                    Catch::Contains("weight must have every dimension >= 1"));
  // The forward value on a valid call: zero weights give the bias everywhere.
  const Tensor y = conv2d(x, w3, Tensor::full({8}, 0.5f), 2, 1, 1);
  CHECK(y.shape() == Shape{1, 8, 4, 4});
  for (float v : y.to_vector()) CHECK(v == 0.5f);
}
