#include "dynamicdepth/model.h"

#include "core/autograd.h"
#include "core/ops.h"
#include "dynamicdepth/batch_views.h"
#include "dynamicdepth/losses.h"
#include "geometry/camera.h"
#include "geometry/pose.h"

namespace dd::dynamicdepth {
namespace {

// A 0/1 mask at 1/4 scale: the share of each 4x4 block that is set (the cost volume thresholds
// its bilinear samples at 0.5).
Tensor quarter(const Tensor& mask) {
  return avg_pool2d(mask, 4, 4, 0);
}

// The identity where `zero` is set, else T ([B, 4, 4]).
Tensor zero_poses_to_identity(const Tensor& T, const Tensor& zero) {
  const Tensor keep = one_minus(zero.reshape({T.size(0), 1, 1}));
  const Tensor eye = Tensor::zeros({1, 4, 4});
  for (int i = 0; i < 4; ++i) eye.data()[i * 5] = 1.f;
  return add(mul(T, keep), mul(eye, one_minus(keep)));
}

}  // namespace

DynamicDepthModel::DynamicDepthModel(const Config& cfg, Generator& gen) : config(cfg) {
  const NetworkWidths widths{cfg.encoder_width, cfg.decoder_width, cfg.pose_width};
  prior = register_module("prior", std::make_shared<DepthNet>(gen, widths));
  pose = register_module("pose", std::make_shared<PoseNet>(gen, widths));
  matching = register_module(
      "matching",
      std::make_shared<MatchingNet>(
          cfg.num_depth_bins,
          AdaptiveBins{cfg.min_depth_bin, cfg.max_depth_bin,
                       cfg.depth_binning == "inverse" ? BinSpacing::kInverse : BinSpacing::kLinear},
          gen, widths));
  if (cfg.initial_depth > 0) {
    // The sigmoid output s with 1 / (1/max + (1/min - 1/max) s) = initial_depth (METHOD.md 2).
    const double s =
        (1 / cfg.initial_depth - 1 / cfg.max_depth) / (1 / cfg.min_depth - 1 / cfg.max_depth);
    prior->depth->set_initial_disparity(static_cast<float>(s));
    matching->depth->set_initial_disparity(static_cast<float>(s));
  }
  if (cfg.initial_forward_motion > 0) pose->set_initial_forward_motion(cfg.initial_forward_motion);
  if (cfg.zero_init_residual) {
    prior->encoder->zero_init_residual();
    pose->encoder->zero_init_residual();
    matching->encoder->zero_init_residual();
  }
}

CostVolumeOptions DynamicDepthModel::cost_volume_options() const {
  CostVolumeOptions o;
  o.radius = static_cast<int>(config.occlusion_radius);
  o.target_border = config.matching_mask == "manydepth" ? 2 : 0;
  o.fill = config.occluded_voxels == "feature_max" ? OcclusionFill::FeatureMax
                                                   : OcclusionFill::NeighbourCost;
  return o;
}

void DynamicDepthModel::freeze_prior_and_pose(bool frozen) {
  frozen_ = frozen;
  prior->set_requires_grad(!frozen);
  pose->set_requires_grad(!frozen);
  if (frozen) {
    prior->zero_grad();
    pose->zero_grad();
  }
  prior->train(is_training() && !frozen);
  pose->train(is_training() && !frozen);
}

void DynamicDepthModel::train(bool on) {
  nn::Module::train(on);
  if (frozen_) {
    prior->train(false);
    pose->train(false);
  }
}

StepResult DynamicDepthModel::training_step(const data::Batch& batch, Phase phase, Generator& gen) {
  DD_CHECK(batch.offsets == std::vector<int>({-1, 0, 1}),
           "training_step: a training batch needs frames at offsets -1, 0, +1");
  const Config& c = config;
  const int64_t H = batch.frames.size(3), W = batch.frames.size(4);
  // The networks see the colour-jittered frames; DOMD and the losses the plain ones.
  const Tensor I_prev = frame(batch.frames, 0), I_t = frame(batch.frames, 1),
               I_next = frame(batch.frames, 2);
  const Tensor A_prev = frame(batch.frames_aug, 0), A_t = frame(batch.frames_aug, 1),
               A_next = frame(batch.frames_aug, 2);
  const Tensor S_prev = frame(batch.masks, 0), S_t = frame(batch.masks, 1),
               S_next = frame(batch.masks, 2);
  const Tensor& K = batch.K[0];
  const Tensor& inv_K = batch.inv_K[0];
  const bool train_prior = phase != Phase::MultiFrame;
  const bool train_multi = phase != Phase::PriorOnly;

  // Poses and the depth prior (without gradient when frozen).
  NetworkOutputs out;
  {
    std::unique_ptr<NoGradGuard> no_grad;
    if (!train_prior) no_grad = std::make_unique<NoGradGuard>();
    out.T_prev = geometry::pose_vec_to_mat(pose->forward(A_prev, A_t), /*invert=*/true);
    out.T_next = geometry::pose_vec_to_mat(pose->forward(A_t, A_next), /*invert=*/false);
    out.disp_prior = prior->forward(A_t);
  }

  if (train_multi) {
    // DOMD for t-1 and t+1 from the detached prior and poses (no gradient flows through it).
    Tensor D;  // D^pr [B, 1, H, W]
    {
      NoGradGuard no_grad;
      D = full_resolution_depth(out.disp_prior[0], H, W, float(c.min_depth), float(c.max_depth));
      if (c.domd) {
        out.domd_prev = domd(I_t, I_prev, S_t, S_prev, D, out.T_prev.detach(), K, inv_K);
        out.domd_next = domd(I_t, I_next, S_t, S_next, D, out.T_next.detach(), K, inv_K);
      } else {
        const Tensor zeros = Tensor::zeros(S_t.shape());
        out.domd_prev = {I_prev, zeros, zeros};
        out.domd_next = {I_next, zeros, zeros};
      }
    }
    // The lookup the network sees: the jittered I^d_{t-1}, or the target itself under the
    // static-camera augmentation; zero-pose samples get no cost volume.
    Tensor lookup;
    {
      NoGradGuard no_grad;
      // Without colour jitter in the batch the jittered frames are the plain ones, and so is
      // their DOMD image: reuse it rather than splatting twice.
      const bool jittered = sum(batch.colour_jittered).item() > 0.f;
      if (!c.domd) {
        lookup = A_prev;
      } else if (!jittered) {
        lookup = out.domd_prev.image;
      } else {
        lookup = domd(A_t, A_prev, S_t, S_prev, D, out.T_prev.detach(), K, inv_K).image;
      }
      const Tensor stat = per_sample(batch.static_camera);
      lookup = add(mul(A_t, stat), mul(lookup, one_minus(stat)));
    }
    std::vector<bool> use_cv(batch.size);
    for (int64_t b = 0; b < batch.size; ++b) use_cv[b] = batch.zero_pose.data()[b] == 0.f;
    const Tensor T_cv = zero_poses_to_identity(out.T_prev.detach(), batch.zero_pose);
    const Tensor O_q = c.occlusion_aware_cv && c.domd
                           ? cost_volume_occlusion(out.domd_prev.occluded, batch.static_camera)
                           : Tensor();
    MatchingNet::Output mf = matching->forward(A_t, lookup, batch.K[2], batch.inv_K[2], T_cv, O_q,
                                               use_cv, cost_volume_options());
    out.disp_multi = mf.disparities;
    out.cv_argmin_depth = mf.cost_volume.argmin_depth;
    out.cv_confidence = mf.cost_volume.confidence;
  }
  return step_losses(c, batch, out, phase, gen);
}

Tensor cost_volume_occlusion(const Tensor& occluded, const Tensor& static_camera) {
  NoGradGuard no_grad;
  DD_CHECK(
      occluded.dim() == 4 && static_camera.dim() == 1 && static_camera.size(0) == occluded.size(0),
      "cost_volume_occlusion: O must be [B, 1, H, W] and static_camera [B], got ",
      occluded.shape_str(), " and ", static_camera.shape_str());
  return mul(quarter(occluded), one_minus(per_sample(static_camera)));
}

Prediction DynamicDepthModel::predict(const Tensor& prev, const Tensor& target,
                                      const Tensor& mask_prev, const Tensor& mask_target,
                                      const std::vector<geometry::Intrinsics>& cams) {
  NoGradGuard no_grad;
  const int64_t B = target.size(0), H = target.size(2), W = target.size(3);
  DD_CHECK(prev.shape() == target.shape(), "predict: frames t-1 ", prev.shape_str(), " and t ",
           target.shape_str(), " differ");
  DD_CHECK(static_cast<int64_t>(cams.size()) == B, "predict: ", cams.size(),
           " cameras for a batch of ", B);
  const Tensor K = geometry::K_batch(cams, W, H), inv_K = geometry::inv_K_batch(cams, W, H);
  Prediction p;
  const Tensor T_prev = geometry::pose_vec_to_mat(pose->forward(prev, target), true);
  const std::vector<Tensor> disp_prior = prior->forward(target);
  p.depth_prior =
      full_resolution_depth(disp_prior[0], H, W, float(config.min_depth), float(config.max_depth));
  const Tensor zeros = Tensor::zeros({B, 1, H, W});
  p.lookup = prev;
  p.visible = zeros;
  p.occluded = zeros;
  if (config.domd && mask_prev.defined() && mask_target.defined()) {
    DomdResult d = domd(target, prev, mask_target, mask_prev, p.depth_prior, T_prev, K, inv_K);
    p.lookup = d.image;
    p.visible = d.visible;
    p.occluded = d.occluded;
    p.used_domd = true;
  }
  const Tensor O_q = config.occlusion_aware_cv && p.used_domd ? quarter(p.occluded) : Tensor();
  MatchingNet::Output mf = matching->forward(target, p.lookup, geometry::K_batch(cams, W, H, 2),
                                             geometry::inv_K_batch(cams, W, H, 2), T_prev, O_q,
                                             std::vector<bool>(B, true), cost_volume_options());
  p.depth = full_resolution_depth(mf.disparities[0], H, W, float(config.min_depth),
                                  float(config.max_depth));
  p.argmin_depth = mf.cost_volume.argmin_depth;
  p.confidence = mf.cost_volume.confidence;
  p.pose_prev = T_prev;
  return p;
}

}  // namespace dd::dynamicdepth
