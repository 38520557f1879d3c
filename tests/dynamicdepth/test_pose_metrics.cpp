// Tests of dynamicdepth/pose_metrics.h: the pose net against ground-truth poses, on cases whose
// angles, scales and errors are worked out by hand in each comment.
#include <Eigen/Geometry>
#include <catch2/catch.hpp>
#include <cmath>
#include <nlohmann/json.hpp>

#include "dynamicdepth/pose_metrics.h"

namespace ddd = dd::dynamicdepth;

namespace {

const double kRadiansPerDegree = M_PI / 180.0;

// [R(axis, degrees) | t] as a 4x4.
Eigen::Matrix4d rigid(const Eigen::Vector3d& axis, double degrees, const Eigen::Vector3d& t) {
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T.topLeftCorner<3, 3>() =
      Eigen::AngleAxisd(degrees * kRadiansPerDegree, axis.normalized()).toRotationMatrix();
  T.topRightCorner<3, 1>() = t;
  return T;
}

const Eigen::Vector3d kX(1, 0, 0), kY(0, 1, 0), kZ(0, 0, 1);

}  // namespace

TEST_CASE("pose metrics: a 2 degree yaw and a translation 45 degrees off, by hand", "[pose]") {
  // gt: no rotation, 1 m forward. pred: 2 degrees about y, (0.01, 0, 0.01): R_gt^T R_pred is the
  // 2 degree rotation itself; the translations are 45 degrees apart; |t_pred| = 0.01 sqrt(2).
  const ddd::PoseError e =
      ddd::pose_error(rigid(kY, 2.0, {0.01, 0, 0.01}), rigid(kY, 0.0, {0, 0, 1}));
  CHECK(e.rotation_deg == Approx(2.0).margin(1e-12));
  CHECK(e.translation_angle_deg == Approx(45.0).margin(1e-12));
  CHECK(e.gt_translation == Approx(1.0));
  CHECK(e.pred_translation == Approx(0.01 * std::sqrt(2.0)));
}

TEST_CASE("pose metrics: the rotation error is the angle between the two rotations", "[pose]") {
  // 13 and 10 degrees about one axis differ by 3; the error is symmetric in the two.
  CHECK(ddd::pose_error(rigid(kX, 13.0, kZ), rigid(kX, 10.0, kZ)).rotation_deg ==
        Approx(3.0).margin(1e-12));
  CHECK(ddd::pose_error(rigid(kX, 10.0, kZ), rigid(kX, 13.0, kZ)).rotation_deg ==
        Approx(3.0).margin(1e-12));
  // About perpendicular axes, 90 and 90 degrees: R_x(90)^T R_z(90) has trace 0, an angle of
  // acos((0 - 1) / 2) = 120 degrees.
  CHECK(ddd::pose_error(rigid(kZ, 90.0, kZ), rigid(kX, 90.0, kZ)).rotation_deg ==
        Approx(120.0).margin(1e-9));
  // Small angles keep their digits (atan2, not the acos of a cosine near 1): 1e-4 degrees.
  CHECK(ddd::pose_error(rigid(kY, 1e-4, kZ), rigid(kY, 0.0, kZ)).rotation_deg ==
        Approx(1e-4).epsilon(1e-6));
  // Opposite translations are 180 degrees apart, whatever their lengths.
  CHECK(ddd::pose_error(rigid(kY, 0.0, -0.02 * kZ), rigid(kY, 0.0, kZ)).translation_angle_deg ==
        Approx(180.0));
}

