// Tests of the resampling family: the raw kernels of core/kernels/sample.h against naive per-pixel
// loops written here (in double, straight from PyTorch's definitions), then the ops of core/ops.h:
// finite-difference gradients and argument errors.
#include <omp.h>

#include <catch2/catch.hpp>
#include <cmath>
#include <vector>

#include "core/kernels/sample.h"
#include "core/ops.h"
#include "gradcheck.h"

namespace {

using dd::Tensor;
using Vec = std::vector<float>;

Vec random_vec(size_t n, std::mt19937_64& rng, float lo, float hi) {
  std::uniform_real_distribution<float> u(lo, hi);
  Vec v(n);
  for (float& f : v) f = u(rng);
  return v;
}

// Largest |a - b|.
double max_abs_diff(const Vec& a, const std::vector<double>& b) {
  REQUIRE(a.size() == b.size());
  double m = 0;
  for (size_t i = 0; i < a.size(); ++i) m = std::max(m, std::fabs(double(a[i]) - b[i]));
  return m;
}

// ---- naive grid_sample: one pixel at a time, exactly as PyTorch's documentation reads ----

struct Axis {
  double pos;   // source position after unnormalising (and clipping)
  double dpos;  // d(pos) / d(grid coordinate)
};
Axis ref_axis(float g, int64_t size, bool border, bool align) {
  Axis a;
  if (align) {
    a.pos = (double(g) + 1) / 2 * double(size - 1);
    a.dpos = double(size - 1) / 2;
  } else {
    a.pos = ((double(g) + 1) * double(size) - 1) / 2;
    a.dpos = double(size) / 2;
  }
  if (border) {  // clip_coordinates_set_grad: the border itself has gradient 0
    if (a.pos <= 0) {
      a.pos = 0;
      a.dpos = 0;
    } else if (a.pos >= double(size - 1)) {
      a.pos = double(size - 1);
      a.dpos = 0;
    }
  }
  return a;
}

struct RefGridSample {
  std::vector<double> y, dx, dgrid;
};

// x [N, C, H, W], grid [N, Ho, Wo, 2], dy [N, C, Ho, Wo] (may be empty: forward only).
RefGridSample ref_grid_sample(const Vec& x, const Vec& grid, const Vec& dy, int64_t N, int64_t C,
                              int64_t H, int64_t W, int64_t Ho, int64_t Wo, bool border,
                              bool align) {
  RefGridSample r;
  r.y.assign(N * C * Ho * Wo, 0.0);
  r.dx.assign(N * C * H * W, 0.0);
  r.dgrid.assign(N * Ho * Wo * 2, 0.0);
  auto at = [&](int64_t n, int64_t c, int64_t h, int64_t w) -> double {
    if (h < 0 || h >= H || w < 0 || w >= W) return 0.0;
    return x[((n * C + c) * H + h) * W + w];
  };
  for (int64_t n = 0; n < N; ++n)
    for (int64_t i = 0; i < Ho; ++i)
      for (int64_t j = 0; j < Wo; ++j) {
        const int64_t p = (n * Ho + i) * Wo + j;
        const Axis ax = ref_axis(grid[2 * p], W, border, align);
        const Axis ay = ref_axis(grid[2 * p + 1], H, border, align);
        const int64_t x0 = int64_t(std::floor(ax.pos)), y0 = int64_t(std::floor(ay.pos));
        const double tx = ax.pos - x0, ty = ay.pos - y0;
        for (int64_t c = 0; c < C; ++c) {
          const double v00 = at(n, c, y0, x0), v01 = at(n, c, y0, x0 + 1);
          const double v10 = at(n, c, y0 + 1, x0), v11 = at(n, c, y0 + 1, x0 + 1);
          const int64_t o = ((n * C + c) * Ho + i) * Wo + j;
          r.y[o] =
              v00 * (1 - tx) * (1 - ty) + v01 * tx * (1 - ty) + v10 * (1 - tx) * ty + v11 * tx * ty;
          if (dy.empty()) continue;
          const double d = dy[o];
          auto scatter = [&](int64_t h, int64_t w, double wt) {
            if (h >= 0 && h < H && w >= 0 && w < W) r.dx[((n * C + c) * H + h) * W + w] += wt * d;
          };
          scatter(y0, x0, (1 - tx) * (1 - ty));
          scatter(y0, x0 + 1, tx * (1 - ty));
          scatter(y0 + 1, x0, (1 - tx) * ty);
          scatter(y0 + 1, x0 + 1, tx * ty);
          r.dgrid[2 * p] += d * ax.dpos * ((v01 - v00) * (1 - ty) + (v11 - v10) * ty);
          r.dgrid[2 * p + 1] += d * ay.dpos * ((v10 - v00) * (1 - tx) + (v11 - v01) * tx);
        }
      }
  return r;
}

// Grid values: mostly uniform in [-1.3, 1.3] (some outside the image), plus exact landmarks:
// the corners -1 and 1 (for align_corners the centres of the border pixels, else their outer
// edges) and 0.
Vec make_grid(int64_t n, std::mt19937_64& rng) {
  Vec g = random_vec(n, rng, -1.3f, 1.3f);
  const float landmarks[] = {-1.f, 1.f, 0.f, -1.f, 1.f};
  for (size_t i = 0; i < g.size(); i += 7) g[i] = landmarks[(i / 7) % 5];
  return g;
}

// Runs the forward and backward kernels on one problem and compares them with the reference.
void check_grid_sample_kernels(int64_t N, int64_t C, int64_t H, int64_t W, int64_t Ho, int64_t Wo,
                               bool border, bool align, const Vec& grid) {
  std::mt19937_64 rng(42);
  const Vec x = random_vec(N * C * H * W, rng, -1.f, 1.f);
  const Vec dy = random_vec(N * C * Ho * Wo, rng, -1.f, 1.f);
  const RefGridSample ref = ref_grid_sample(x, grid, dy, N, C, H, W, Ho, Wo, border, align);

  Vec y(N * C * Ho * Wo, -7.f);
  dd::kernels::grid_sample_forward(x.data(), grid.data(), y.data(), N, C, H, W, Ho, Wo, border,
                                   align);
  // Float kernel vs double reference: a few float roundings of values of order 1.
  CHECK(max_abs_diff(y, ref.y) < 1e-5);

  // dx accumulates: start from 1 and expect 1 + the reference. dgrid is overwritten.
  Vec dx(N * C * H * W, 1.f), dgrid(N * Ho * Wo * 2, -7.f);
  dd::kernels::grid_sample_backward(dy.data(), x.data(), grid.data(), dx.data(), dgrid.data(), N, C,
                                    H, W, Ho, Wo, border, align);
  std::vector<double> ref_dx1(ref.dx);
  for (double& v : ref_dx1) v += 1.0;
  CHECK(max_abs_diff(dx, ref_dx1) < 1e-5);
  // dgrid sums C products scaled by up to W / 2: tolerance grows with them.
  CHECK(max_abs_diff(dgrid, ref.dgrid) < 1e-5 * C * W);

  // Either gradient alone gives the same values.
  Vec dx_only(N * C * H * W, 0.f), dgrid_only(N * Ho * Wo * 2, -7.f);
  dd::kernels::grid_sample_backward(dy.data(), x.data(), grid.data(), dx_only.data(), nullptr, N, C,
                                    H, W, Ho, Wo, border, align);
  dd::kernels::grid_sample_backward(dy.data(), x.data(), grid.data(), nullptr, dgrid_only.data(), N,
                                    C, H, W, Ho, Wo, border, align);
  CHECK(max_abs_diff(dx_only, ref.dx) < 1e-5);
  CHECK(max_abs_diff(dgrid_only, ref.dgrid) < 1e-5 * C * W);
}

// Sets the OpenMP thread count for a scope, so every split of the backward is exercised.
struct Threads {
  int saved;
  explicit Threads(int n) : saved(omp_get_max_threads()) { omp_set_num_threads(n); }
  ~Threads() { omp_set_num_threads(saved); }
};

// Forces grid_sample's portable scalar loops for a scope.
struct ScalarOnly {
  explicit ScalarOnly(bool on) { dd::kernels::testing::set_sample_scalar_only(on); }
  ~ScalarOnly() { dd::kernels::testing::set_sample_scalar_only(false); }
};

}  // namespace

