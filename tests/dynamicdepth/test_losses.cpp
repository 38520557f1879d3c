// Tests of dynamicdepth/losses.h: one named case per equation on a case small enough to check by
// hand, the warped sources and their occlusion, then finite-difference gradient checks of every
// loss on tiny shapes.
#include <Eigen/Dense>
#include <catch2/catch.hpp>
#include <cmath>
#include <vector>

#include "core/gradcheck.h"
#include "core/ops.h"
#include "dynamicdepth/losses.h"
#include "geometry/camera.h"
#include "geometry/convert.h"

using dd::Tensor;
namespace geo = dd::geometry;
namespace ddd = dd::dynamicdepth;

namespace {

Tensor map_of(const std::vector<float>& v, int64_t H, int64_t W) {
  return Tensor::from_vector(v, {1, 1, H, W});
}

struct Cam {
  Tensor K, inv_K;
  Cam(double f, double cx, double cy, int64_t W, int64_t H) {
    const Eigen::Matrix4d k = geo::Intrinsics::from_pixels(f, cx, f, cy, W, H).K4(W, H);
    K = geo::to_tensor({k});
    inv_K = geo::to_tensor({geo::inverse_K(k)});
  }
};

Tensor translation(double tx) {
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T(0, 3) = tx;
  return geo::to_tensor({T});
}

}  // namespace

TEST_CASE("Eq. 8: photometric error of two constant 3x3 patches", "[losses]") {
  // a = 0.2, b = 0.6 everywhere, 3 channels. Windows are constant: mu_a = 0.2, mu_b = 0.6, all
  // variances and the covariance 0, so SSIM = (2 mu_a mu_b + C1) / (mu_a^2 + mu_b^2 + C1)
  // = 0.2401 / 0.4001 = 0.6000999750; (1 - SSIM) / 2 = 0.1999500125; |a - b| = 0.4.
  // E = 0.85 * 0.1999500125 + 0.15 * 0.4 = 0.2299575106 at every pixel.
  const Tensor a = Tensor::full({1, 3, 3, 3}, 0.2f), b = Tensor::full({1, 3, 3, 3}, 0.6f);
  const Tensor e = ddd::photometric_error(a, b);
  REQUIRE(e.shape() == dd::Shape{1, 1, 3, 3});
  // Margin 1e-5: the kernel's float32 variances E[x^2] - mu^2 leave residuals of a few 1e-9
  // against C2 = 9e-4, which moves (1 - SSIM) / 2 by up to 5e-6 (measured: 0.1999526..0.1999542).
  for (float x : e.to_vector()) CHECK(x == Approx(0.2299575106).margin(1e-5));
  // gamma = 0 leaves the L1 alone.
  for (float x : ddd::photometric_error(a, b, 0.f).to_vector()) CHECK(x == Approx(0.4f));
  CHECK_THROWS_WITH(ddd::photometric_error(a, Tensor::zeros({1, 3, 3, 4})),
                    Catch::Contains("photometric_error: a and b must have one shape"));
}

