// DynamicDepth, whole: the three networks, one training step's forward and losses, and
// prediction for evaluation and inference (METHOD.md sections 3-7).
//
// One training step on frames {t-1, t, t+1}:
//   poses      T_{t->t-1} = pose(I_{t-1}, I_t) inverted, T_{t->t+1} = pose(I_t, I_{t+1})
//   prior      D^pr = DepthNet(I_t) at scales 0..3
//   DOMD       {I^d, V, O} for t-1 and t+1 from D^pr and the poses (no gradient)
//   multi      D_t = MatchingNet(I_t, lookup = I^d_{t-1}, cost volume with O_{t-1})
//   losses     per scale: L_or (Eq. 9, S1) on the DOMD sources, L_c (Eq. 5-6) into D^pr,
//              ManyDepth's consistency term into D_t, smoothness (Eq. 10); the depth prior's own
//              automasked loss on the plain sources; L = sum of the per-net totals (Eq. 11).
// The losses are step_losses (step_losses.h); training_step runs the networks and DOMD for them.
// Every Table 3 switch of Config changes exactly the step it names.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include "dynamicdepth/config.h"
#include "dynamicdepth/data/sample.h"
#include "dynamicdepth/domd.h"
#include "dynamicdepth/networks.h"
#include "dynamicdepth/step_losses.h"

namespace dd::dynamicdepth {

struct Prediction {
  Tensor depth_prior;               // D^pr [B, 1, H, W]
  Tensor depth;                     // D_t [B, 1, H, W]
  Tensor lookup;                    // I^d_{t-1} (or I_{t-1} without DOMD) [B, 3, H, W]
  Tensor visible, occluded;         // V_{t-1}, O_{t-1} [B, 1, H, W] (zeros without DOMD)
  Tensor argmin_depth, confidence;  // of the cost volume, [B, 1, H/4, W/4]
  Tensor pose_prev;                 // T_{t->t-1} of the pose net [B, 4, 4]
  bool used_domd = false;
};

class DynamicDepthModel : public nn::Module {
 public:
  DynamicDepthModel(const Config& config, Generator& gen);

  // Forward and losses of one training batch (frames at offsets -1, 0, +1). `gen` draws the
  // automasking tie-break noise. Call total.backward() afterwards.
  StepResult training_step(const data::Batch& batch, Phase phase, Generator& gen);

  // Test-time: frames {t-1, t} [B, 3, H, W], masks S_{t-1}, S_t [B, 1, H, W] or undefined (then
  // no DOMD), one camera per sample. No gradient.
  Prediction predict(const Tensor& prev, const Tensor& target, const Tensor& mask_prev,
                     const Tensor& mask_target, const std::vector<geometry::Intrinsics>& cams);

  // Freezes (or unfreezes) the depth prior and the pose net: no gradient, and eval mode so that
  // BatchNorm uses its running statistics.
  void freeze_prior_and_pose(bool frozen);
  bool prior_and_pose_frozen() const { return frozen_; }
  void train(bool on = true) override;

  std::shared_ptr<DepthNet> prior;
  std::shared_ptr<PoseNet> pose;
  std::shared_ptr<MatchingNet> matching;
  Config config;

 private:
  CostVolumeOptions cost_volume_options() const;
  bool frozen_ = false;
};

// The occlusion the training cost volume is given: O_{t-1} [B, 1, H, W] averaged to the
// quarter-scale grid [B, 1, H/4, W/4], and zero for the samples whose lookup is the target itself
// (`static_camera` [B] is 1): those hold no region that t-1 never saw.
Tensor cost_volume_occlusion(const Tensor& occluded, const Tensor& static_camera);

}  // namespace dd::dynamicdepth
