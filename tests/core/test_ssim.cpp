// The fused SSIM loss: the raw kernels against a naive double-precision reference (materialised
// reflection padding, explicit 3x3 means, central differences for the backward), hand-checkable
// values, and the op's finite-difference gradients and argument checks.
#include <catch2/catch.hpp>
#include <cmath>
#include <random>
#include <vector>

#include "core/kernels/ssim.h"
#include "core/ops.h"
#include "gradcheck.h"

using namespace dd;

namespace {

constexpr double kC1 = 0.01 * 0.01, kC2 = 0.03 * 0.03;

// Monodepth2's SSIM written out naively in double: pad, pool, formula, clamp.
std::vector<double> naive_ssim(const std::vector<double>& x, const std::vector<double>& y,
                               int64_t P, int64_t H, int64_t W) {
  auto refl = [](int64_t i, int64_t n) { return i < 0 ? -i : (i >= n ? 2 * (n - 1) - i : i); };
  const int64_t Hp = H + 2, Wp = W + 2;
  std::vector<double> out(P * H * W);
  for (int64_t p = 0; p < P; ++p) {
    std::vector<double> xp(Hp * Wp), yp(Hp * Wp);  // the padded copies
    for (int64_t i = 0; i < Hp; ++i) {
      for (int64_t j = 0; j < Wp; ++j) {
        const int64_t src = p * H * W + refl(i - 1, H) * W + refl(j - 1, W);
        xp[i * Wp + j] = x[src];
        yp[i * Wp + j] = y[src];
      }
    }
    for (int64_t i = 0; i < H; ++i) {
      for (int64_t j = 0; j < W; ++j) {
        double mx = 0, my = 0, xx = 0, yy = 0, xy = 0;
        for (int64_t a = 0; a < 3; ++a) {
          for (int64_t b = 0; b < 3; ++b) {
            const double u = xp[(i + a) * Wp + j + b], v = yp[(i + a) * Wp + j + b];
            mx += u / 9;
            my += v / 9;
            xx += u * u / 9;
            yy += v * v / 9;
            xy += u * v / 9;
          }
        }
        const double sx = xx - mx * mx, sy = yy - my * my, sxy = xy - mx * my;
        const double n = (2 * mx * my + kC1) * (2 * sxy + kC2);
        const double d = (mx * mx + my * my + kC1) * (sx + sy + kC2);
        out[p * H * W + i * W + j] = std::min(std::max((1 - n / d) / 2, 0.0), 1.0);
      }
    }
  }
  return out;
}

std::vector<float> rand_vec(int64_t n, std::mt19937& rng, float lo, float hi) {
  std::uniform_real_distribution<float> u(lo, hi);
  std::vector<float> v(n);
  for (auto& e : v) e = u(rng);
  return v;
}

std::vector<double> to_double(const std::vector<float>& v) {
  return {v.begin(), v.end()};
}

}  // namespace

TEST_CASE("ssim kernel forward matches the naive padded reference", "[ssim]") {
  // Odd shapes, and the smallest legal ones (2 rows / 2 columns: each edge reflects the other).
  const std::vector<std::vector<int64_t>> shapes = {
      {6, 5, 7}, {1, 2, 2}, {2, 3, 2}, {1, 2, 9}, {3, 17, 33}};
  std::mt19937 rng(1);
  for (const auto& s : shapes) {
    const int64_t P = s[0], H = s[1], W = s[2], n = P * H * W;
    const auto x = rand_vec(n, rng, 0.f, 1.f), y = rand_vec(n, rng, 0.f, 1.f);
    std::vector<float> out(n);
    kernels::ssim_loss_forward(x.data(), y.data(), out.data(), P, H, W);
    const auto ref = naive_ssim(to_double(x), to_double(y), P, H, W);
    double worst = 0;
    for (int64_t i = 0; i < n; ++i) worst = std::max(worst, std::fabs(out[i] - ref[i]));
    INFO("P=" << P << " H=" << H << " W=" << W);
    CHECK(worst < 2e-5);  // float rounding of E[x^2] - mu^2 on values in [0, 1]
  }
}

TEST_CASE("ssim kernel backward matches central differences of the naive reference", "[ssim]") {
  // The naive reference in double gives accurate differences (h = 1e-6); the kernel's gradient
  // must agree for every pixel, including the borders, where the reflection folds windows back.
  const std::vector<std::vector<int64_t>> shapes = {{2, 5, 7}, {1, 2, 3}, {1, 3, 2}, {1, 4, 4}};
  std::mt19937 rng(2);
  for (const auto& s : shapes) {
    const int64_t P = s[0], H = s[1], W = s[2], n = P * H * W;
    const auto x = rand_vec(n, rng, 0.f, 1.f), y = rand_vec(n, rng, 0.f, 1.f);
    const auto g = rand_vec(n, rng, -1.f, 1.f);
    std::vector<float> dx(n), dy(n);
    kernels::ssim_loss_backward(x.data(), y.data(), g.data(), dx.data(), dy.data(), P, H, W);
    auto weighted = [&](const std::vector<double>& a, const std::vector<double>& b) {
      const auto o = naive_ssim(a, b, P, H, W);
      double acc = 0;
      for (int64_t i = 0; i < n; ++i) acc += o[i] * g[i];
      return acc;
    };
    const double h = 1e-6;
    double worst = 0, scale = 0;
    for (int which = 0; which < 2; ++which) {
      for (int64_t i = 0; i < n; ++i) {
        auto a = to_double(x), b = to_double(y);
        auto& t = which == 0 ? a : b;
        t[i] += h;
        const double lp = weighted(a, b);
        t[i] -= 2 * h;
        const double lm = weighted(a, b);
        const double num = (lp - lm) / (2 * h);
        const double ana = which == 0 ? dx[i] : dy[i];
        worst = std::max(worst, std::fabs(ana - num));
        scale = std::max(scale, std::fabs(num));
      }
    }
    INFO("P=" << P << " H=" << H << " W=" << W << " worst " << worst << " of max " << scale);
    CHECK(scale > 0.1);  // the gradients are of order 1: the check is not vacuous
    CHECK(worst < 1e-3 * scale);
  }
}

