#include "dynamicdepth/pose_metrics.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>

#include "core/error.h"
#include "core/format.h"
#include "dynamicdepth/metrics.h"  // median_of

namespace dd::dynamicdepth {

namespace {

constexpr double kDegreesPerRadian = 180.0 / M_PI;

// The angle between two vectors by atan2(|a x b|, a . b): accurate for small angles, where the
// acos of a cosine near 1 loses half the digits.
double angle_between(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b));
}

// An angle difference brought into [-pi, pi]: a prediction just left of straight back and a
// truth just right of it differ by a little, not by nearly a full turn.
double wrapped(double radians) {
  return std::remainder(radians, 2 * M_PI);
}

double mean_of(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x;
  return v.empty() ? 0 : s / double(v.size());
}

// Population std of v / median(v), as EvalResult::ratio_std_rel.
double std_rel(const std::vector<double>& v, double median) {
  std::vector<double> r;
  r.reserve(v.size());
  for (double x : v) r.push_back(x / median);
  const double m = mean_of(r);
  double ss = 0;
  for (double x : r) ss += (x - m) * (x - m);
  return std::sqrt(ss / double(r.size()));
}

Eigen::Matrix4d matrix_at(const float* p) {
  Eigen::Matrix4d T;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) T(r, c) = double(p[r * 4 + c]);
  return T;
}

}  // namespace

PoseError pose_error(const Eigen::Matrix4d& pred, const Eigen::Matrix4d& gt) {
  const Eigen::Matrix3d R = gt.topLeftCorner<3, 3>().transpose() * pred.topLeftCorner<3, 3>();
  // The rotation angle of R from its axis vector (R - R^T) / 2 = sin(angle) axis and its trace
  // 1 + 2 cos(angle), by atan2 as above.
  const Eigen::Vector3d axis_sin(R(2, 1) - R(1, 2), R(0, 2) - R(2, 0), R(1, 0) - R(0, 1));
  PoseError e;
  e.rotation_deg = std::atan2(0.5 * axis_sin.norm(), 0.5 * (R.trace() - 1)) * kDegreesPerRadian;
  const Eigen::Vector3d t_pred = pred.topRightCorner<3, 1>(), t_gt = gt.topRightCorner<3, 1>();
  e.gt_translation = t_gt.norm();
  e.pred_translation = t_pred.norm();
  e.translation_angle_deg = angle_between(t_pred, t_gt) * kDegreesPerRadian;
  return e;
}

void PoseEvaluator::add(const Eigen::Matrix4d& pred, const Eigen::Matrix4d& gt,
                        double depth_ratio) {
  DD_CHECK(pred.allFinite() && gt.allFinite(), "pose metrics: a pose is not finite");
  Pair p;
  p.error = pose_error(pred, gt);
  p.t_pred = pred.topRightCorner<3, 1>();
  p.t_gt = gt.topRightCorner<3, 1>();
  p.depth_ratio = depth_ratio;
  pairs_.push_back(p);
}

void PoseEvaluator::add_batch(const Tensor& pred, const Tensor& gt, const std::vector<bool>& has_gt,
                              const std::vector<double>& depth_ratios) {
  const int64_t B = int64_t(has_gt.size());
  DD_CHECK(pred.shape() == std::vector<int64_t>({B, 4, 4}) && gt.shape() == pred.shape(),
           "pose metrics: poses must be [", B, ", 4, 4], got ", pred.shape_str(), " and ",
           gt.shape_str());
  DD_CHECK(int64_t(depth_ratios.size()) == B, "pose metrics: ", depth_ratios.size(),
           " depth ratios for a batch of ", B);
  const Tensor p = pred.detach().contiguous(), g = gt.detach().contiguous();
  for (int64_t b = 0; b < B; ++b) {
    if (!has_gt[size_t(b)]) continue;
    add(matrix_at(p.data() + b * 16), matrix_at(g.data() + b * 16), depth_ratios[size_t(b)]);
  }
}

