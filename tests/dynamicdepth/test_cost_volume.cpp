// Tests of the occlusion-aware cost volume (Eq. 3-4): the fused plane-sweep kernel against a naive
// loop and against grid_sample + |diff| + channel mean written with engine ops (values and
// gradients, finite differences), the equations on volumes small enough to check by hand, the
// masks and the confidence against independently computed projections, the authors' FeatureMax
// variant against a naive 3x3x3 max, and a real stereo pair (Middlebury Motorcycle) on which the
// argmin depth of a cost volume built on raw RGB must agree with the ground truth.
#include <omp.h>

#include <Eigen/Dense>
#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "core/autograd.h"
#include "core/gradcheck.h"
#include "core/kernels/plane_sweep.h"
#include "core/ops.h"
#include "core/plane_sweep.h"
#include "dynamicdepth/cost_volume.h"
#include "geometry/camera.h"
#include "geometry/convert.h"
#include "geometry/pose.h"
#include "geometry/project.h"

using dd::Tensor;
namespace geo = dd::geometry;
namespace ddd = dd::dynamicdepth;
namespace kern = dd::kernels;

namespace {

// ---- naive references ----

// Bilinear sample of plane [H, W] at (x, y) in pixels, zeros outside, in double.
double bilinear(const float* plane, int64_t H, int64_t W, double x, double y) {
  const double fx = std::floor(x), fy = std::floor(y);
  double v = 0;
  for (int dy = 0; dy < 2; ++dy) {
    for (int dx = 0; dx < 2; ++dx) {
      const int64_t xi = static_cast<int64_t>(fx) + dx, yi = static_cast<int64_t>(fy) + dy;
      if (xi < 0 || xi >= W || yi < 0 || yi >= H) continue;
      const double wx = dx ? x - fx : 1 - (x - fx), wy = dy ? y - fy : 1 - (y - fy);
      v += wx * wy * plane[yi * W + xi];
    }
  }
  return v;
}

struct Naive {
  std::vector<double> cost, dft, dfs;
};

// The cost volume and its gradients (for the output gradient g) by the definition.
Naive naive_sweep(const std::vector<float>& ft, const std::vector<float>& fs,
                  const std::vector<float>& pos, const std::vector<float>& g, int64_t B, int64_t C,
                  int64_t P, int64_t H, int64_t W) {
  const int64_t HW = H * W;
  Naive r{std::vector<double>(B * P * HW), std::vector<double>(B * C * HW),
          std::vector<double>(B * C * HW)};
  for (int64_t b = 0; b < B; ++b) {
    for (int64_t p = 0; p < P; ++p) {
      for (int64_t i = 0; i < HW; ++i) {
        const int64_t v = (b * P + p) * HW + i;
        const double x = pos[2 * v], y = pos[2 * v + 1];
        double s = 0;
        for (int64_t c = 0; c < C; ++c) {
          const float* plane = fs.data() + (b * C + c) * HW;
          const double d = ft[(b * C + c) * HW + i] - bilinear(plane, H, W, x, y);
          s += std::fabs(d);
          const double sg = (d > 0) - (d < 0), gs = g[v] * sg / C;
          r.dft[(b * C + c) * HW + i] += gs;
          // Scatter -gs into the taps: the derivative of bilinear() w.r.t. each tap's value.
          const double fx = std::floor(x), fy = std::floor(y);
          for (int dy = 0; dy < 2; ++dy) {
            for (int dx = 0; dx < 2; ++dx) {
              const int64_t xi = static_cast<int64_t>(fx) + dx, yi = static_cast<int64_t>(fy) + dy;
              if (xi < 0 || xi >= W || yi < 0 || yi >= H) continue;
              const double wx = dx ? x - fx : 1 - (x - fx), wy = dy ? y - fy : 1 - (y - fy);
              r.dfs[(b * C + c) * HW + yi * W + xi] -= wx * wy * gs;
            }
          }
        }
        r.cost[v] = s / C;
      }
    }
  }
  return r;
}

// The same with engine ops: per plane grid_sample (zeros, align_corners) + |diff| + mean over C.
Tensor reference_cost(const Tensor& ft, const Tensor& fs, const Tensor& pos) {
  const int64_t P = pos.size(1), H = ft.size(2), W = ft.size(3);
  const Tensor scale = Tensor::from_vector({2.f / (W - 1), 2.f / (H - 1)}, {2});
  std::vector<Tensor> planes;
  for (int64_t p = 0; p < P; ++p) {
    const Tensor grid = pos.select(1, p) * scale - 1.f;
    const Tensor warped = dd::grid_sample(fs, grid, dd::Padding::Zeros, true);
    planes.push_back(dd::mean(dd::abs(ft - warped), {1}, true));
  }
  return dd::concat(planes, 1);
}

std::vector<float> uniform(size_t n, dd::Generator& gen, float lo, float hi) {
  std::vector<float> v(n);
  for (float& x : v) x = gen.uniform(lo, hi);
  return v;
}

// Target features of magnitude 2..3 with random signs: with |F_s| <= 1 the differences
// F_t - warped stay >= 1 away from the kink of |.|, so finite differences see no sign change.
std::vector<float> away_from_zero(size_t n, dd::Generator& gen) {
  std::vector<float> v(n);
  for (float& x : v) x = gen.uniform(2.f, 3.f) * (gen.uniform() < 0.5f ? -1.f : 1.f);
  return v;
}

// Positions in pixels over [-1.5, size + 0.5] (some taps outside), kept 0.1 px or more away from
// integers so that finite differences never cross a bilinear kink.
std::vector<float> positions(int64_t n, int64_t H, int64_t W, dd::Generator& gen) {
  std::vector<float> v(2 * n);
  for (int64_t i = 0; i < n; ++i) {
    for (int a = 0; a < 2; ++a) {
      const float size = a ? H : W;
      float x = gen.uniform(-1.5f, size + 0.5f);
      const float f = x - std::floor(x);
      if (f < 0.1f) x += 0.1f;
      if (f > 0.9f) x -= 0.1f;
      v[2 * i + a] = x;
    }
  }
  return v;
}

double max_abs_diff(const std::vector<float>& a, const std::vector<double>& b) {
  double m = 0;
  for (size_t i = 0; i < a.size(); ++i) m = std::max(m, std::fabs(a[i] - b[i]));
  return m;
}

double max_abs_diff(const std::vector<float>& a, const std::vector<float>& b) {
  double m = 0;
  for (size_t i = 0; i < a.size(); ++i) m = std::max(m, double(std::fabs(a[i] - b[i])));
  return m;
}

Tensor mats(const Eigen::Matrix4d& T, int64_t B = 1) {
  return geo::to_tensor(std::vector<Eigen::Matrix4d>(B, T));
}

Eigen::Matrix4d pixel_K(double fx, double fy, double cx, double cy) {
  Eigen::Matrix4d K = Eigen::Matrix4d::Identity();
  K(0, 0) = fx;
  K(1, 1) = fy;
  K(0, 2) = cx;
  K(1, 2) = cy;
  return K;
}

// One pixel's P values of a [1, P, 1, 1] volume.
Tensor column(const std::vector<float>& v) {
  return Tensor::from_vector(v, {1, static_cast<int64_t>(v.size()), 1, 1});
}

struct ScalarOnly {
  explicit ScalarOnly(bool on) { kern::testing::set_plane_sweep_scalar_only(on); }
  ~ScalarOnly() { kern::testing::set_plane_sweep_scalar_only(false); }
};

}  // namespace

