// Tests of geometry/pose.h: Rodrigues by hand, inverse and composition, the Eigen twins, and
// finite-difference gradients to the pose vector.
#include <Eigen/Dense>
#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>

#include "core/gradcheck.h"
#include "core/ops.h"
#include "eigen_check.h"
#include "fixture.h"
#include "geometry/convert.h"
#include "geometry/pose.h"

using dd::Tensor;
using dd::test::max_abs;
namespace geo = dd::geometry;

namespace {

// Two pose vectors with |axis-angle| of 0.45 and 0.44, far from the 1e-7 of the axis normalisation.
const std::vector<float> kVecs = {0.3f,  -0.2f, 0.25f, 0.5f,  -0.1f, 1.2f,  //
                                  -0.1f, 0.4f,  0.15f, -0.3f, 0.2f,  0.05f};

geo::PoseVec eigen_vec(int b) {
  geo::PoseVec v;
  for (int i = 0; i < 6; ++i) v(i) = kVecs[b * 6 + i];
  return v;
}

}  // namespace

TEST_CASE("pose: 90 degrees about y maps x to -z and z to x", "[geometry]") {
  // R_y(90) = [0 0 1; 0 1 0; -1 0 0]: x-hat -> (0, 0, -1), z-hat -> (1, 0, 0). The axis is
  // v / (|v| + 1e-7), off by 1e-7 / (pi/2) = 6e-8 relative, below float32 rounding (1e-7).
  const float h = static_cast<float>(M_PI / 2);
  const Tensor T = geo::pose_vec_to_mat(Tensor::from_vector({0, h, 0, 0, 0, 0}, {1, 6}));
  const Eigen::Matrix4d M = geo::to_matrix4d(T);
  Eigen::Matrix4d expected;
  expected << 0, 0, 1, 0, 0, 1, 0, 0, -1, 0, 0, 0, 0, 0, 0, 1;
  CHECK(max_abs(M - expected) < 1e-6);
  CHECK(max_abs(M * Eigen::Vector4d(1, 0, 0, 1) - Eigen::Vector4d(0, 0, -1, 1)) < 1e-6);
  // The Eigen version agrees (double: 1e-7 / (pi/2) is the only error).
  CHECK(max_abs(geo::pose_vec_to_mat(geo::PoseVec(0, M_PI / 2, 0, 0, 0, 0)) - expected) < 1e-6);
}

TEST_CASE("pose: T = (R | t), rotate then translate", "[geometry]") {
  // Translation (1, 2, 3) with no rotation: T X = X + t.
  const Tensor T = geo::pose_vec_to_mat(Tensor::from_vector({0, 0, 0, 1, 2, 3}, {1, 6}));
  Eigen::Matrix4d expected = Eigen::Matrix4d::Identity();
  expected.col(3).head<3>() = Eigen::Vector3d(1, 2, 3);
  CHECK(max_abs(geo::to_matrix4d(T) - expected) == 0);
  // invert gives [R^T | -R^T t], here [I | -t].
  const Tensor Ti = geo::pose_vec_to_mat(Tensor::from_vector({0, 0, 0, 1, 2, 3}, {1, 6}), true);
  CHECK(max_abs(geo::to_matrix4d(Ti) - geo::invert_rigid(expected)) == 0);
  CHECK(geo::to_matrix4d(Ti)(2, 3) == -3);
}

TEST_CASE("pose: a pose and its inverse compose to the identity", "[geometry]") {
  const Tensor vec = Tensor::from_vector(kVecs, {2, 6});
  const Tensor T = geo::pose_vec_to_mat(vec);
  // R is orthogonal up to the axis normalisation (1 - 1e-7 / 0.44) and float32 rounding (1e-7),
  // so T T^-1 = I to about 1e-6.
  for (const Tensor& inv : {geo::pose_vec_to_mat(vec, true), geo::invert_rigid(T)}) {
    const Tensor I1 = geo::compose(T, inv), I2 = geo::compose(inv, T);
    for (int64_t b = 0; b < 2; ++b) {
      CHECK(max_abs(geo::to_matrix4d(I1, b) - Eigen::Matrix4d::Identity()) < 2e-6);
      CHECK(max_abs(geo::to_matrix4d(I2, b) - Eigen::Matrix4d::Identity()) < 2e-6);
    }
  }
  // Eigen: the same to double precision (the axis normalisation still makes R^T R = 1 - 5e-7).
  const Eigen::Matrix4d E = geo::pose_vec_to_mat(eigen_vec(0));
  CHECK(max_abs(geo::compose(E, geo::pose_vec_to_mat(eigen_vec(0), true)) -
                Eigen::Matrix4d::Identity()) < 1e-6);
  CHECK(max_abs(geo::compose(E, geo::invert_rigid(E)) - Eigen::Matrix4d::Identity()) < 1e-6);
}