TEST_CASE("warped sources: identity and a one-pixel shift, image and occlusion alike", "[losses]") {
  const int64_t H = 4, W = 6;
  dd::Generator gen(11);
  const Tensor src = Tensor::rand({1, 3, H, W}, gen);
  Tensor O = Tensor::zeros({1, 1, H, W});
  O.data()[1 * W + 3] = 1.f;  // one occluded pixel of the source at (v 1, u 3)
  const Cam cam(4, 2.5, 1.5, W, H);
  const Tensor depth = Tensor::full({1, 1, H, W}, 4.f);
  // T = identity: the warp returns the source and `occluded` is O.
  const ddd::WarpedSource id = ddd::warp_source(src, O, depth, translation(0), cam.K, cam.inv_K);
  const std::vector<float> s = src.to_vector(), w = id.image.to_vector();
  for (size_t i = 0; i < s.size(); ++i) CHECK(w[i] == Approx(s[i]).margin(1e-5));
  CHECK(id.occluded.to_vector() == O.to_vector());
  // t_x = 1 at D = 4, f = 4: target pixel u samples the source at u + 1, so the target pixel
  // (1, 2) lands on the occluded (1, 3). The last column samples off-image (border padding).
  const ddd::WarpedSource sh = ddd::warp_source(src, O, depth, translation(1), cam.K, cam.inv_K);
  for (int64_t u = 0; u + 1 < W; ++u) {
    CHECK(sh.image.at({0, 1, 2, u}) == Approx(src.at({0, 1, 2, u + 1})).margin(1e-5));
  }
  for (int64_t q = 0; q < H * W; ++q) CHECK(sh.occluded.data()[q] == (q == 1 * W + 2 ? 1.f : 0.f));
  // No O given: nothing is occluded.
  const ddd::WarpedSource none =
      ddd::warp_source(src, Tensor(), depth, translation(1), cam.K, cam.inv_K);
  CHECK(dd::sum(none.occluded).item() == 0.f);
  // A half-resolution disparity is upsampled to full resolution before disp_to_depth: a constant
  // sigmoid 0.5 gives depth 1 / (0.01 + (10 - 0.01) * 0.5) = 0.19980020 everywhere.
  const Tensor full = ddd::full_resolution_depth(Tensor::full({1, 1, 2, 3}, 0.5f), H, W);
  REQUIRE(full.shape() == dd::Shape{1, 1, H, W});
  for (float x : full.to_vector()) CHECK(x == Approx(0.1998002).epsilon(1e-5));
}

TEST_CASE("warped sources: a sample more than half a pixel past the outer centres is off-image",
          "[losses]") {
  const int64_t H = 4, W = 6;
  dd::Generator gen(11);
  const Tensor src = Tensor::rand({1, 3, H, W}, gen);
  const Cam cam(4, 2.5, 1.5, W, H);
  const Tensor depth = Tensor::full({1, 1, H, W}, 4.f);
  // t_x at D = 4, f = 4 moves every sample by t_x pixels. The image's area ends half a pixel past
  // the outer centres (u = 5.5). The identity samples every centre, edges included: none is off.
  // A shift by 1 puts the last column at u = 6, off the image; 0.4 at 5.4, still on it; 0.6 at
  // 5.6, off it.
  const ddd::WarpedSource id =
      ddd::warp_source(src, Tensor(), depth, translation(0), cam.K, cam.inv_K);
  CHECK(dd::sum(ddd::off_image(id.grid)).item() == 0.f);
  for (const double tx : {1.0, 0.4, 0.6}) {
    const ddd::WarpedSource w_tx =
        ddd::warp_source(src, Tensor(), depth, translation(tx), cam.K, cam.inv_K);
    const Tensor off = ddd::off_image(w_tx.grid);
    REQUIRE(off.shape() == dd::Shape{1, 1, H, W});
    for (int64_t q = 0; q < H * W; ++q) {
      const bool last_column = q % W == W - 1;
      CHECK(off.data()[q] == (last_column && tx > 0.5 ? 1.f : 0.f));
    }
  }
}