TEST_CASE("ssim kernel backward leaves dy alone when only dx is asked for", "[ssim]") {
  std::mt19937 rng(3);
  const int64_t P = 2, H = 9, W = 11, n = P * H * W;
  const auto x = rand_vec(n, rng, 0.f, 1.f), y = rand_vec(n, rng, 0.f, 1.f);
  const auto g = rand_vec(n, rng, -1.f, 1.f);
  std::vector<float> dx1(n), dy1(n), dx2(n);
  kernels::ssim_loss_backward(x.data(), y.data(), g.data(), dx1.data(), dy1.data(), P, H, W);
  kernels::ssim_loss_backward(x.data(), y.data(), g.data(), dx2.data(), nullptr, P, H, W);
  CHECK(dx1 == dx2);  // same arithmetic, bit for bit
}

TEST_CASE("ssim of an image with itself is 0, of two constants the closed form", "[ssim]") {
  std::mt19937 rng(4);
  const int64_t P = 3, H = 5, W = 7, n = P * H * W;
  const auto x = rand_vec(n, rng, 0.f, 1.f);
  std::vector<float> out(n, -1.f);
  kernels::ssim_loss_forward(x.data(), x.data(), out.data(), P, H, W);
  // x == y: numerator and denominator are the same float expressions, SSIM = 1, loss exactly 0.
  for (float v : out) CHECK(v == 0.f);

  // Constants: every sigma is 0 (up to rounding), so SSIM = (2 * 0.2 * 0.6 + C1) / (0.04 + 0.36 +
  // C1) = 0.2401 / 0.4001 = 0.600100 and the loss is (1 - 0.600100) / 2 = 0.199950.
  const std::vector<float> a(n, 0.2f), b(n, 0.6f);
  kernels::ssim_loss_forward(a.data(), b.data(), out.data(), P, H, W);
  const double expected = (1 - (2 * 0.2 * 0.6 + kC1) / (0.04 + 0.36 + kC1)) / 2;
  CHECK(expected == Approx(0.199950).epsilon(1e-5));
  for (float v : out) CHECK(v == Approx(expected).epsilon(1e-4));
}

TEST_CASE("ssim_loss op: values, gradients to both inputs, errors", "[ssim]") {
  Generator gen(5);
  // Inputs in [0.2, 0.8] with a mild random texture: the loss stays strictly inside (0, 1), away
  // from the clamp, for every pixel.
  Tensor x = Tensor::rand({2, 3, 5, 7}, gen, 0.2f, 0.8f).set_requires_grad();
  Tensor y = Tensor::rand({2, 3, 5, 7}, gen, 0.2f, 0.8f).set_requires_grad();
  Tensor out = ssim_loss(x, y);
  REQUIRE(out.shape() == Shape{2, 3, 5, 7});
  const auto ref = naive_ssim(to_double(x.to_vector()), to_double(y.to_vector()), 6, 5, 7);
  const auto o = out.to_vector();
  for (size_t i = 0; i < o.size(); ++i) {
    CHECK(o[i] == Approx(ref[i]).margin(2e-5));
    CHECK(o[i] > 0.f);
    CHECK(o[i] < 1.f);
  }
  // eps 1e-3: SSIM's curvature at these small variances is large, so keep the step small.
  test::check_gradients([](const std::vector<Tensor>& v) { return ssim_loss(v[0], v[1]); }, {x, y},
                        1e-3, 2e-3, 2e-2);

  // A non-contiguous input (a transposed view) gives the same values as its contiguous copy.
  Tensor xt = Tensor::rand({1, 2, 7, 5}, gen).transpose(2, 3);
  Tensor yt = Tensor::rand({1, 2, 5, 7}, gen);
  CHECK(ssim_loss(xt, yt).to_vector() == ssim_loss(xt.contiguous(), yt).to_vector());

  CHECK_THROWS_WITH(ssim_loss(Tensor::zeros({2, 3, 5, 7}), Tensor::zeros({2, 3, 5, 6})),
                    Catch::Contains("ssim_loss: x and y must have the same shape") &&
                        Catch::Contains("[2, 3, 5, 7]") && Catch::Contains("[2, 3, 5, 6]"));
  CHECK_THROWS_WITH(ssim_loss(Tensor::zeros({3, 5, 7}), Tensor::zeros({3, 5, 7})),
                    Catch::Contains("ssim_loss: x must be 4-d [N, C, H, W], got [3, 5, 7]"));
  CHECK_THROWS_WITH(
      ssim_loss(Tensor::zeros({1, 1, 1, 7}), Tensor::zeros({1, 1, 1, 7})),
      Catch::Contains("ssim_loss: H and W must be >= 2") && Catch::Contains("[1, 1, 1, 7]"));
}