// ---------------------------------------------------------------------------------------------
// The fused kernel

TEST_CASE("plane_sweep kernels match the naive loop (AVX-512 and scalar paths, 1-2 threads)",
          "[cost_volume]") {
  // Channel counts: 3 (RGB, padded to one vector), 19 (a whole vector and a partial one), 70 (five
  // vectors, the last partial). W = 23: a full task of 16 pixels and a partial one of 7.
  const bool scalar = GENERATE(false, true);
  const int threads = GENERATE(1, 2);
  const int64_t C = GENERATE(3, 19, 70);
  const int64_t B = 2, P = 5, H = 5, W = 23, HW = H * W;
  dd::Generator gen(static_cast<uint64_t>(C));
  const std::vector<float> ft = uniform(B * C * HW, gen, -1, 1),
                           fs = uniform(B * C * HW, gen, -1, 1);
  std::vector<float> pos = positions(B * P * HW, H, W, gen);
  pos[0] = NAN;   // a NaN position (a point at infinity) samples nothing
  pos[2] = 1e9f;  // so does a huge one
  std::vector<float> g = uniform(B * P * HW, gen, -1, 1);
  g[5] = 0.f;  // a masked voxel (the kernel skips it)
  const Naive ref = naive_sweep(ft, fs, pos, g, B, C, P, H, W);

  ScalarOnly mode(scalar);
  const int saved = omp_get_max_threads();
  omp_set_num_threads(threads);
  std::vector<float> cost(B * P * HW), dft(B * C * HW, 7.f), dfs(B * C * HW, 7.f);
  kern::plane_sweep_forward(ft.data(), fs.data(), pos.data(), cost.data(), B, C, P, H, W);
  kern::plane_sweep_backward(g.data(), ft.data(), fs.data(), pos.data(), dft.data(), dfs.data(), B,
                             C, P, H, W);
  std::vector<float> dft_only(B * C * HW, 7.f);  // without dfs: the dft must be the same
  kern::plane_sweep_backward(g.data(), ft.data(), fs.data(), pos.data(), dft_only.data(), nullptr,
                             B, C, P, H, W);
  omp_set_num_threads(saved);
  INFO("scalar " << scalar << ", threads " << threads << ", C " << C);
  // float accumulation of C terms of size ~1 against double: a few ulps of the sum.
  CHECK(max_abs_diff(cost, ref.cost) < 1e-5);
  CHECK(max_abs_diff(dft, ref.dft) < 1e-5);
  CHECK(max_abs_diff(dfs, ref.dfs) < 1e-5);
  CHECK(max_abs_diff(dft_only, dft) == 0.0);
  // Voxel 0 (NaN) and voxel 1 (x = 1e9) see zeros: their cost is the mean |F_t| of pixel 0 / 1.
  double m0 = 0;
  for (int64_t c = 0; c < C; ++c) m0 += std::fabs(ft[c * HW]);
  CHECK(cost[0] == Approx(m0 / C).epsilon(1e-5));
}

TEST_CASE("plane_sweep_cost equals grid_sample + |diff| + channel mean, values and gradients",
          "[cost_volume]") {
  const int64_t B = 2, C = 5, P = 4, H = 6, W = 9;
  dd::Generator gen(3);
  Tensor ft = Tensor::from_vector(away_from_zero(B * C * H * W, gen), {B, C, H, W});
  Tensor fs = Tensor::from_vector(uniform(B * C * H * W, gen, -1, 1), {B, C, H, W});
  const Tensor pos = Tensor::from_vector(positions(B * P * H * W, H, W, gen), {B, P, H, W, 2});
  const Tensor g = Tensor::rand({B, P, H, W}, gen, -1, 1);
  ft.set_requires_grad();
  fs.set_requires_grad();

  const Tensor ours = dd::plane_sweep_cost(ft, fs, pos);
  ours.backward(g);
  const std::vector<float> dft = ft.grad().to_vector(), dfs = fs.grad().to_vector();
  ft.zero_grad();
  fs.zero_grad();
  const Tensor theirs = reference_cost(ft, fs, pos);
  theirs.backward(g);
  REQUIRE(ours.shape() == dd::Shape{B, P, H, W});
  // The reference goes through normalised grid coordinates and back (a few ulps of 9 px).
  CHECK(max_abs_diff(ours.to_vector(), theirs.to_vector()) < 1e-5);
  CHECK(max_abs_diff(dft, ft.grad().to_vector()) < 1e-6);  // the same signs: exact up to order
  CHECK(max_abs_diff(dfs, fs.grad().to_vector()) < 1e-5);
}