TEST_CASE("Eq. 9: M_a makes a new image per source, the target is untouched", "[losses]") {
  // Pixel (1, 1) is occluded for t-1, pixel (2, 3) for t+1. Ours: M_a(I_t, O_prev) is black only at
  // (1, 1), M_a(I_t, O_next) only at (2, 3), and I_t keeps its values. The authors' code zeroes the
  // target in place, so the target it compares with t+1 is black at BOTH pixels, and the SSIM
  // windows around (1, 1) change EO_{t+1} there although t+1 sees that pixel.
  const int64_t H = 4, W = 5;
  dd::Generator gen(12);
  const Tensor I_t = Tensor::rand({1, 3, H, W}, gen, 0.2f, 0.9f);
  const std::vector<float> before = I_t.to_vector();
  Tensor occ_prev = Tensor::zeros({1, 1, H, W}), occ_next = Tensor::zeros({1, 1, H, W});
  occ_prev.data()[1 * W + 1] = 1.f;
  occ_next.data()[2 * W + 3] = 1.f;
  const Tensor m_prev = ddd::mask_occluded(I_t, occ_prev);
  const Tensor m_next = ddd::mask_occluded(I_t, occ_next);
  CHECK(I_t.to_vector() == before);
  CHECK(m_prev.data() != I_t.data());
  for (int64_t c = 0; c < 3; ++c) {
    CHECK(m_prev.at({0, c, 1, 1}) == 0.f);
    CHECK(m_prev.at({0, c, 2, 3}) == I_t.at({0, c, 2, 3}));
    CHECK(m_next.at({0, c, 2, 3}) == 0.f);
    CHECK(m_next.at({0, c, 1, 1}) == I_t.at({0, c, 1, 1}));
  }
  // The authors' in-place version, simulated: zero (1, 1), then (2, 3), on one buffer.
  Tensor in_place = I_t.clone();
  for (int64_t c = 0; c < 3; ++c) {
    in_place.data()[c * H * W + 1 * W + 1] = 0.f;
    in_place.data()[c * H * W + 2 * W + 3] = 0.f;
  }
  const Tensor warped_next = Tensor::rand({1, 3, H, W}, gen, 0.2f, 0.9f);
  ddd::WarpedSource next{warped_next, occ_next, Tensor()};
  const Tensor eo_ours = ddd::occlusion_masked_error(I_t, next);
  const Tensor eo_authors = ddd::photometric_error(in_place, warped_next);
  // (1, 1) is visible for t+1, yet the in-place error there differs from ours.
  CHECK(std::fabs(eo_ours.at({0, 0, 1, 1}) - eo_authors.at({0, 0, 1, 1})) > 1e-3);
  CHECK(eo_ours.at({0, 0, 1, 1}) ==
        Approx(ddd::photometric_error(I_t, warped_next).at({0, 0, 1, 1})).margin(1e-6));
}

TEST_CASE("Eq. S1: loss switching on a 4x4 image", "[losses]") {
  // EO_{t-1}(i) = 0.1 + 0.01 i, EO_{t+1}(i) = 0.3 - 0.01 i, i = 4 v + u. Visible in both: the
  // minimum. Pixel 3 is occluded for t-1 only: it takes EO_{t+1}(3) = 0.27 (not min = 0.13).
  // Pixel 14 is occluded for t+1 only: EO_{t-1}(14) = 0.24 (not min = 0.16). Pixel 12 is occluded
  // in both: 0, and it leaves the denominator: 15 pixels.
  std::vector<float> p(16), n(16), op(16, 0.f), on(16, 0.f);
  for (int i = 0; i < 16; ++i) {
    p[i] = 0.1f + 0.01f * i;
    n[i] = 0.3f - 0.01f * i;
  }
  op[3] = op[12] = 1.f;
  on[14] = on[12] = 1.f;
  const ddd::SwitchedLoss l = ddd::occlusion_switched_loss(map_of(p, 4, 4), map_of(op, 4, 4),
                                                           map_of(n, 4, 4), map_of(on, 4, 4));
  double want_sum = 0.27 + 0.24;
  for (int i = 0; i < 16; ++i) {
    if (i != 3 && i != 12 && i != 14) want_sum += std::min(p[i], n[i]);
  }
  CHECK(l.per_pixel.data()[3] == Approx(0.27f));
  CHECK(l.per_pixel.data()[14] == Approx(0.24f));
  CHECK(l.per_pixel.data()[12] == 0.f);
  CHECK(l.per_pixel.data()[0] == Approx(0.1f));    // both visible: min(0.10, 0.30)
  CHECK(l.per_pixel.data()[15] == Approx(0.15f));  // min(0.25, 0.15)
  CHECK(dd::sum(l.counted).item() == 15.f);
  CHECK(l.loss.item() == Approx(want_sum / 15).epsilon(1e-6));
  // An extra mask drops pixel 0 from both sums.
  std::vector<float> m(16, 1.f);
  m[0] = 0.f;
  const ddd::SwitchedLoss lm = ddd::occlusion_switched_loss(
      map_of(p, 4, 4), map_of(op, 4, 4), map_of(n, 4, 4), map_of(on, 4, 4), map_of(m, 4, 4));
  CHECK(lm.loss.item() == Approx((want_sum - 0.1) / 14).epsilon(1e-6));
}