TEST_CASE("grid_sample kernels match the naive loop (both paddings, both align_corners)",
          "[sample]") {
  // N=2 C=3, odd sizes; an output of 9x23 = 207 pixels spans 4 tiles of 64, the last partial.
  const int64_t H = 5, W = 7, Ho = 9, Wo = 23;
  for (int threads : {1, 2, 3}) {
    Threads scope(threads);
    ScalarOnly scalar(threads == 3);  // the scalar loops too (the AVX-512 or AVX2 ones otherwise)
    // Batch 2 (whole images per thread at 1 and 2 threads), batch 1 with 3 channels (private dx
    // buffers), batch 1 with 16 channels (split by channel), batch 3 (private dx, images shared).
    for (auto [N, C] : {std::pair<int64_t, int64_t>{2, 3}, {1, 3}, {1, 16}, {3, 3}}) {
      std::mt19937_64 rng(N * 100 + C);
      const Vec grid = make_grid(N * Ho * Wo * 2, rng);
      for (bool border : {false, true})
        for (bool align : {false, true}) {
          INFO("threads " << threads << " N " << N << " C " << C << " border " << border
                          << " align " << align);
          check_grid_sample_kernels(N, C, H, W, Ho, Wo, border, align, grid);
        }
    }
  }
}

TEST_CASE("grid_sample kernels on exact pixel centres and borders", "[sample]") {
  // W = 9, H = 5 with align_corners: g = -1 + k / 4 (W) and -1 + k / 2 (H) land exactly on pixel
  // centres, so the kernel's float positions are the reference's. W = 4 without align_corners:
  // g = (2k + 1) / 4 - 1 are the centres. The grid walks every centre plus -1 and 1.
  for (bool align : {true, false}) {
    const int64_t H = align ? 5 : 4, W = align ? 9 : 4;
    std::vector<float> gx, gy;
    for (int64_t k = 0; k < W; ++k)
      gx.push_back(align ? -1.f + 2.f * k / (W - 1) : (2.f * k + 1) / W - 1.f);
    for (int64_t k = 0; k < H; ++k)
      gy.push_back(align ? -1.f + 2.f * k / (H - 1) : (2.f * k + 1) / H - 1.f);
    for (float e : {-1.f, 1.f}) {
      gx.push_back(e);
      gy.push_back(e);
    }
    const int64_t Ho = int64_t(gy.size()), Wo = int64_t(gx.size());
    Vec grid;
    for (int64_t i = 0; i < Ho; ++i)
      for (int64_t j = 0; j < Wo; ++j) {
        grid.push_back(gx[j]);
        grid.push_back(gy[i]);
      }
    for (bool border : {false, true})
      for (bool scalar_only : {false, true}) {
        ScalarOnly scalar(scalar_only);
        INFO("align " << align << " border " << border << " scalar " << scalar_only);
        check_grid_sample_kernels(1, 2, H, W, Ho, Wo, border, align, grid);
        // At the centres the sample is the pixel itself (exact: weights 1 and 0).
        std::mt19937_64 rng(1);
        const Vec x = random_vec(H * W, rng, -1.f, 1.f);
        Vec y(Ho * Wo);
        dd::kernels::grid_sample_forward(x.data(), grid.data(), y.data(), 1, 1, H, W, Ho, Wo,
                                         border, align);
        for (int64_t i = 0; i < H; ++i)
          for (int64_t j = 0; j < W; ++j) CHECK(y[i * Wo + j] == x[i * W + j]);
        // g = 1 in both axes, not aligned: half a pixel beyond the corner. Zeros: 1/4 of the corner
        // pixel (one tap of four inside, weights 1/2 x 1/2); border: the corner pixel itself.
        if (!align) {
          const float corner = x[H * W - 1], got = y[Ho * Wo - 1];
          CHECK(got == Approx(border ? corner : 0.25f * corner).margin(1e-6));
        }
      }
  }
}