TEST_CASE("plane_sweep_cost gradients match finite differences", "[cost_volume]") {
  const int64_t B = 1, C = 3, P = 3, H = 4, W = 5;
  dd::Generator gen(11);
  Tensor ft = Tensor::from_vector(away_from_zero(B * C * H * W, gen), {B, C, H, W});
  Tensor fs = Tensor::from_vector(uniform(B * C * H * W, gen, -1, 1), {B, C, H, W});
  const Tensor pos = Tensor::from_vector(positions(B * P * H * W, H, W, gen), {B, P, H, W, 2});
  ft.set_requires_grad();
  fs.set_requires_grad();
  // Piecewise linear in both inputs away from the kinks: the central difference is exact up to
  // the float rounding of L (about 1e-5 here), so atol 1e-3 has a wide margin.
  dd::test::check_gradients(
      [&](const std::vector<Tensor>& in) { return dd::plane_sweep_cost(in[0], in[1], pos); },
      {ft, fs}, 1e-2, 1e-3, 1e-2);
}

TEST_CASE("plane_sweep_cost rejects bad shapes and a pos that requires grad", "[cost_volume]") {
  const Tensor f = Tensor::zeros({2, 3, 4, 5}), pos = Tensor::zeros({2, 6, 4, 5, 2});
  CHECK_THROWS_WITH(
      dd::plane_sweep_cost(Tensor::zeros({3, 4, 5}), f, pos),
      Catch::Contains("plane_sweep_cost: f_t must be 4-d [B, C, h, w], got [3, 4, 5]"));
  CHECK_THROWS_WITH(dd::plane_sweep_cost(f, Tensor::zeros({2, 3, 4, 6}), pos),
                    Catch::Contains("f_s must have f_t's shape [2, 3, 4, 5], got [2, 3, 4, 6]"));
  CHECK_THROWS_WITH(
      dd::plane_sweep_cost(f, f, Tensor::zeros({2, 6, 5, 4, 2})),
      Catch::Contains("pos must be [B, P, h, w, 2] with B = 2, h = 4, w = 5, got [2, 6, 5, 4, 2]"));
  Tensor p = Tensor::zeros({2, 6, 4, 5, 2});
  p.set_requires_grad();
  CHECK_THROWS_WITH(dd::plane_sweep_cost(f, f, p), Catch::Contains("pos carries no gradient"));
}

// ---------------------------------------------------------------------------------------------
// The equations by hand

TEST_CASE("Eq. 3: a 1-pixel, 3-bin, 2-channel cost volume computed by hand", "[cost_volume]") {
  // F_t = (1, -2), F_s = (2, 4) on a 1x1 map. Bilinear with zeros outside:
  //   bin 0 at x = 0:     warped = F_s              = (2, 4):   |1-2| + |-2-4| = 7   -> 3.5
  //   bin 1 at x = 0.25:  0.75 F_s (tap x=1 is out) = (1.5, 3): 0.5 + 5       = 5.5 -> 2.75
  //   bin 2 at x = -0.5:  0.5 F_s (tap x=-1 is out) = (1, 2):   0 + 4         = 4   -> 2
  Tensor ft = Tensor::from_vector({1.f, -2.f}, {1, 2, 1, 1});
  const Tensor fs = Tensor::from_vector({2.f, 4.f}, {1, 2, 1, 1});
  const Tensor pos = Tensor::from_vector({0.f, 0.f, 0.25f, 0.f, -0.5f, 0.f}, {1, 3, 1, 1, 2});
  ft.set_requires_grad();
  const Tensor cost = dd::plane_sweep_cost(ft, fs, pos);
  CHECK(cost.to_vector() == std::vector<float>{3.5f, 2.75f, 2.f});
  // d(sum cost)/dF_t = sum_p sign(F_t - warped_p) / C:
  //   channel 0: (-1 - 1 + 0) / 2 = -1 (sign(0) = 0 in bin 2); channel 1: (-1 - 1 - 1) / 2 = -1.5.
  dd::sum(cost).backward();
  CHECK(ft.grad().to_vector() == std::vector<float>{-1.f, -1.5f});
}