TEST_CASE("automasking: a pixel where the identity error is lower is dropped", "[losses]") {
  // Reprojection errors of two sources per pixel: min = 0.1, 0.4, 0.3. Identity errors: min = 0.3,
  // 0.2, 0.8. Pixel 1 (0.4 > 0.2) is dropped; loss = (0.1 + 0.3) / 2 = 0.2. The 1e-5 noise cannot
  // flip any of these gaps (>= 0.2).
  dd::Generator gen(13);
  const ddd::AutomaskedLoss l = ddd::automasked_reprojection_loss(
      {map_of({0.1f, 0.5f, 0.3f}, 1, 3), map_of({0.2f, 0.4f, 0.6f}, 1, 3)},
      {map_of({0.3f, 0.2f, 0.9f}, 1, 3), map_of({0.5f, 0.6f, 0.8f}, 1, 3)}, gen);
  CHECK(l.kept.to_vector() == std::vector<float>{1.f, 0.f, 1.f});
  CHECK(l.loss.item() == Approx(0.2f).epsilon(1e-5));
  CHECK(l.per_pixel.to_vector()[1] == Approx(0.4f));
  // Without identity errors every pixel is kept: (0.1 + 0.4 + 0.3) / 3.
  const ddd::AutomaskedLoss all = ddd::automasked_reprojection_loss(
      {map_of({0.1f, 0.5f, 0.3f}, 1, 3), map_of({0.2f, 0.4f, 0.6f}, 1, 3)}, {}, gen);
  CHECK(all.loss.item() == Approx(0.8f / 3).epsilon(1e-5));
}

TEST_CASE("off-image masking: the minimum takes the source on the image and Eq. S1 the visible one",
          "[losses]") {
  // Three pixels, two sources. Source a's errors 0.1, 0.1, 0.1 with pixels 1 and 2 off its image;
  // source b's 0.2, 0.2, 0.05 with pixel 2 off its image. Automasked minimum (identity errors 0.5
  // everywhere): pixel 0 takes a (0.1), pixel 1 the on-image b (0.2, not a's 0.1), pixel 2 is off
  // both, its minimum is 0.05 + 1e3 > 0.5 and the automask drops it: loss (0.1 + 0.2) / 2 = 0.15.
  // A 1x3 image's area ends at grid x = +-1.5 (half a pixel past the centres at -1, 0, 1): a
  // pixel sampled at x = 0 is on it, at x = 2 off it (y = 0, on it).
  const auto source = [](const std::vector<float>& off) {
    std::vector<float> g;
    for (float o : off) g.insert(g.end(), {o > 0.f ? 2.f : 0.f, 0.f});
    return ddd::WarpedSource{Tensor(), Tensor::zeros({1, 1, 1, 3}),
                             Tensor::from_vector(g, {1, 1, 3, 2})};
  };
  const ddd::WarpedSource a = source({0.f, 1.f, 1.f}), b = source({0.f, 0.f, 1.f});
  const Tensor e_a = map_of({0.1f, 0.1f, 0.1f}, 1, 3), e_b = map_of({0.2f, 0.2f, 0.05f}, 1, 3);
  dd::Generator gen(17);
  const Tensor identity = Tensor::full({1, 1, 1, 3}, 0.5f);
  const ddd::AutomaskedLoss l = ddd::automasked_reprojection_loss(
      {ddd::off_image_penalised(e_a, a), ddd::off_image_penalised(e_b, b)}, {identity, identity},
      gen);
  CHECK(l.kept.to_vector() == std::vector<float>{1.f, 1.f, 0.f});
  CHECK(l.loss.item() == Approx(0.15f).epsilon(1e-5));
  // Eq. S1 with off-image as occluded: pixel 0 min(0.1, 0.2) = 0.1, pixel 1 the visible b's 0.2,
  // pixel 2 visible in neither: 0 and out of the denominator. L_or = 0.3 / 2 = 0.15.
  const ddd::WarpedSource oa = ddd::off_image_as_occluded(a), ob = ddd::off_image_as_occluded(b);
  CHECK(oa.occluded.to_vector() == std::vector<float>{0.f, 1.f, 1.f});
  CHECK(a.occluded.to_vector() == std::vector<float>{0.f, 0.f, 0.f});  // a is left as it was
  const ddd::SwitchedLoss s = ddd::occlusion_switched_loss(e_a, oa.occluded, e_b, ob.occluded);
  CHECK(s.per_pixel.to_vector()[1] == Approx(0.2f));
  CHECK(dd::sum(s.counted).item() == 2.f);
  CHECK(s.loss.item() == Approx(0.15f).epsilon(1e-5));
}