TEST_CASE("grid_sample kernels on images 1 pixel high or wide", "[sample]") {
  // A 1-pixel axis has no second row (column) to read: the scalar loops handle it.
  for (auto [H, W] : {std::pair<int64_t, int64_t>{1, 6}, {5, 1}, {1, 1}})
    for (bool border : {false, true})
      for (bool align : {false, true}) {
        INFO("H " << H << " W " << W << " border " << border << " align " << align);
        std::mt19937_64 rng(H * 10 + W);
        check_grid_sample_kernels(2, 3, H, W, 3, 5, border, align, make_grid(2 * 3 * 5 * 2, rng));
      }
}

TEST_CASE("grid_sample border: the gradient of a clipped coordinate is 0", "[sample]") {
  // One pixel sampled far outside (x = 3, y = -2) with border padding reads the corner pixel
  // (0, W-1); its grid gradient is exactly 0 in both coordinates, and dx gets dy at the corner.
  const int64_t H = 3, W = 4;
  Vec x(H * W);
  for (int64_t i = 0; i < H * W; ++i) x[i] = float(i * i);
  const Vec grid = {3.f, -2.f}, dy = {2.f};
  Vec y(1), dx(H * W, 0.f), dgrid(2, -1.f);
  dd::kernels::grid_sample_forward(x.data(), grid.data(), y.data(), 1, 1, H, W, 1, 1, true, false);
  dd::kernels::grid_sample_backward(dy.data(), x.data(), grid.data(), dx.data(), dgrid.data(), 1, 1,
                                    H, W, 1, 1, true, false);
  CHECK(y[0] == x[W - 1]);
  CHECK(dgrid[0] == 0.f);
  CHECK(dgrid[1] == 0.f);
  CHECK(dx[W - 1] == 2.f);
}