TEST_CASE("Eq. 4: an occluded voxel takes the cost of its nearest visible bin", "[cost_volume]") {
  const Tensor raw = column({10, 11, 12, 13, 14, 15, 16, 17, 18});
  const Tensor none = column(std::vector<float>(9, 0.f));
  SECTION("p - 1 first, then p + 1, then radius 2") {
    // Bin 3 occluded: bin 2 (p - 1) is visible -> 12.
    // Bins 5 and 6 occluded: bin 5's p - 1 (4) is visible -> 14; bin 6's p - 1 (5) is occluded,
    // p + 1 (7) visible -> 17.
    const Tensor occ = column({0, 0, 0, 1, 0, 1, 1, 0, 0});
    const ddd::FilledCost f = ddd::fill_cost_volume(raw, none, occ, 3);
    CHECK(f.cost.to_vector() == std::vector<float>{10, 11, 12, 12, 14, 14, 17, 17, 18});
    CHECK(f.confidence.item() == 1.f);
    // Radius 2: bins 3, 4, 5 occluded; bin 4's neighbours at distance 1 are both occluded, at
    // distance 2 bin 2 (p - 2) is visible -> 12.
    const Tensor occ3 = column({0, 0, 0, 1, 1, 1, 0, 0, 0});
    const std::vector<float> c3 = ddd::fill_cost_volume(raw, none, occ3, 2).cost.to_vector();
    CHECK(c3 == std::vector<float>{10, 11, 12, 12, 12, 16, 16, 17, 18});
    // Radius 1: bin 4 finds nothing -> treated as missing -> the maximum over visible bins, 18.
    const std::vector<float> c1 = ddd::fill_cost_volume(raw, none, occ3, 1).cost.to_vector();
    CHECK(c1 == std::vector<float>{10, 11, 12, 12, 18, 16, 16, 17, 18});
  }
  SECTION("all neighbours occluded: missing, then the maximum over visible bins") {
    // Bins 1..7 occluded, radius 3: bin 4 has no visible bin within 3 -> max(raw[0], raw[8]) = 18;
    // bins 1..3 find bin 0 (10), bins 5..7 find bin 8 (18).
    const Tensor occ = column({0, 1, 1, 1, 1, 1, 1, 1, 0});
    const ddd::FilledCost f = ddd::fill_cost_volume(raw, none, occ, 3);
    CHECK(f.cost.to_vector() == std::vector<float>{10, 10, 10, 10, 18, 18, 18, 18, 18});
    CHECK(f.confidence.item() == 1.f);  // every bin is inside the image
  }
  SECTION("a missing neighbour is not visible either") {
    // Bin 3 occluded, bin 2 missing: bin 3 takes bin 4 (14). Bin 2 missing makes the pixel not
    // confident, so the returned cost is 0; the argmin still sees the filled values: bin 2 holds
    // the maximum (18), bin 3 holds 14, so the lowest is bin 0.
    const Tensor occ = column({0, 0, 0, 1, 0, 0, 0, 0, 0});
    const Tensor miss = column({0, 0, 1, 0, 0, 0, 0, 0, 0});
    const ddd::FilledCost f = ddd::fill_cost_volume(raw, miss, occ, 3);
    CHECK(f.confidence.item() == 0.f);
    CHECK(f.cost.to_vector() == std::vector<float>(9, 0.f));
    CHECK(f.argmin.item() == 0.f);
  }
  SECTION("the gradient of a filled voxel flows to the voxel it copied") {
    Tensor r = column({10, 11, 12, 13, 14, 15, 16, 17, 18});
    r.set_requires_grad();
    const Tensor occ = column({0, 0, 0, 1, 0, 1, 1, 0, 0});  // 3 <- 2, 5 <- 4, 6 <- 7
    const Tensor w = column({1, 2, 3, 4, 5, 6, 7, 8, 9});
    ddd::fill_cost_volume(r, none, occ, 3).cost.backward(w);
    CHECK(r.grad().to_vector() == std::vector<float>{1, 2, 3 + 4, 0, 5 + 6, 0, 0, 8 + 7, 9});
  }
}

TEST_CASE("fill_cost_volume gradients match finite differences", "[cost_volume]") {
  // Two pixels of 6 bins each: pixel 0 has occluded bins 1, 2 and 4 (1 <- 0, 2 <- 3, 4 <- 3, the
  // nearer bin first) and is confident; pixel 1 has a missing bin and is not (its cost is 0, so
  // its gradient is too). The fill is a gather, linear in raw, so the central difference is
  // exact up to float rounding; raw values are 0.1 apart and eps 1e-2 changes no choice.
  // [B, P, h, w] = [1, 6, 1, 2]: each pair is bin p of pixel 0, then of pixel 1. Pixel 0 holds
  // 0.5 0.2 0.9 0.3 0.8 0.6 over its bins, pixel 1 0.4 0.7 0.1 1.0 0.35 0.55.
  Tensor raw = Tensor::from_vector(
      {0.5f, 0.4f, 0.2f, 0.7f, 0.9f, 0.1f, 0.3f, 1.0f, 0.8f, 0.35f, 0.6f, 0.55f}, {1, 6, 1, 2});
  const Tensor occ = Tensor::from_vector({0, 0, 1, 0, 1, 0, 0, 0, 1, 0, 0, 0}, {1, 6, 1, 2});
  const Tensor miss = Tensor::from_vector({0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1}, {1, 6, 1, 2});
  raw.set_requires_grad();
  const ddd::FilledCost f = ddd::fill_cost_volume(raw, miss, occ, 3);
  REQUIRE(f.confidence.to_vector() == std::vector<float>{1.f, 0.f});
  // Pixel 0 filled: 0.5 0.5 0.3 0.3 0.3 0.6; pixel 1 all 0 (not confident).
  CHECK(f.cost.to_vector() ==
        std::vector<float>{0.5f, 0, 0.5f, 0, 0.3f, 0, 0.3f, 0, 0.3f, 0, 0.6f, 0});
  dd::test::check_gradients(
      [&](const std::vector<Tensor>& in) {
        return ddd::fill_cost_volume(in[0], miss, occ, 3).cost;
      },
      {raw}, 1e-2, 1e-4, 1e-3);
}

TEST_CASE("cost volume: a missing voxel takes the maximum, so it cannot win the argmin",
          "[cost_volume]") {
  // Bin 1's raw cost is low (0.1) but its sample is outside the image: it takes the maximum over
  // the visible bins 0, 2, 3, 5 (0.9). Bin 4 has the lowest raw cost (0.05) but is occluded: it
  // takes its visible neighbour p - 1 (bin 3, 0.2), never its own. The lowest filled cost is then
  // 0.2, at bins 3 and 4: bin 3 comes first.
  const Tensor raw = column({0.5f, 0.1f, 0.9f, 0.2f, 0.05f, 0.7f});
  const Tensor miss = column({0, 1, 0, 0, 0, 0}), occ = column({0, 0, 0, 0, 1, 0});
  const ddd::FilledCost f = ddd::fill_cost_volume(raw, miss, occ, 3);
  CHECK(f.argmin.item() == 3.f);
  const Tensor hyp = Tensor::from_vector({1, 2, 3, 4, 5, 6}, {6});
  CHECK(ddd::index_to_depth(hyp, f.argmin).item() == 4.f);
  // With nothing missing the pixel is confident and its filled cost is returned as is.
  const ddd::FilledCost g = ddd::fill_cost_volume(raw, column(std::vector<float>(6, 0.f)), occ, 3);
  CHECK(g.confidence.item() == 1.f);
  CHECK(g.cost.to_vector() == std::vector<float>{0.5f, 0.1f, 0.9f, 0.2f, 0.2f, 0.7f});
  CHECK(g.argmin.item() == 1.f);
}