TEST_CASE("Eq. 5-6: cycle consistency, the set A and where the gradient goes", "[losses]") {
  // D_t = (2, 1.5), D^pr = (0.8, 1.0): relative gaps |D_t - D^pr| / min = 1.2 / 0.8 = 1.5 (in A)
  // and 0.5 / 1.0 = 0.5 (not in A). S covers both: A and S = pixel 0, L_c = |2 - 0.8| = 1.2.
  Tensor d_t = map_of({2.f, 1.5f}, 1, 2), d_pr = map_of({0.8f, 1.f}, 1, 2);
  d_t.set_requires_grad();
  d_pr.set_requires_grad();
  CHECK(ddd::inconsistent_pixels(d_t, d_pr).to_vector() == std::vector<float>{1.f, 0.f});
  const Tensor S = map_of({1.f, 1.f}, 1, 2);
  const Tensor L = ddd::cycle_consistency_loss(d_t, d_pr, S);
  CHECK(L.item() == Approx(1.2f));
  L.backward();
  // The gradient reaches only D^pr: d|2 - x|/dx at x = 0.8 is -1, and pixel 1 is outside A.
  REQUIRE(d_pr.grad().defined());
  CHECK(d_pr.grad().to_vector() == std::vector<float>{-1.f, 0.f});
  CHECK(!d_t.grad().defined());
  // S = pixel 1 only: A and S is empty (0); A or S = both pixels, (1.2 + 0.5) / 2 = 0.85.
  const Tensor S1 = map_of({0.f, 1.f}, 1, 2);
  CHECK(ddd::cycle_consistency_loss(d_t, d_pr, S1).item() == 0.f);
  CHECK(ddd::cycle_consistency_loss(d_t, d_pr, S1, ddd::CycleRegion::Union).item() ==
        Approx(0.85f));
}

TEST_CASE("ManyDepth's consistency: D_t pulled to a detached D^pr where unreliable", "[losses]") {
  const Tensor reliable = map_of({1.f, 0.f, 0.f}, 1, 3);
  // D_t = (2, 3, 0.5), D^pr = 1: mean of |D_t - D^pr| * (1 - reliable) = (0 + 2 + 0.5) / 3; the
  // gradient goes into D_t only, sign / 3 = (0, 1/3, -1/3).
  Tensor d_t = map_of({2.f, 3.f, 0.5f}, 1, 3), d_pr = Tensor::ones({1, 1, 1, 3});
  d_t.set_requires_grad();
  d_pr.set_requires_grad();
  const Tensor L = ddd::manydepth_consistency_loss(d_t, d_pr, reliable);
  CHECK(L.item() == Approx(2.5f / 3));
  L.backward();
  const std::vector<float> g = d_t.grad().to_vector();
  CHECK(g[0] == 0.f);
  CHECK(g[1] == Approx(1.f / 3));
  CHECK(g[2] == Approx(-1.f / 3));
  CHECK(!d_pr.grad().defined());
}

