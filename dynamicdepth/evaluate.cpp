#include "dynamicdepth/evaluate.h"

#include <algorithm>
#include <chrono>

#include "core/autograd.h"
#include "core/progress.h"
#include "dynamicdepth/data/loader.h"

namespace dd::dynamicdepth {

EvalOptions eval_protocol(const std::string& dataset) {
  if (dataset == "kitti") return EvalOptions::kitti_eigen();
  if (dataset == "cityscapes") return EvalOptions::cityscapes();
  return EvalOptions{};
}

ModelEvaluation evaluate_model(
    DynamicDepthModel& model, const data::Dataset& dataset, const EvalOptions& options,
    int64_t max_samples, int64_t batch_size, bool progress,
    const std::function<void(const data::Batch&, const Prediction&)>& on_batch) {
  DD_CHECK(dataset.options().offsets == std::vector<int>({-1, 0}),
           "evaluate_model: the data set must give frames at offsets {-1, 0} (", dataset.name(),
           ")");
  const auto start = std::chrono::steady_clock::now();
  const bool was_training = model.is_training();
  model.eval();
  NoGradGuard no_grad;
  Evaluator final_eval(options), prior_eval(options), baseline_eval(options);
  PoseEvaluator pose_eval;
  const int64_t n = std::min(dataset.size(), max_samples);
  std::unique_ptr<ProgressBar> bar;
  if (progress) bar = std::make_unique<ProgressBar>("eval", n, "img");
  int64_t done = 0;
  for (int64_t first = 0; first < n; first += batch_size) {
    std::vector<data::Sample> samples;
    for (int64_t i = first; i < std::min(n, first + batch_size); ++i) {
      Generator unused(0);  // no augmentation at evaluation
      samples.push_back(dataset.get(i, unused));
    }
    const data::Batch batch = data::collate(samples);
    const int t = batch.target;
    const Tensor prev = batch.frames.select(1, 0).contiguous();
    const Tensor target = batch.frames.select(1, t).contiguous();
    const bool masks = batch.has_masks.numel() > 0 && sum(batch.has_masks).item() > 0;
    const Tensor S_prev = masks ? batch.masks.select(1, 0).contiguous() : Tensor();
    const Tensor S_t = masks ? batch.masks.select(1, t).contiguous() : Tensor();
    const Prediction p = model.predict(prev, target, S_prev, S_t, batch.intrinsics);
    std::vector<double> depth_ratio(size_t(batch.size), 0.0);  // 0: no depth in that image
    for_each_sample_with_depth(
        batch, p.depth, "evaluate",
        [&](int64_t b, const Tensor& pred, const Tensor& gt, const Tensor& mask) {
          const ImageEval e = final_eval.add(pred, gt, mask);
          if (e.n_valid > 0) depth_ratio[size_t(b)] = e.ratio;
        });
    if (batch.has_poses.defined()) {
      std::vector<bool> has_pose(size_t(batch.size));
      for (int64_t b = 0; b < batch.size; ++b) has_pose[size_t(b)] = batch.has_poses.at({b}) > 0.5f;
      // gt_poses[:, 0] is T_{t->t-1}: frame offsets {-1, 0}.
      pose_eval.add_batch(p.pose_prev, batch.gt_poses.select(1, 0).contiguous(), has_pose,
                          depth_ratio);
    }
    prior_eval.add_batch(batch, p.depth_prior);
    for (int64_t b = 0; b < batch.size; ++b) {
      if (!batch.depth_gt[b].defined()) continue;
      const Tensor S = masks ? S_t.select(0, b) : Tensor();
      baseline_eval.add(evaluate_constant_baseline(batch.depth_gt[b], S, options));
    }
    if (on_batch) on_batch(batch, p);
    done += batch.size;
    if (bar) bar->update(done);
  }
  if (was_training) model.train();
  ModelEvaluation out;
  out.final_depth = final_eval.result();
  out.prior = prior_eval.result();
  out.baseline = baseline_eval.result();
  out.pose = pose_eval.result();
  out.samples = n;
  out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return out;
}

}  // namespace dd::dynamicdepth