// ---------------------------------------------------------------------------------------------
// The masks and the whole volume

TEST_CASE("sweep_positions equals geometry::project at every hypothesis", "[cost_volume]") {
  const int64_t B = 2, h = 7, w = 11;
  const std::vector<Eigen::Matrix4d> K = {pixel_K(9, 8, 5.2, 3.1), pixel_K(10, 9.5, 4.8, 3.3)};
  std::vector<Eigen::Matrix4d> inv_K, T;
  for (int64_t b = 0; b < B; ++b) {
    inv_K.push_back(geo::inverse_K(K[b]));
    geo::PoseVec v;
    v << 0.02 * (b + 1), -0.03, 0.01, 0.3, -0.1 * b, 0.5;
    T.push_back(geo::pose_vec_to_mat(v));
  }
  const Tensor hyp = Tensor::from_vector({1.f, 2.f, 4.f, 3.f, 8.f, 16.f}, {B, 3});  // per sample
  const Tensor pos =
      ddd::sweep_positions(geo::to_tensor(K), geo::to_tensor(inv_K), geo::to_tensor(T), hyp, h, w);
  REQUIRE(pos.shape() == dd::Shape{B, 3, h, w, 2});
  double worst = 0;
  for (int64_t p = 0; p < 3; ++p) {
    Tensor depth = Tensor::empty({B, 1, h, w});
    for (int64_t b = 0; b < B; ++b) {
      for (int64_t i = 0; i < h * w; ++i) depth.data()[b * h * w + i] = hyp.at({b, p});
    }
    const geo::Projection pr = geo::project(geo::backproject(depth, geo::to_tensor(inv_K)),
                                            geo::to_tensor(K), geo::to_tensor(T), h, w);
    for (int64_t b = 0; b < B; ++b) {
      for (int64_t i = 0; i < h * w; ++i) {
        for (int a = 0; a < 2; ++a) {
          const float ours = pos.data()[(((b * 3 + p) * h * w) + i) * 2 + a];
          const float theirs = pr.pixels.at({b, a, i});
          worst = std::max(worst, double(std::fabs(ours - theirs)));
        }
      }
    }
  }
  CHECK(worst < 1e-4);  // float32 geometry ops against double: well below a pixel
}

TEST_CASE(
    "cost volume: missing outside columns 2..w-2 and rows 2..h-2, confidence = every bin inside",
    "[cost_volume]") {
  // A sideways camera motion: far hypotheses barely move, near ones move by up to 9 px, so pixels
  // near the right edge lose some bins and pixels in the middle keep all.
  const int64_t h = 9, w = 20, P = 8;
  const Eigen::Matrix4d K = pixel_K(12, 12, 9.5, 4);
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T(0, 3) = 0.75;  // the source camera sees points further right
  const Tensor hyp = geo::depth_hypotheses(1.f, 8.f, P);
  dd::Generator gen(5);
  const Tensor ft = Tensor::rand({1, 4, h, w}, gen), fs = Tensor::rand({1, 4, h, w}, gen);
  const ddd::CostVolume cv =
      ddd::build_cost_volume(ft, fs, mats(K), mats(geo::inverse_K(K)), mats(T), hyp);
  const Tensor pos = ddd::sweep_positions(mats(K), mats(geo::inverse_K(K)), mats(T), hyp, h, w);
  int64_t confident = 0, not_confident = 0;
  for (int64_t i = 0; i < h * w; ++i) {
    bool all_inside = true;
    for (int64_t p = 0; p < P; ++p) {
      const float x = pos.data()[(p * h * w + i) * 2], y = pos.data()[(p * h * w + i) * 2 + 1];
      const bool inside = x >= 2 && x <= w - 2 && y >= 2 && y <= h - 2;
      CHECK(cv.missing.data()[p * h * w + i] == (inside ? 0.f : 1.f));
      all_inside = all_inside && inside;
    }
    CHECK(cv.confidence.data()[i] == (all_inside ? 1.f : 0.f));
    (all_inside ? confident : not_confident)++;
    if (!all_inside) {
      for (int64_t p = 0; p < P; ++p) CHECK(cv.cost.data()[p * h * w + i] == 0.f);
    }
  }
  CHECK(confident > 0);  // both kinds occur in this scene
  CHECK(not_confident > 0);
  // The confident pixels hold Eq. 3 as is (nothing occluded, nothing missing).
  const Tensor raw = dd::plane_sweep_cost(ft, fs, pos);
  for (int64_t i = 0; i < h * w; ++i) {
    if (cv.confidence.data()[i] == 0.f) continue;
    for (int64_t p = 0; p < P; ++p) {
      CHECK(cv.cost.data()[p * h * w + i] == raw.data()[p * h * w + i]);
    }
  }
}

TEST_CASE("cost volume: target_border 2 leaves the map's 2-pixel edge without confidence",
          "[cost_volume]") {
  // The source camera 0.05 left of and above the target's (fx = fy = 10): hypotheses 1, 2, 3, 4
  // sample 0.5, 0.25, 0.17, 0.125 px left of and above each pixel, never on a pixel centre. All
  // samples fall inside [2, w-2] x [2, h-2] for columns 3..8 and rows 3..6 (x - 0.5 >= 2 and
  // x - 0.125 <= 8): the margin alone. ManyDepth's current_mask also takes the target's own edge
  // of 2 pixels, column 8 = w - 2 and row 6 = h - 2.
  const int64_t h = 8, w = 10, P = 4;
  const Eigen::Matrix4d K = pixel_K(10, 10, 4.5, 3.5);
  const Tensor hyp = geo::depth_hypotheses(1.f, 4.f, P);
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T(0, 3) = -0.05;
  T(1, 3) = -0.05;
  dd::Generator gen(6);
  const Tensor ft = Tensor::rand({1, 3, h, w}, gen), fs = Tensor::rand({1, 3, h, w}, gen);
  ddd::CostVolumeOptions manydepth;
  manydepth.target_border = 2;
  const ddd::CostVolume plain =
      ddd::build_cost_volume(ft, fs, mats(K), mats(geo::inverse_K(K)), mats(T), hyp);
  const ddd::CostVolume edged = ddd::build_cost_volume(ft, fs, mats(K), mats(geo::inverse_K(K)),
                                                       mats(T), hyp, Tensor(), manydepth);
  for (int64_t y = 0; y < h; ++y) {
    for (int64_t x = 0; x < w; ++x) {
      INFO("pixel " << x << ", " << y);
      CHECK(plain.confidence.data()[y * w + x] == (x >= 3 && x <= 8 && y >= 3 && y <= 6));
      CHECK(edged.confidence.data()[y * w + x] == (x >= 3 && x <= 7 && y >= 3 && y <= 5));
    }
  }
  CHECK(dd::sum(plain.confidence).item() == 24.f);  // 6 x 4
  CHECK(dd::sum(edged.confidence).item() == 15.f);  // 5 x 3
}