TEST_CASE("upsample_nearest2d kernels match the naive loop", "[sample]") {
  const int64_t N = 2, C = 3, H = 5, W = 7;
  std::mt19937_64 rng(3);
  const Vec x = random_vec(N * C * H * W, rng, -1.f, 1.f);
  for (int64_t s : {1, 2, 3}) {
    INFO("scale " << s);
    const int64_t Ho = H * s, Wo = W * s;
    const Vec dy = random_vec(N * C * Ho * Wo, rng, -1.f, 1.f);
    std::vector<double> ref_y(N * C * Ho * Wo), ref_dx(N * C * H * W, 0.0);
    for (int64_t p = 0; p < N * C; ++p)
      for (int64_t i = 0; i < Ho; ++i)
        for (int64_t j = 0; j < Wo; ++j) {
          ref_y[(p * Ho + i) * Wo + j] = x[(p * H + i / s) * W + j / s];
          ref_dx[(p * H + i / s) * W + j / s] += dy[(p * Ho + i) * Wo + j];
        }
    Vec y(ref_y.size()), dx(ref_dx.size(), -7.f);
    dd::kernels::upsample_nearest2d_forward(x.data(), y.data(), N, C, H, W, s);
    dd::kernels::upsample_nearest2d_backward(dy.data(), dx.data(), N, C, H, W, s);
    CHECK(max_abs_diff(y, ref_y) == 0.0);    // a copy: exact
    CHECK(max_abs_diff(dx, ref_dx) < 1e-5);  // sums of s*s values of order 1
  }
}

TEST_CASE("upsample_bilinear2d kernels match the naive loop", "[sample]") {
  const int64_t N = 2, C = 3, H = 5, W = 7;
  std::mt19937_64 rng(4);
  const Vec x = random_vec(N * C * H * W, rng, -1.f, 1.f);
  // Up x2 (Monodepth2's disparity), odd up factors, down (rows no output reads), to 1 pixel.
  const std::pair<int64_t, int64_t> sizes[] = {{10, 14}, {11, 16}, {3, 4}, {1, 1}, {5, 7}};
  for (auto [Ho, Wo] : sizes)
    for (bool align : {false, true}) {
      INFO("to " << Ho << "x" << Wo << " align " << align);
      // PyTorch's source index, in double: align: dst * (in - 1) / (out - 1) (0 if out = 1);
      // else max((dst + 0.5) * in / out - 0.5, 0); taps floor and floor + 1 (clamped to in - 1).
      auto src = [&](int64_t dst, int64_t in, int64_t out) {
        if (align) return out > 1 ? double(dst) * (in - 1) / (out - 1) : 0.0;
        return std::max((dst + 0.5) * in / out - 0.5, 0.0);
      };
      const Vec dy = random_vec(N * C * Ho * Wo, rng, -1.f, 1.f);
      std::vector<double> ref_y(N * C * Ho * Wo, 0.0), ref_dx(N * C * H * W, 0.0);
      for (int64_t p = 0; p < N * C; ++p)
        for (int64_t i = 0; i < Ho; ++i)
          for (int64_t j = 0; j < Wo; ++j) {
            const double sy = src(i, H, Ho), sx = src(j, W, Wo);
            const int64_t y0 = int64_t(sy), x0 = int64_t(sx);
            const int64_t y1 = std::min(y0 + 1, H - 1), x1 = std::min(x0 + 1, W - 1);
            const double ty = sy - y0, tx = sx - x0;
            const int64_t o = (p * Ho + i) * Wo + j;
            const int64_t taps[4] = {y0 * W + x0, y0 * W + x1, y1 * W + x0, y1 * W + x1};
            const double wts[4] = {(1 - ty) * (1 - tx), (1 - ty) * tx, ty * (1 - tx), ty * tx};
            for (int k = 0; k < 4; ++k) {
              ref_y[o] += wts[k] * x[p * H * W + taps[k]];
              ref_dx[p * H * W + taps[k]] += wts[k] * dy[o];
            }
          }
      Vec y(ref_y.size()), dx(ref_dx.size(), -7.f);
      dd::kernels::upsample_bilinear2d_forward(x.data(), y.data(), N, C, H, W, Ho, Wo, align);
      dd::kernels::upsample_bilinear2d_backward(dy.data(), dx.data(), N, C, H, W, Ho, Wo, align);
      CHECK(max_abs_diff(y, ref_y) < 1e-5);
      CHECK(max_abs_diff(dx, ref_dx) < 1e-5);
      if (Ho == H && Wo == W)
        CHECK(max_abs_diff(y, std::vector<double>(x.begin(), x.end())) < 1e-6);
    }
}