TEST_CASE("pose: tensor and Eigen versions agree", "[geometry]") {
  const Tensor vec = Tensor::from_vector(kVecs, {2, 6});
  for (bool invert : {false, true}) {
    const Tensor T = geo::pose_vec_to_mat(vec, invert);
    CHECK(T.shape() == dd::Shape{2, 4, 4});
    for (int b = 0; b < 2; ++b) {
      // float32 against double on entries of order 1: a few ulp.
      CHECK(max_abs(geo::to_matrix4d(T, b) - geo::pose_vec_to_mat(eigen_vec(b), invert)) < 1e-6);
    }
  }
  // Composition: T_ac = T_bc T_ab in both.
  const Tensor T = geo::pose_vec_to_mat(vec);
  const Tensor C = geo::compose(T.narrow(0, 0, 1), T.narrow(0, 1, 1));
  const Eigen::Matrix4d Ce =
      geo::compose(geo::pose_vec_to_mat(eigen_vec(0)), geo::pose_vec_to_mat(eigen_vec(1)));
  CHECK(max_abs(geo::to_matrix4d(C) - Ce) < 2e-6);
}

TEST_CASE("pose: zero rotation has a finite gradient", "[geometry]") {
  // At v = 0, sqrt(|v|^2) would give 0 * inf = NaN; the 1e-24 inside keeps it finite.
  Tensor vec = Tensor::zeros({1, 6}).set_requires_grad();
  dd::sum(geo::pose_vec_to_mat(vec)).backward();
  for (float g : vec.grad().to_vector()) CHECK(std::isfinite(g));
}

TEST_CASE("pose: gradients to the pose vector", "[geometry]") {
  for (bool invert : {false, true}) {
    Tensor vec = Tensor::from_vector(kVecs, {2, 6}).set_requires_grad();
    dd::test::check_gradients(
        [invert](const std::vector<Tensor>& in) { return geo::pose_vec_to_mat(in[0], invert); },
        {vec});
  }
  Tensor vec = Tensor::from_vector(kVecs, {2, 6}).set_requires_grad();
  dd::test::check_gradients(
      [](const std::vector<Tensor>& in) {
        const Tensor T = geo::pose_vec_to_mat(in[0]);
        return geo::compose(geo::invert_rigid(T), T.narrow(0, 1, 1).expand({2, 4, 4}));
      },
      {vec});
}

TEST_CASE("pose: bad shapes throw", "[geometry]") {
  CHECK_THROWS_WITH(geo::pose_vec_to_mat(Tensor::zeros({2, 5})),
                    Catch::Contains("pose_vec_to_mat: vec must be [B, 6], got [2, 5]"));
  CHECK_THROWS_WITH(geo::invert_rigid(Tensor::zeros({2, 3, 4})),
                    Catch::Contains("invert_rigid: T must be [B, 4, 4], got [2, 3, 4]"));
  CHECK_THROWS_WITH(geo::compose(Tensor::zeros({2, 4, 4}), Tensor::zeros({1, 4, 4})),
                    Catch::Contains("compose: expects two [B, 4, 4] of one shape"));
}

TEST_CASE("pose: pose_vec_to_mat matches Monodepth2's transformation_from_parameters",
          "[geometry]") {
  // Fixtures pose_vec_to_mat-invert{0,1} of tests/reference/gen_fixtures.py: Monodepth2's
  // rot_from_axisangle and transformation_from_parameters in float64 on 3 float32 pose vectors.
  // Bounds of test_parity.cpp: 1e-5 + 1e-4 |torch| forward, 1e-4 + 1e-3 |torch| gradients.
  const std::vector<dd::test::Fixture> fixtures = dd::test::load_fixtures_of("pose_vec_to_mat");
  REQUIRE(fixtures.size() == 2);
  for (const dd::test::Fixture& f : fixtures) {
    INFO(f.path);
    Tensor vec = f.tensor("vec").clone();
    vec.set_requires_grad(true);
    const Tensor T = geo::pose_vec_to_mat(vec, f.meta.at("params").at("invert").get<bool>());
    T.backward(f.tensor("gout"));
    const auto worst = [](const Tensor& ours, const Tensor& torch, double atol, double rtol) {
      REQUIRE(ours.shape() == torch.shape());
      const std::vector<float> a = ours.to_vector(), b = torch.to_vector();
      double excess = -1;
      for (size_t i = 0; i < a.size(); ++i)
        excess = std::max(excess, std::fabs(a[i] - b[i]) - (atol + rtol * std::fabs(b[i])));
      return excess;
    };
    CHECK(worst(T, f.tensor("out"), 1e-5, 1e-4) <= 0);
    CHECK(worst(vec.grad(), f.tensor("grad_vec"), 1e-4, 1e-3) <= 0);
  }
}