TEST_CASE("Eq. 10: smoothness of a linear ramp disparity on a constant image", "[losses]") {
  // d(v, u) = 1 + u on 3 x 4: mean(d) = 2.5, d* = d / 2.5, |dx d*| = 0.4 everywhere, |dy d*| = 0;
  // the image is constant so exp(-|dI|) = 1. Loss = 0.4 + 0 (to the 1e-7 in the mean: 4e-8).
  std::vector<float> d;
  for (int v = 0; v < 3; ++v) {
    for (int u = 0; u < 4; ++u) d.push_back(1.f + u);
  }
  const Tensor L = ddd::smoothness_loss(map_of(d, 3, 4), Tensor::full({1, 3, 3, 4}, 0.3f));
  CHECK(L.item() == Approx(0.4f).margin(1e-6));
  // An image edge between every column, |dx I| = 0.5 in each channel: the x term is weighted by
  // exp(-0.5) = 0.60653066.
  Tensor img = Tensor::empty({1, 3, 3, 4});
  for (int64_t i = 0; i < img.numel(); ++i) img.data()[i] = 0.5f * static_cast<float>(i % 2);
  CHECK(ddd::smoothness_loss(map_of(d, 3, 4), img).item() == Approx(0.4 * 0.60653066).margin(1e-6));
}

TEST_CASE("Eq. 11: total loss over scales with 1e-3 / 2^s smoothness", "[losses]") {
  // Scale 0: 1 + 0.5 + 1e-3 * 10 = 1.51; scale 1: 2 + 0.5 + 1e-3 / 2 * 20 = 2.51; mean 2.01.
  const auto s = [](float x) { return Tensor::scalar(x); };
  const Tensor L = ddd::total_loss({{s(1.f), s(0.5f), s(10.f)}, {s(2.f), s(0.5f), s(20.f)}});
  CHECK(L.item() == Approx(2.01f));
  // An undefined term is left out: (1 + 1e-3 * 10) / 1.
  CHECK(ddd::total_loss({{s(1.f), Tensor(), s(10.f)}}).item() == Approx(1.01f));
}

// ---- gradient checks (core/gradcheck.h), inputs kept away from kinks by more than eps ----

TEST_CASE("gradients: photometric error, to both images", "[losses]") {
  dd::Generator gen(21);
  Tensor a = Tensor::rand({1, 3, 4, 5}, gen, 0.2f, 0.8f);
  // b = a +- (0.1 .. 0.3): |a - b| stays far from its kink at 0.
  Tensor off = Tensor::rand({1, 3, 4, 5}, gen, 0.1f, 0.3f);
  Tensor sign = dd::gt(Tensor::rand({1, 3, 4, 5}, gen), 0.5f) * 2.f - 1.f;
  Tensor b = (a + off * sign).contiguous();
  a.set_requires_grad();
  b.set_requires_grad();
  dd::test::check_gradients(
      [](const std::vector<Tensor>& x) { return ddd::photometric_error(x[0], x[1]); }, {a, b}, 1e-3,
      2e-3, 1e-2);
}

TEST_CASE("gradients: warped, occlusion-masked error to the depth", "[losses]") {
  const int64_t H = 5, W = 7;
  dd::Generator gen(22);
  const Tensor target = Tensor::rand({1, 3, H, W}, gen, 0.2f, 0.8f);
  const Tensor source = Tensor::rand({1, 3, H, W}, gen, 0.2f, 0.8f);
  Tensor O = Tensor::zeros({1, 1, H, W});
  O.data()[2 * W + 5] = 1.f;
  const Cam cam(5, 3, 2, W, H);
  Tensor depth = Tensor::rand({1, 1, H, W}, gen, 3.f, 5.f);
  depth.set_requires_grad();
  const Tensor T = translation(0.37);
  dd::test::check_gradients(
      [&](const std::vector<Tensor>& x) {
        return ddd::occlusion_masked_error(target,
                                           ddd::warp_source(source, O, x[0], T, cam.K, cam.inv_K));
      },
      {depth}, 1e-3, 2e-3, 2e-2);
}