// ---- the ops ----

TEST_CASE("grid_sample op: finite-difference gradients to input and grid", "[sample]") {
  // Grid points are placed at pixel positions with fractions in [0.25, 0.75] (away from the
  // bilinear kinks at integers by far more than the finite-difference step, which moves a point
  // by eps * W / 2 = 0.035 pixel) and, for border padding, kept inside [0.25, W - 1.25] so the
  // clip is never touched; for zeros some points lie in the outer half-pixel ring, where some
  // taps are outside.
  const int64_t N = 2, C = 3, H = 5, W = 7, Ho = 3, Wo = 4;
  for (bool border : {false, true})
    for (bool align : {false, true}) {
      INFO("border " << border << " align " << align);
      dd::Generator gen(11);
      std::vector<float> g;
      for (int64_t p = 0; p < N * Ho * Wo; ++p) {
        for (int64_t size : {W, H}) {
          const float lo = border ? 0.f : -1.f, hi = border ? float(size - 2) : float(size - 1);
          float pos = std::floor(gen.uniform(lo, hi + 1.f)) + gen.uniform(0.25f, 0.75f);
          pos = std::min(pos, hi + 0.75f);
          if (border) pos = std::min(pos, float(size) - 1.25f);
          // Back to a normalised coordinate (inverse of the unnormalisation).
          g.push_back(align ? pos / float(size - 1) * 2.f - 1.f : (2.f * pos + 1.f) / size - 1.f);
        }
      }
      Tensor x = Tensor::rand({N, C, H, W}, gen, -1.f, 1.f).set_requires_grad();
      Tensor grid = Tensor::from_vector(g, {N, Ho, Wo, 2}).set_requires_grad();
      const dd::Padding pad = border ? dd::Padding::Border : dd::Padding::Zeros;
      // Gradients of order 1 (x) and W / 2 * |x| (grid); atol 1e-3, rtol 1e-2 as gradcheck.h.
      dd::test::check_gradients(
          [&](const std::vector<Tensor>& in) { return dd::grid_sample(in[0], in[1], pad, align); },
          {x, grid}, 1e-2, 1e-3, 1e-2);
    }
}

TEST_CASE("grid_sample op: value and non-contiguous inputs", "[sample]") {
  // An identity grid with align_corners reproduces the input exactly; a permuted (non-contiguous)
  // grid view gives the same result as its contiguous copy.
  const int64_t H = 3, W = 5;
  std::vector<float> g;
  for (int64_t i = 0; i < H; ++i)
    for (int64_t j = 0; j < W; ++j) {
      g.push_back(-1.f + 2.f * j / (W - 1));
      g.push_back(-1.f + 2.f * i / (H - 1));
    }
  dd::Generator gen(5);
  const Tensor x = Tensor::rand({1, 2, H, W}, gen);
  const Tensor grid = Tensor::from_vector(g, {1, H, W, 2});
  const Tensor y = dd::grid_sample(x, grid, dd::Padding::Zeros, true);
  CHECK(y.to_vector() == x.to_vector());
  const Tensor grid_t = grid.permute({0, 2, 1, 3}).contiguous().permute({0, 2, 1, 3});
  REQUIRE_FALSE(grid_t.is_contiguous());
  CHECK(dd::grid_sample(x, grid_t, dd::Padding::Zeros, true).to_vector() == y.to_vector());
}