PoseResult PoseEvaluator::result() const {
  PoseResult r;
  r.pairs = int64_t(pairs_.size());
  if (pairs_.empty()) return r;
  std::vector<double> rotation, direction, scale;
  for (const Pair& p : pairs_) {
    rotation.push_back(p.error.rotation_deg);
    if (p.error.gt_translation < min_translation_) continue;  // no true direction to compare
    // A zero predicted translation has no direction or scale: it counts as 90 degrees off and
    // stays out of the scales (it cannot be scaled onto the true motion).
    direction.push_back(p.error.pred_translation > 0 ? p.error.translation_angle_deg : 90.0);
    if (p.error.pred_translation > 0)
      scale.push_back(p.error.gt_translation / p.error.pred_translation);
  }
  r.rotation_deg_mean = mean_of(rotation);
  r.rotation_deg_median = median_of(rotation);
  r.pairs_moving = int64_t(direction.size());
  if (direction.empty()) return r;
  r.translation_angle_deg_mean = mean_of(direction);
  r.translation_angle_deg_median = median_of(direction);
  if (scale.empty()) return r;
  r.scale_median = median_of(scale);
  r.scale_std_rel = std_rel(scale, r.scale_median);
  double rel = 0, azimuth = 0, elevation = 0;
  std::vector<double> depth_to_pose;
  for (const Pair& p : pairs_) {
    if (p.error.gt_translation < min_translation_) continue;
    azimuth += wrapped(std::atan2(p.t_pred.x(), p.t_pred.z()) - std::atan2(p.t_gt.x(), p.t_gt.z()));
    elevation +=
        wrapped(std::atan2(p.t_pred.y(), p.t_pred.z()) - std::atan2(p.t_gt.y(), p.t_gt.z()));
    rel += (r.scale_median * p.t_pred - p.t_gt).norm() / p.error.gt_translation;
    if (p.depth_ratio > 0 && p.error.pred_translation > 0)
      depth_to_pose.push_back(p.depth_ratio / (p.error.gt_translation / p.error.pred_translation));
  }
  r.translation_rel_error_mean = rel / double(r.pairs_moving);
  r.azimuth_bias_deg = azimuth / double(r.pairs_moving) * kDegreesPerRadian;
  r.elevation_bias_deg = elevation / double(r.pairs_moving) * kDegreesPerRadian;
  r.pairs_with_depth = int64_t(depth_to_pose.size());
  if (!depth_to_pose.empty()) {
    r.depth_to_pose_scale_median = median_of(depth_to_pose);
    r.depth_to_pose_scale_std_rel = std_rel(depth_to_pose, r.depth_to_pose_scale_median);
  }
  return r;
}

std::string format_pose_table(const PoseResult& result, const std::string& title, bool markdown) {
  if (result.pairs == 0) return "";
  struct Row {
    std::string what, value;
  };
  const std::string moving = " (" + std::to_string(result.pairs_moving) + " moving pairs)";
  std::vector<Row> rows = {
      {"rotation error, degrees: mean / median (" + std::to_string(result.pairs) + " pairs)",
       format_fixed(result.rotation_deg_mean, 3) + " / " +
           format_fixed(result.rotation_deg_median, 3)},
  };
  if (result.pairs_moving > 0) {
    rows.push_back({"translation direction error, degrees: mean / median" + moving,
                    format_fixed(result.translation_angle_deg_mean, 2) + " / " +
                        format_fixed(result.translation_angle_deg_median, 2)});
    rows.push_back({"translation direction bias, degrees: azimuth (+ right) / elevation (+ down)",
                    format_fixed(result.azimuth_bias_deg, 2) + " / " +
                        format_fixed(result.elevation_bias_deg, 2)});
    rows.push_back(
        {"scale |t_gt| / |t_pred|: median / std of scale over median",
         format_fixed(result.scale_median, 3) + " / " + format_fixed(result.scale_std_rel, 3)});
    rows.push_back({"translation error after that one scale, mean |s t_pred - t_gt| / |t_gt|",
                    format_fixed(result.translation_rel_error_mean, 3)});
  }
  if (result.pairs_with_depth > 0) {
    rows.push_back({"depth ratio / pose scale: median / std over median (" +
                        std::to_string(result.pairs_with_depth) + " pairs)",
                    format_fixed(result.depth_to_pose_scale_median, 3) + " / " +
                        format_fixed(result.depth_to_pose_scale_std_rel, 3)});
  }
  std::string s = title + "\n";
  if (markdown) {
    s += "\n| measure | value |\n|---|---:|\n";
    for (const Row& r : rows) s += "| " + r.what + " | " + r.value + " |\n";
  } else {
    size_t width = 0;
    for (const Row& r : rows) width = std::max(width, r.what.size());
    for (const Row& r : rows)
      s += "  " + r.what + std::string(width - r.what.size() + 2, ' ') + r.value + "\n";
  }
  return s;
}

std::string pose_json(const PoseResult& r) {
  nlohmann::ordered_json j;
  j["pairs"] = r.pairs;
  j["pairs_moving"] = r.pairs_moving;
  j["rotation_deg_mean"] = r.rotation_deg_mean;
  j["rotation_deg_median"] = r.rotation_deg_median;
  j["translation_angle_deg_mean"] = r.translation_angle_deg_mean;
  j["translation_angle_deg_median"] = r.translation_angle_deg_median;
  j["azimuth_bias_deg"] = r.azimuth_bias_deg;
  j["elevation_bias_deg"] = r.elevation_bias_deg;
  j["scale_median"] = r.scale_median;
  j["scale_std_rel"] = r.scale_std_rel;
  j["translation_rel_error_mean"] = r.translation_rel_error_mean;
  j["pairs_with_depth"] = r.pairs_with_depth;
  j["depth_to_pose_scale_median"] = r.depth_to_pose_scale_median;
  j["depth_to_pose_scale_std_rel"] = r.depth_to_pose_scale_std_rel;
  return j.dump(2);
}

}  // namespace dd::dynamicdepth