TEST_CASE("cost volume: occluded voxels are where the sample lands on O_s", "[cost_volume]") {
  const int64_t h = 10, w = 24, P = 12;
  const Eigen::Matrix4d K = pixel_K(16, 16, 11.5, 4.5);
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T(0, 3) = -0.4;
  const Tensor hyp = geo::depth_hypotheses(2.f, 12.f, P);
  dd::Generator gen(9);
  const Tensor ft = Tensor::rand({1, 8, h, w}, gen), fs = Tensor::rand({1, 8, h, w}, gen);
  Tensor O = Tensor::zeros({1, 1, h, w});
  for (int64_t y = 3; y < 7; ++y) {
    for (int64_t x = 8; x < 13; ++x) O.data()[y * w + x] = 1.f;
  }
  const Tensor Kt = mats(K), iK = mats(geo::inverse_K(K)), Tt = mats(T);
  const ddd::CostVolume cv = ddd::build_cost_volume(ft, fs, Kt, iK, Tt, hyp, O);
  const Tensor pos = ddd::sweep_positions(Kt, iK, Tt, hyp, h, w);
  int64_t occluded = 0;
  for (int64_t v = 0; v < P * h * w; ++v) {
    const double s = bilinear(O.data(), h, w, pos.data()[2 * v], pos.data()[2 * v + 1]);
    if (std::fabs(s - 0.5) < 1e-4) continue;  // on the threshold: rounding decides
    CHECK(cv.occluded.data()[v] == (s > 0.5 ? 1.f : 0.f));
    occluded += s > 0.5;
  }
  CHECK(occluded > 20);
  // The whole volume is Eq. 3, then the filling with these masks.
  const ddd::FilledCost f =
      ddd::fill_cost_volume(dd::plane_sweep_cost(ft, fs, pos), cv.missing, cv.occluded, 3);
  CHECK(max_abs_diff(cv.cost.to_vector(), f.cost.to_vector()) == 0.0);
  CHECK(max_abs_diff(cv.confidence.to_vector(), f.confidence.to_vector()) == 0.0);
}

TEST_CASE("cost volume: the argmin depth finds the plane the target was rendered from",
          "[cost_volume]") {
  // F_t is F_s warped with a constant depth equal to hypothesis 5 (of 16), so bin 5's cost is 0
  // at every pixel whose sample is inside, and every other bin samples a different place of a
  // random texture. The argmin depth must be hypothesis 5 at every confident pixel.
  const int64_t h = 16, w = 40, P = 16, B = 2;
  const Eigen::Matrix4d K = pixel_K(30, 30, 19.5, 7.5);
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T(0, 3) = -0.3;
  T(1, 3) = 0.05;
  const Tensor hyp = geo::depth_hypotheses(2.f, 17.f, P);
  const float d5 = hyp.at({5});
  dd::Generator gen(13);
  const Tensor fs = Tensor::rand({B, 6, h, w}, gen);
  const Tensor Kt = mats(K, B), iK = mats(geo::inverse_K(K), B), Tt = mats(T, B);
  const Tensor ft =
      geo::warp(fs, Tensor::full({B, 1, h, w}, d5), Tt, Kt, iK, dd::Padding::Zeros).image;
  const ddd::CostVolume cv = ddd::build_cost_volume(ft, fs, Kt, iK, Tt, hyp);
  int64_t confident = 0;
  for (int64_t i = 0; i < B * h * w; ++i) {
    if (cv.confidence.data()[i] == 0.f) continue;
    ++confident;
    CHECK(cv.argmin_depth.data()[i] == d5);
  }
  CHECK(confident > B * h * w / 3);
}