TEST_CASE("pose metrics: scales, the translation error after one scale, depth against pose",
          "[pose]") {
  ddd::PoseEvaluator ev;  // pairs moving less than 0.05 m have no direction
  // Three forward motions of 1, 2 and 1.5 m, each predicted as 0.01: scales 100, 200, 150.
  ev.add(rigid(kY, 0.0, 0.01 * kZ), rigid(kY, 0.0, 1.0 * kZ), 100.0);  // depth ratio 100
  ev.add(rigid(kY, 0.0, 0.01 * kZ), rigid(kY, 0.0, 2.0 * kZ), 100.0);
  ev.add(rigid(kY, 0.0, 0.01 * kZ), rigid(kY, 0.0, 1.5 * kZ));  // no depth in this image
  // A camera that stands still, with a 1 degree rotation predicted: rotation rows only.
  ev.add(rigid(kY, 1.0, 0.01 * kZ), rigid(kY, 0.0, 0.01 * kZ), 100.0);
  const ddd::PoseResult r = ev.result();
  CHECK(r.pairs == 4);
  CHECK(r.pairs_moving == 3);
  CHECK(r.rotation_deg_mean == Approx(0.25));   // (0 + 0 + 0 + 1) / 4
  CHECK(r.rotation_deg_median == Approx(0.0));  // the mean of the middle two, 0 and 0
  CHECK(r.translation_angle_deg_mean == Approx(0.0).margin(1e-12));
  CHECK(r.azimuth_bias_deg == Approx(0.0).margin(1e-12));
  CHECK(r.scale_median == Approx(150.0));
  // scale / median = 2/3, 4/3, 1: mean 1, population std sqrt((1/9 + 1/9 + 0) / 3) = 0.2722.
  CHECK(r.scale_std_rel == Approx(std::sqrt(2.0 / 27.0)));
  // 150 x 0.01 = 1.5 m against 1, 2 and 1.5: errors 0.5 / 1, 0.5 / 2 and 0, mean 0.25.
  CHECK(r.translation_rel_error_mean == Approx(0.25));
  // Depth ratio / pose scale where the image has a depth ratio: 100 / 100 = 1, 100 / 200 = 0.5;
  // median 0.75, and (4/3, 2/3) about their mean 1 have std 1/3.
  CHECK(r.pairs_with_depth == 2);
  CHECK(r.depth_to_pose_scale_median == Approx(0.75));
  CHECK(r.depth_to_pose_scale_std_rel == Approx(1.0 / 3.0));
}

TEST_CASE("pose metrics: a batch skips samples without ground truth and checks shapes", "[pose]") {
  // Sample 0: gt 1 m forward, predicted 0.01 m and 3 degrees about z; sample 1 has no pose.
  dd::Tensor pred = dd::Tensor::zeros({2, 4, 4}), gt = dd::Tensor::zeros({2, 4, 4});
  const Eigen::Matrix4d p0 = rigid(kZ, 3.0, 0.01 * kZ), g0 = rigid(kZ, 0.0, kZ);
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) {
      pred.data()[r * 4 + c] = float(p0(r, c));
      gt.data()[r * 4 + c] = float(g0(r, c));
      pred.data()[16 + r * 4 + c] = gt.data()[16 + r * 4 + c] = 0.f;  // not a rotation: unused
    }
  }
  ddd::PoseEvaluator ev;
  ev.add_batch(pred, gt, {true, false}, {0.0, 0.0});
  const ddd::PoseResult r = ev.result();
  CHECK(r.pairs == 1);
  CHECK(r.rotation_deg_mean == Approx(3.0).margin(1e-5));  // float storage of the matrices
  CHECK(r.scale_median == Approx(100.0).epsilon(1e-6));
  CHECK(r.pairs_with_depth == 0);
  CHECK_THROWS_WITH(ev.add_batch(pred, gt, {true}, {0.0}),
                    Catch::Contains("poses must be [1, 4, 4], got [2, 4, 4]"));
  CHECK_THROWS_WITH(ev.add_batch(pred, gt, {true, true}, {0.0}),
                    Catch::Contains("1 depth ratios for a batch of 2"));
  Eigen::Matrix4d bad = g0;
  bad(0, 3) = std::nan("");
  CHECK_THROWS_WITH(ev.add(p0, bad), Catch::Contains("a pose is not finite"));
}

