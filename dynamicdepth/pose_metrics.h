// The pose net against ground-truth poses: how far the predicted T_{t->t-1} is from the true one.
// Not in the paper (it reports depth only); Monodepth2 and ManyDepth evaluate pose on KITTI
// odometry. Here it shows whether the depth's error comes with an error of the motion that the
// photometric loss learns both from.
//
// Per pair (pose_error): the angle of R_gt^T R_pred (the rotation error, degrees), the angle
// between the two translations (direction error, degrees: monocular translations have no scale),
// and the two translation lengths. Over a set of pairs (PoseEvaluator::result):
//   - the rotation error's mean and median;
//   - over the pairs whose true translation is at least `min_translation` (metres; a camera that
//     stands still has no direction): the direction error's mean and median, its mean signed
//     parts (azimuth atan2(x, z), positive to the right, and elevation atan2(y, z), positive
//     downwards: where the predicted focus of expansion sits against the true one), the scale
//     |t_gt| / |t_pred| (its median s, and the spread std(scale / s) as for the depth's ratios),
//     and the translation error after one scale for the whole set, mean |s t_pred - t_gt| / |t_gt|;
//   - where the pair's image also has a depth ratio (median(gt) / median(pred) of metrics.h),
//     depth ratio / pose scale: 1 with no spread when the net's depth and its motion share one
//     scale in every image (the photometric loss sees only their product).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "core/tensor.h"

namespace dd::dynamicdepth {

struct PoseError {
  double rotation_deg = 0;           // angle of R_gt^T R_pred
  double translation_angle_deg = 0;  // angle between t_pred and t_gt (0 when either is zero)
  double gt_translation = 0;         // |t_gt| (metres for the data sets here)
  double pred_translation = 0;       // |t_pred| (the net's own scale)
};

// Both rigid 4x4 transforms of the same pair of cameras (rotation top-left, translation right).
PoseError pose_error(const Eigen::Matrix4d& pred, const Eigen::Matrix4d& gt);

struct PoseResult {
  int64_t pairs = 0;         // pairs with a ground-truth pose (the rotation rows)
  int64_t pairs_moving = 0;  // of them with |t_gt| >= min_translation (the translation rows)
  double rotation_deg_mean = 0, rotation_deg_median = 0;
  double translation_angle_deg_mean = 0, translation_angle_deg_median = 0;
  double azimuth_bias_deg = 0, elevation_bias_deg = 0;  // mean of predicted minus true
  double scale_median = 0, scale_std_rel = 0;           // |t_gt| / |t_pred|
  double translation_rel_error_mean = 0;  // |s t_pred - t_gt| / |t_gt|, s = scale_median
  int64_t pairs_with_depth = 0;           // moving pairs whose image has a depth ratio
  double depth_to_pose_scale_median = 0, depth_to_pose_scale_std_rel = 0;
};

class PoseEvaluator {
 public:
  explicit PoseEvaluator(double min_translation = 0.05) : min_translation_(min_translation) {}

  // One pair; depth_ratio: the image's median(gt) / median(pred), 0 when it has none.
  void add(const Eigen::Matrix4d& pred, const Eigen::Matrix4d& gt, double depth_ratio = 0);
  // pred, gt: [B, 4, 4] (T_{t->t-1} of each sample); has_gt[b] false skips sample b.
  void add_batch(const Tensor& pred, const Tensor& gt, const std::vector<bool>& has_gt,
                 const std::vector<double>& depth_ratios);

  PoseResult result() const;

 private:
  struct Pair {
    PoseError error;
    Eigen::Vector3d t_pred, t_gt;
    double depth_ratio = 0;
  };
  double min_translation_;
  std::vector<Pair> pairs_;
};

// The table: one row per measure (its name with its pair count, then its numbers), as aligned
// text or as a markdown table, under the line `title`. Empty when result.pairs == 0.
std::string format_pose_table(const PoseResult& result, const std::string& title, bool markdown);
// The JSON object (indented by 2): every field of PoseResult under its own name.
std::string pose_json(const PoseResult& result);

}  // namespace dd::dynamicdepth