TEST_CASE("cost volume: FeatureMax (the authors' variant) equals a naive 3x3x3 max",
          "[cost_volume]") {
  const int64_t B = 1, C = 2, P = 4, h = 5, w = 6;
  dd::Generator gen(17);
  Tensor ft = Tensor::rand({B, C, h, w}, gen, -1, 1);
  const Tensor fs = Tensor::rand({B, C, h, w}, gen, -1, 1);
  const Tensor pos = Tensor::from_vector(positions(B * P * h * w, h, w, gen), {B, P, h, w, 2});
  std::vector<float> occ_v(B * P * h * w);
  for (float& o : occ_v) o = gen.uniform() < 0.3f ? 1.f : 0.f;
  const Tensor occ = Tensor::from_vector(occ_v, {B, P, h, w});
  ft.set_requires_grad();
  const Tensor ours = ddd::feature_max_cost(ft, fs, pos, occ, 1);

  // Naive: warped[p, c, y, x] by bilinear(); occluded ones zeroed; the max over the 3x3x3
  // neighbourhood (inside the volume) where occluded.
  const int64_t HW = h * w;
  std::vector<double> warped(P * C * HW), zeroed(P * C * HW);
  for (int64_t p = 0; p < P; ++p) {
    for (int64_t c = 0; c < C; ++c) {
      for (int64_t i = 0; i < HW; ++i) {
        const float* q = pos.data() + (p * HW + i) * 2;
        warped[(p * C + c) * HW + i] = bilinear(fs.data() + c * HW, h, w, q[0], q[1]);
        zeroed[(p * C + c) * HW + i] = occ_v[p * HW + i] ? 0.0 : warped[(p * C + c) * HW + i];
      }
    }
  }
  double worst = 0;
  for (int64_t p = 0; p < P; ++p) {
    for (int64_t y = 0; y < h; ++y) {
      for (int64_t x = 0; x < w; ++x) {
        double s = 0;
        for (int64_t c = 0; c < C; ++c) {
          double f = warped[(p * C + c) * HW + y * w + x];
          if (occ_v[p * HW + y * w + x]) {
            f = -1e30;
            for (int64_t pp = std::max<int64_t>(p - 1, 0); pp <= std::min(p + 1, P - 1); ++pp)
              for (int64_t yy = std::max<int64_t>(y - 1, 0); yy <= std::min(y + 1, h - 1); ++yy)
                for (int64_t xx = std::max<int64_t>(x - 1, 0); xx <= std::min(x + 1, w - 1); ++xx)
                  f = std::max(f, zeroed[(pp * C + c) * HW + yy * w + xx]);
          }
          s += std::fabs(ft.data()[c * HW + y * w + x] - f);
        }
        worst = std::max(worst, std::fabs(ours.data()[p * HW + y * w + x] - s / C));
      }
    }
  }
  CHECK(worst < 1e-5);
  dd::sum(ours).backward();
  CHECK(ft.grad().defined());
  // Through build_cost_volume: the occluded voxels keep their repaired cost (no Eq. 4 on top).
  Tensor O = Tensor::zeros({1, 1, h, w});
  O.data()[2 * w + 3] = 1.f;
  const Eigen::Matrix4d K = pixel_K(6, 6, 2.5, 2);
  const Tensor hyp = geo::depth_hypotheses(1.f, 3.f, P);
  ddd::CostVolumeOptions opt;
  opt.fill = ddd::OcclusionFill::FeatureMax;
  opt.border = 0.f;
  const ddd::CostVolume cv =
      ddd::build_cost_volume(ft.detach(), fs, mats(K), mats(geo::inverse_K(K)),
                             mats(Eigen::Matrix4d::Identity()), hyp, O, opt);
  CHECK(cv.cost.shape() == dd::Shape{1, P, h, w});
}

TEST_CASE("consistency mask: each depth less than twice the other, times confidence",
          "[cost_volume]") {
  // D_cv / D_pr = 1 (ok), 3 (not), 1/1.9 (ok), 1/2.1 (not); confidence drops the last pixel.
  const Tensor cv = Tensor::from_vector({1, 3, 1, 1, 2}, {1, 1, 1, 5});
  const Tensor pr = Tensor::from_vector({1, 1, 1.9f, 2.1f, 2}, {1, 1, 1, 5});
  const Tensor conf = Tensor::from_vector({1, 1, 1, 1, 0}, {1, 1, 1, 5});
  CHECK(ddd::consistency_mask(cv, pr, conf).to_vector() == std::vector<float>{1, 0, 1, 0, 0});
}

TEST_CASE("build_cost_volume rejects bad shapes", "[cost_volume]") {
  const Tensor f = Tensor::zeros({2, 3, 8, 10}), K = mats(pixel_K(5, 5, 4, 3), 2);
  const Tensor hyp = geo::depth_hypotheses(1.f, 4.f, 4);
  CHECK_THROWS_WITH(
      ddd::build_cost_volume(f, f, mats(pixel_K(5, 5, 4, 3), 1), K, K, hyp),
      Catch::Contains("build_cost_volume: K must be [B, 4, 4] with B = 2, got [1, 4, 4]"));
  CHECK_THROWS_WITH(ddd::build_cost_volume(f, f, K, K, K, Tensor::zeros({3, 4})),
                    Catch::Contains("hypotheses must be [P] or [B, P] with B = 2, got [3, 4]"));
  CHECK_THROWS_WITH(ddd::build_cost_volume(f, f, K, K, K, hyp, Tensor::zeros({2, 1, 4, 5})),
                    Catch::Contains("O_s must be [B, 1, h, w] = [2, 1, 8, 10], got [2, 1, 4, 5]"));
  CHECK_THROWS_WITH(
      ddd::fill_cost_volume(Tensor::zeros({1, 4, 2, 2}), Tensor::zeros({1, 4, 2, 3}), Tensor(), 3),
      Catch::Contains("fill_cost_volume: missing must be [1, 4, 2, 2], got [1, 4, 2, 3]"));
}

// ---------------------------------------------------------------------------------------------
// Real data

namespace {

const std::string kMiddlebury = std::string(DD_TEST_DATA_DIR) + "/middlebury_motorcycle/";
// Calibration at 741 x 500 (tests/data/middlebury_motorcycle/README.md): f, cx, cy in pixels,
// the right camera's principal point is doffs further right, the baseline in metres.
constexpr double kF = 994.978, kCx = 311.193, kCy = 254.877, kDoffs = 31.086, kBase = 0.193001;

// An 8-bit colour PNG -> RGB [1, 3, h, w] in [0, 1], area-averaged to w x h.
Tensor load_rgb(const std::string& path, int w, int h) {
  cv::Mat bgr = cv::imread(path, cv::IMREAD_COLOR);
  REQUIRE(!bgr.empty());
  cv::Mat small;
  cv::resize(bgr, small, cv::Size(w, h), 0, 0, cv::INTER_AREA);
  Tensor t = Tensor::empty({1, 3, h, w});
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const cv::Vec3b px = small.at<cv::Vec3b>(y, x);
      for (int c = 0; c < 3; ++c) t.data()[(c * h + y) * w + x] = px[2 - c] / 255.f;
    }
  }
  return t;
}

}  // namespace