TEST_CASE("pose metrics: the table and the JSON", "[pose]") {
  ddd::PoseEvaluator ev;
  CHECK(ddd::format_pose_table(ev.result(), "Pose", true).empty());  // no pairs, no table
  ev.add(rigid(kY, 2.0, {0.01, 0, 0.01}), rigid(kY, 0.0, {0, 0, 1}), 50.0);
  const ddd::PoseResult r = ev.result();
  const std::string md = ddd::format_pose_table(r, "Pose", true);
  CHECK(md.find("Pose\n\n| measure | value |\n|---|---:|\n") == 0);
  CHECK(md.find("| rotation error, degrees: mean / median (1 pairs) | 2.000 / 2.000 |") !=
        std::string::npos);
  CHECK(md.find("| translation direction error, degrees: mean / median (1 moving pairs) | "
                "45.00 / 45.00 |") != std::string::npos);
  // scale 1 / (0.01 sqrt 2) = 70.711; depth ratio / scale = 50 / 70.711 = 0.707.
  CHECK(md.find("70.711 / 0.000") != std::string::npos);
  // The predicted direction (1, 0, 1) is 45 degrees right of the true (0, 0, 1), level with it.
  CHECK(md.find("azimuth (+ right) / elevation (+ down) | 45.00 / 0.00 |") != std::string::npos);
  CHECK(
      md.find("| depth ratio / pose scale: median / std over median (1 pairs) | 0.707 / 0.000 |") !=
      std::string::npos);
  const std::string text = ddd::format_pose_table(r, "Pose", false);
  CHECK(text.find("  rotation error, degrees: mean / median (1 pairs)") != std::string::npos);
  const auto j = nlohmann::json::parse(ddd::pose_json(r));
  CHECK(j["pairs"] == 1);
  CHECK(j["rotation_deg_mean"].get<double>() == Approx(2.0));
  CHECK(j["scale_median"].get<double>() == Approx(1.0 / (0.01 * std::sqrt(2.0))));
  CHECK(j.size() == 14);
}

TEST_CASE("pose metrics: the direction's signed bias, azimuth and elevation", "[pose]") {
  // Two forward motions predicted 2 and 4 degrees to the right (x > 0) and 1 degree up (y < 0):
  // azimuth bias (2 + 4) / 2 = 3 degrees, elevation bias -1.
  ddd::PoseEvaluator ev;
  const auto dir = [](double azimuth_deg, double elevation_deg) -> Eigen::Vector3d {
    const double a = azimuth_deg * kRadiansPerDegree, e = elevation_deg * kRadiansPerDegree;
    return Eigen::Vector3d(std::tan(a), std::tan(e), 1.0) * 0.01;
  };
  ev.add(rigid(kY, 0.0, dir(2, -1)), rigid(kY, 0.0, kZ));
  ev.add(rigid(kY, 0.0, dir(4, -1)), rigid(kY, 0.0, 2 * kZ));
  const ddd::PoseResult r = ev.result();
  CHECK(r.azimuth_bias_deg == Approx(3.0).margin(1e-9));
  CHECK(r.elevation_bias_deg == Approx(-1.0).margin(1e-9));
  // Near straight back the azimuths are about +-180 degrees: a prediction at +179 against a truth
  // at -179 (= 181) is 2 degrees to its left, -2 (wrapped), not +358.
  ddd::PoseEvaluator back;
  const double a = 179 * kRadiansPerDegree;
  back.add(rigid(kY, 0.0, 0.01 * Eigen::Vector3d(std::sin(a), 0, std::cos(a))),
           rigid(kY, 0.0, Eigen::Vector3d(-std::sin(a), 0, std::cos(a))));
  CHECK(back.result().azimuth_bias_deg == Approx(-2.0).margin(1e-9));
}

TEST_CASE("pose metrics: a zero predicted translation counts 90 degrees off and has no scale",
          "[pose]") {
  // One pair predicted standing still while the camera drove 1 m, one predicted 45 degrees off
  // with length 0.01: direction errors 90 and 45 (mean 67.5); only the second has a scale,
  // 1 / (0.01 sqrt 2) = 70.711.
  ddd::PoseEvaluator ev;
  ev.add(rigid(kY, 0.0, Eigen::Vector3d::Zero()), rigid(kY, 0.0, kZ));
  ev.add(rigid(kY, 0.0, {0.01, 0, 0.01}), rigid(kY, 0.0, kZ));
  const ddd::PoseResult r = ev.result();
  CHECK(r.pairs_moving == 2);
  CHECK(r.translation_angle_deg_mean == Approx(67.5));
  CHECK(r.scale_median == Approx(1.0 / (0.01 * std::sqrt(2.0))));
}