TEST_CASE("upsample ops: finite-difference gradients", "[sample]") {
  // Both ops are linear in x, so central differences are exact up to float rounding.
  dd::Generator gen(9);
  Tensor x = Tensor::rand({2, 3, 5, 7}, gen, -1.f, 1.f).set_requires_grad();
  dd::test::check_gradients(
      [](const std::vector<Tensor>& in) { return dd::upsample_nearest2d(in[0], 2); }, {x});
  dd::test::check_gradients(
      [](const std::vector<Tensor>& in) { return dd::upsample_nearest2d(in[0], 3); }, {x});
  for (bool align : {false, true}) {
    dd::test::check_gradients(
        [align](const std::vector<Tensor>& in) {
          return dd::upsample_bilinear2d(in[0], 10, 15, align);
        },
        {x});
  }
}

TEST_CASE("resampling ops: bad arguments throw with the expected message", "[sample]") {
  const Tensor x = Tensor::zeros({2, 3, 5, 7});
  CHECK_THROWS_WITH(dd::grid_sample(x, Tensor::zeros({3, 4, 4, 2}), dd::Padding::Zeros, false),
                    Catch::Contains("grid_sample: grid must be [N, Ho, Wo, 2] with N = 2, got "
                                    "[3, 4, 4, 2]"));
  CHECK_THROWS_WITH(dd::grid_sample(x, Tensor::zeros({2, 4, 4, 3}), dd::Padding::Border, false),
                    Catch::Contains("got [2, 4, 4, 3]"));
  CHECK_THROWS_WITH(dd::grid_sample(x, Tensor::zeros({2, 4, 2}), dd::Padding::Zeros, false),
                    Catch::Contains("got [2, 4, 2]"));
  CHECK_THROWS_WITH(dd::grid_sample(Tensor::zeros({3, 5, 7}), Tensor::zeros({3, 4, 4, 2}),
                                    dd::Padding::Zeros, false),
                    Catch::Contains("grid_sample: input must be 4-d [N, C, H, W], got [3, 5, 7]"));
  // A plane past the kernels' 32-bit offsets is refused before anything is allocated: a
  // broadcast view of 32768 x 32769 pixels (2^30 + 32768) holds one float.
  const Tensor huge = Tensor::zeros({1, 1, 1, 1}).expand({1, 1, 32768, 32769});
  CHECK_THROWS_WITH(dd::grid_sample(huge, Tensor::zeros({1, 4, 4, 2}), dd::Padding::Zeros, false),
                    Catch::Contains("grid_sample: planes of at most 2^30 pixels") &&
                        Catch::Contains("got an input of [1, 1, 32768, 32769]"));
  CHECK_THROWS_WITH(dd::grid_sample(x, Tensor::zeros({2, 1, 1, 2}).expand({2, 32768, 32769, 2}),
                                    dd::Padding::Zeros, false),
                    Catch::Contains("a grid of [2, 32768, 32769, 2]"));
  CHECK_THROWS_WITH(
      dd::upsample_nearest2d(Tensor::zeros({5, 7}), 2),
      Catch::Contains("upsample_nearest2d: input must be 4-d [N, C, H, W], got [5, 7]"));
  CHECK_THROWS_WITH(dd::upsample_nearest2d(x, 0),
                    Catch::Contains("upsample_nearest2d: scale must be an integer >= 1, got 0"));
  CHECK_THROWS_WITH(dd::upsample_bilinear2d(Tensor::zeros({1, 5, 7}), 4, 4, false),
                    Catch::Contains("upsample_bilinear2d: input must be 4-d [N, C, H, W], got "
                                    "[1, 5, 7]"));
  CHECK_THROWS_WITH(dd::upsample_bilinear2d(x, 0, 4, false),
                    Catch::Contains("upsample_bilinear2d: output size must be > 0, got 0 x 4"));
}