TEST_CASE("gradients: switched loss, automasked loss, consistency terms, smoothness, total",
          "[losses]") {
  dd::Generator gen(23);
  const int64_t H = 3, W = 4;
  // EO_{t+1} = EO_{t-1} +- (0.05 .. 0.15): the minimum never ties within eps.
  Tensor ep = Tensor::rand({1, 1, H, W}, gen, 0.2f, 0.6f);
  Tensor sign = dd::gt(Tensor::rand({1, 1, H, W}, gen), 0.5f) * 2.f - 1.f;
  Tensor en = (ep + Tensor::rand({1, 1, H, W}, gen, 0.05f, 0.15f) * sign).contiguous();
  ep.set_requires_grad();
  en.set_requires_grad();
  const Tensor op = dd::gt(Tensor::rand({1, 1, H, W}, gen), 0.7f);
  const Tensor on = dd::gt(Tensor::rand({1, 1, H, W}, gen), 0.7f);
  dd::test::check_gradients(
      [&](const std::vector<Tensor>& x) {
        return ddd::occlusion_switched_loss(x[0], op, x[1], on).loss;
      },
      {ep, en});

  // Automasking: identity errors at least 0.05 away from the reprojection minimum.
  Tensor r1 = Tensor::rand({1, 1, H, W}, gen, 0.2f, 0.6f);
  Tensor r2 = (r1 + Tensor::rand({1, 1, H, W}, gen, 0.05f, 0.15f) * sign).contiguous();
  r1.set_requires_grad();
  r2.set_requires_grad();
  const Tensor id =
      (dd::minimum(r1, r2).detach() + Tensor::rand({1, 1, H, W}, gen, 0.05f, 0.1f) * sign * -1.f)
          .contiguous();
  dd::test::check_gradients(
      [&](const std::vector<Tensor>& x) {
        dd::Generator g(5);  // the same tie-breaking noise at every evaluation
        return ddd::automasked_reprojection_loss({x[0], x[1]}, {id}, g).loss;
      },
      {r1, r2});

  // Cycle consistency (to D^pr) and ManyDepth's term (to D_t); gaps far from 0 and from the A
  // threshold.
  const Tensor d_t = Tensor::rand({1, 1, H, W}, gen, 4.f, 6.f);
  Tensor d_pr = (d_t * dd::where(dd::gt(Tensor::rand({1, 1, H, W}, gen), 0.5f),
                                 Tensor::full({1}, 0.3f), Tensor::full({1}, 0.8f)))
                    .contiguous();
  d_pr.set_requires_grad();
  const Tensor S = dd::gt(Tensor::rand({1, 1, H, W}, gen), 0.3f);
  dd::test::check_gradients(
      [&](const std::vector<Tensor>& x) {
        return ddd::cycle_consistency_loss(d_t, x[0], S, ddd::CycleRegion::Union);
      },
      {d_pr});
  Tensor d_mf = d_t.clone().detach();
  d_mf.set_requires_grad();
  const Tensor reliable = dd::gt(Tensor::rand({1, 1, H, W}, gen), 0.5f);
  dd::test::check_gradients(
      [&](const std::vector<Tensor>& x) {
        return ddd::manydepth_consistency_loss(x[0], d_pr.detach(), reliable);
      },
      {d_mf});

  // Smoothness: d = 0.3 + 0.1 u + 0.05 v + noise (0.01): neighbour differences far from 0.
  Tensor disp = Tensor::empty({1, 1, H, W});
  for (int64_t v = 0; v < H; ++v) {
    for (int64_t u = 0; u < W; ++u) {
      disp.data()[v * W + u] = 0.3f + 0.1f * u + 0.05f * v + gen.uniform(-0.01f, 0.01f);
    }
  }
  disp.set_requires_grad();
  const Tensor img = Tensor::rand({1, 3, H, W}, gen);
  dd::test::check_gradients(
      [&](const std::vector<Tensor>& x) { return ddd::smoothness_loss(x[0], img); }, {disp}, 1e-3,
      1e-3, 1e-2);

  // Total: linear in each term.
  Tensor a = Tensor::scalar(1.f), b = Tensor::scalar(2.f), c = Tensor::scalar(3.f);
  a.set_requires_grad();
  b.set_requires_grad();
  c.set_requires_grad();
  dd::test::check_gradients(
      [](const std::vector<Tensor>& x) {
        return ddd::total_loss({{x[0], x[1], x[2]}, {x[0], Tensor(), x[2]}});
      },
      {a, b, c});
}