TEST_CASE("cost volume on the Middlebury Motorcycle pair: argmin depth vs ground truth",
          "[cost_volume]") {
  // The left image is the target, the right image the source; raw RGB at a quarter of 741 x 500
  // (185 x 125, the scale of a cost volume) as the features. The camera of each view at that
  // size: an area resize by s maps a pixel centre u to (u + 0.5) s - 0.5.
  const cv::Mat disp16 = cv::imread(kMiddlebury + "motorcycle_disp_x256.png", cv::IMREAD_UNCHANGED);
  REQUIRE(disp16.type() == CV_16UC1);
  const int W0 = disp16.cols, H0 = disp16.rows, w = W0 / 4, h = H0 / 4;
  const double sx = double(w) / W0, sy = double(h) / H0;
  const Tensor left = load_rgb(kMiddlebury + "motorcycle_left.png", w, h);
  const Tensor right = load_rgb(kMiddlebury + "motorcycle_right.png", w, h);
  auto cam = [&](double cx) {
    return pixel_K(kF * sx, kF * sy, (cx + 0.5) * sx - 0.5, (kCy + 0.5) * sy - 0.5);
  };
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T(0, 3) = -kBase;  // the right camera sits at +baseline along x

  // Ground-truth depth per small pixel: the mean over its full-resolution block where the whole
  // block is known and the depth varies by less than 5 % inside it (no depth edge).
  const int bx = W0 / w, by = H0 / h;
  std::vector<float> gt(h * w, 0.f);
  float d_lo = 1e9f, d_hi = 0.f;
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      double sum = 0, lo = 1e9, hi = 0;
      bool known = true;
      for (int yy = y * by; yy < (y + 1) * by; ++yy) {
        for (int xx = x * bx; xx < (x + 1) * bx; ++xx) {
          const double d = disp16.at<uint16_t>(yy, xx) / 256.0;
          known = known && d > 0;
          const double z = kBase * kF / (d + kDoffs);
          sum += z;
          lo = std::min(lo, z);
          hi = std::max(hi, z);
        }
      }
      if (!known || hi > 1.05 * lo) continue;
      gt[y * w + x] = static_cast<float>(sum / (bx * by));
      d_lo = std::min(d_lo, gt[y * w + x]);
      d_hi = std::max(d_hi, gt[y * w + x]);
    }
  }
  // 96 hypotheses spanning the scene's depth range, as the adaptive bins would.
  const int64_t P = 96;
  const Tensor hyp = geo::depth_hypotheses(0.9f * d_lo, 1.1f * d_hi, P);
  const std::vector<float> hv = hyp.to_vector();
  const Tensor K_right = mats(cam(kCx + kDoffs)), inv_K_left = mats(geo::inverse_K(cam(kCx)));

  // Textured pixels: the grey gradient of the left image above 0.05 (central differences).
  std::vector<char> textured(h * w, 0);
  auto grey = [&](int y, int x) {
    float g = 0;
    for (int c = 0; c < 3; ++c) g += left.data()[(c * h + y) * w + x] / 3.f;
    return g;
  };
  for (int y = 1; y < h - 1; ++y) {
    for (int x = 1; x < w - 1; ++x) {
      const float gx = 0.5f * (grey(y, x + 1) - grey(y, x - 1));
      const float gy = 0.5f * (grey(y + 1, x) - grey(y - 1, x));
      textured[y * w + x] = gt[y * w + x] > 0.f && std::sqrt(gx * gx + gy * gy) >= 0.05f;
    }
  }
  // The fraction of textured confident pixels whose argmin depth is within 10 % of the truth, and
  // that of a random guess among the hypotheses (the fraction of them within 10 % of the truth).
  struct Agreement {
    int64_t count = 0;
    double frac = 0, chance = 0;
  };
  auto agreement = [&](const Tensor& f_left, const Tensor& f_right) {
    const ddd::CostVolume cv =
        ddd::build_cost_volume(f_left, f_right, K_right, inv_K_left, mats(T), hyp);
    Agreement a;
    int64_t good = 0;
    for (int i = 0; i < h * w; ++i) {
      if (!textured[i] || cv.confidence.data()[i] == 0.f) continue;
      ++a.count;
      good += std::fabs(cv.argmin_depth.data()[i] - gt[i]) < 0.1f * gt[i];
      int64_t near = 0;
      for (float d : hv) near += std::fabs(d - gt[i]) < 0.1f * gt[i];
      a.chance += double(near) / P;
    }
    a.frac = double(good) / a.count;
    a.chance /= a.count;
    return a;
  };
  // A small fixed feature as well: the 3x3 neighbourhood of each pixel (27 channels, edges
  // replicated), i.e. 3x3 block matching.
  auto patches = [&](const Tensor& img) {
    Tensor f = Tensor::empty({1, 27, h, w});
    for (int c = 0; c < 3; ++c) {
      for (int k = 0; k < 9; ++k) {
        const int dy = k / 3 - 1, dx = k % 3 - 1;
        for (int y = 0; y < h; ++y) {
          for (int x = 0; x < w; ++x) {
            const int yy = std::min(std::max(y + dy, 0), h - 1);
            const int xx = std::min(std::max(x + dx, 0), w - 1);
            f.data()[((c * 9 + k) * h + y) * w + x] = img.data()[(c * h + yy) * w + xx];
          }
        }
      }
    }
    return f;
  };
  const Agreement rgb = agreement(left, right), patch = agreement(patches(left), patches(right));
  INFO("Middlebury " << w << "x" << h << ", depth [" << d_lo << ", " << d_hi << "] m, " << rgb.count
                     << " textured confident pixels: argmin depth within 10 % of the truth on "
                     << 100 * rgb.frac << " % (raw RGB), " << 100 * patch.frac
                     << " % (3x3 patches); random guess " << 100 * rgb.chance << " %");
  // Measured: 6070 pixels; raw RGB 70.7 %, 3x3 patches 91.5 %, random guess 16.9 %.
  CHECK(rgb.count > 1000);
  CHECK(rgb.frac > 0.6);
  CHECK(rgb.frac > 2.5 * rgb.chance);
  CHECK(patch.frac > 0.85);
}
