// Evaluation of a model over a data set (METHOD.md section 8): D_t, D^pr and the median-scaled
// constant-depth baseline on every sample with ground truth, over all valid pixels and over the
// dynamic objects.
#pragma once

#include <functional>
#include <memory>

#include "dynamicdepth/data/dataset.h"
#include "dynamicdepth/metrics.h"
#include "dynamicdepth/model.h"
#include "dynamicdepth/pose_metrics.h"

namespace dd::dynamicdepth {

// The evaluation protocol of a data set (METHOD.md section 8): "kitti" the Garg crop, "cityscapes"
// the 416x128-equivalent region, anything else ("synth", "none") every pixel with depth; all capped
// at 80 m.
EvalOptions eval_protocol(const std::string& dataset);

struct ModelEvaluation {
  EvalResult final_depth, prior, baseline;
  // The pose net's T_{t->t-1} against the samples' ground-truth poses (pose_metrics.h), with
  // D_t's depth ratio per image; pairs == 0 when the data set has no poses.
  PoseResult pose;
  int64_t samples = 0;
  double seconds = 0;
};

// Samples 0 .. min(size, max_samples) - 1 of `dataset` (frames at offsets {-1, 0}, with depth),
// in batches of `batch_size`. `on_batch` (optional) sees each batch with its prediction, e.g. to
// draw panels. The model is put in eval mode and restored afterwards.
ModelEvaluation evaluate_model(
    DynamicDepthModel& model, const data::Dataset& dataset, const EvalOptions& options,
    int64_t max_samples, int64_t batch_size = 4, bool progress = false,
    const std::function<void(const data::Batch&, const Prediction&)>& on_batch = {});

}  // namespace dd::dynamicdepth
