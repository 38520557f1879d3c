#include "dynamicdepth/model.h"

#include "core/autograd.h"
#include "core/ops.h"
#include "dynamicdepth/losses.h"
#include "geometry/camera.h"
#include "geometry/pose.h"

namespace dd::dynamicdepth {
namespace {

// Frame f of [B, F, C, H, W] -> [B, C, H, W].
Tensor frame(const Tensor& frames, int f) {
  return frames.select(1, f).contiguous();
}

// Image pyramid level: bilinear resize to H / 2^s, W / 2^s.
Tensor at_scale(const Tensor& image, int s) {
  if (s == 0) return image;
  return upsample_bilinear2d(image, image.size(2) >> s, image.size(3) >> s, false);
}

// A 0/1 mask at 1/4 scale: the share of each 4x4 block that is set (the cost volume thresholds
// its bilinear samples at 0.5).
Tensor quarter(const Tensor& mask) {
  return avg_pool2d(mask, 4, 4, 0);
}

// Per-sample 0/1 flags [B] -> [B, 1, 1, 1] for broadcasting into maps.
Tensor per_sample(const Tensor& flags) {
  return flags.reshape({flags.size(0), 1, 1, 1});
}

// 1 - x, elementwise: the complement of a 0/1 mask or of per-sample flags.
Tensor one_minus(const Tensor& x) {
  return sub(Tensor::ones(x.shape()), x);
}

// The identity where `zero` is set, else T ([B, 4, 4]).
Tensor zero_poses_to_identity(const Tensor& T, const Tensor& zero) {
  const Tensor keep = one_minus(zero.reshape({T.size(0), 1, 1}));
  const Tensor eye = Tensor::zeros({1, 4, 4});
  for (int i = 0; i < 4; ++i) eye.data()[i * 5] = 1.f;
  return add(mul(T, keep), mul(eye, one_minus(keep)));
}

// The loss terms of scales 1, 2, 3, which the log leaves out (scale 0 stands for them there) but
// the trainer checks, so that a NaN at a coarse scale is named by its own term.
void add_coarse_scale_terms(StepResult& result, const std::string& net,
                            const std::vector<ScaleLoss>& scales) {
  for (size_t s = 1; s < scales.size(); ++s) {
    const std::string at = " (scale " + std::to_string(s) + ")";
    const ScaleLoss& l = scales[s];
    if (l.reprojection.defined())
      result.coarse_terms.emplace_back(net + "/reprojection" + at, l.reprojection);
    if (l.consistency.defined())
      result.coarse_terms.emplace_back(net + "/consistency" + at, l.consistency);
    if (l.smoothness.defined())
      result.coarse_terms.emplace_back(net + "/smoothness" + at, l.smoothness);
  }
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
  const float min_d = float(c.min_depth), max_d = float(c.max_depth);
  const float gamma = float(c.ssim_weight);
  // A warped source's error for a per-pixel minimum, with off_image_masking penalised off-image.
  const auto min_error = [&c](const Tensor& error, const WarpedSource& w) {
    return c.off_image_masking ? off_image_penalised(error, w) : error;
  };
  const auto source_error = [&](const Tensor& target, const WarpedSource& w) {
    return min_error(photometric_error(target, w.image, gamma), w);
  };
  const Tensor I_prev = frame(batch.frames, 0), I_t = frame(batch.frames, 1),
               I_next = frame(batch.frames, 2);
  const Tensor A_prev = frame(batch.frames_aug, 0), A_t = frame(batch.frames_aug, 1),
               A_next = frame(batch.frames_aug, 2);
  const Tensor S_prev = frame(batch.masks, 0), S_t = frame(batch.masks, 1),
               S_next = frame(batch.masks, 2);
  const Tensor& K = batch.K[0];
  const Tensor& inv_K = batch.inv_K[0];
  const bool train_prior = phase != Phase::MultiFrame;
  const bool per_scale = c.photometric_scales == "per_scale";
  // Where scale s's photometric loss is computed: at the input resolution with the disparity
  // upsampled (Monodepth2, the default), or at scale s's own resolution with the images and K of
  // that level (Monodepth v1; the authors' v1_multiscale).
  struct PhotometricScale {
    int level = 0;
    Tensor image(const Tensor& x) const { return at_scale(x, level); }
    Tensor depth(const Tensor& disp, const Tensor& full, float lo, float hi) const {
      return level == 0 ? full : full_resolution_depth(disp, disp.size(2), disp.size(3), lo, hi);
    }
  };
  const auto photometric_scale = [per_scale](int s) { return PhotometricScale{per_scale ? s : 0}; };
  const bool train_multi = phase != Phase::PriorOnly;

  // Poses and the depth prior (without gradient when frozen).
  Tensor T_prev, T_next;
  std::vector<Tensor> disp_prior;
  {
    std::unique_ptr<NoGradGuard> no_grad;
    if (!train_prior) no_grad = std::make_unique<NoGradGuard>();
    T_prev = geometry::pose_vec_to_mat(pose->forward(A_prev, A_t), /*invert=*/true);
    T_next = geometry::pose_vec_to_mat(pose->forward(A_t, A_next), /*invert=*/false);
    disp_prior = prior->forward(A_t);
  }
  std::vector<Tensor> depth_prior(4);
  for (int s = 0; s < 4; ++s)
    depth_prior[s] = full_resolution_depth(disp_prior[s], H, W, min_d, max_d);

  StepResult result;
  std::vector<ScaleLoss> prior_scales(4), multi_scales;

  // The depth prior's own self-supervised loss: min reprojection + automask + smoothness, on the
  // plain (not DOMD-corrected) sources.
  if (train_prior) {
    std::vector<Tensor> identity;
    for (int s = 0; s < 4; ++s) {
      const PhotometricScale ps = photometric_scale(s);
      const Tensor target = ps.image(I_t);
      if (s == 0 || per_scale) {
        identity = {photometric_error(target, ps.image(I_prev), gamma),
                    photometric_error(target, ps.image(I_next), gamma)};
      }
      const Tensor depth = ps.depth(disp_prior[s], depth_prior[s], min_d, max_d);
      const WarpedSource wp = warp_source(ps.image(I_prev), Tensor(), depth, T_prev,
                                          batch.K[ps.level], batch.inv_K[ps.level]);
      const WarpedSource wn = warp_source(ps.image(I_next), Tensor(), depth, T_next,
                                          batch.K[ps.level], batch.inv_K[ps.level]);
      prior_scales[s].reprojection =
          automasked_reprojection_loss({source_error(target, wp), source_error(target, wn)},
                                       identity, gen)
              .loss;
      prior_scales[s].smoothness = smoothness_loss(disp_prior[s], at_scale(I_t, s));
    }
  }

  if (train_multi) {
    // DOMD for t-1 and t+1 from the detached prior and poses (no gradient flows through it).
    DomdResult d_prev, d_next;
    const Tensor zeros = Tensor::zeros(S_t.shape());
    {
      NoGradGuard no_grad;
      const Tensor D = depth_prior[0].detach();
      if (c.domd) {
        d_prev = domd(I_t, I_prev, S_t, S_prev, D, T_prev.detach(), K, inv_K);
        d_next = domd(I_t, I_next, S_t, S_next, D, T_next.detach(), K, inv_K);
      } else {
        d_prev = {I_prev, zeros, zeros};
        d_next = {I_next, zeros, zeros};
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
        lookup = d_prev.image;
      } else {
        lookup = domd(A_t, A_prev, S_t, S_prev, depth_prior[0].detach(), T_prev.detach(), K, inv_K)
                     .image;
      }
      const Tensor stat = per_sample(batch.static_camera);
      lookup = add(mul(A_t, stat), mul(lookup, one_minus(stat)));
    }
    std::vector<bool> use_cv(batch.size);
    for (int64_t b = 0; b < batch.size; ++b) use_cv[b] = batch.zero_pose.data()[b] == 0.f;
    const Tensor T_cv = zero_poses_to_identity(T_prev.detach(), batch.zero_pose);
    const Tensor O_q = c.occlusion_aware_cv && c.domd ? quarter(d_prev.occluded) : Tensor();
    MatchingNet::Output mf = matching->forward(A_t, lookup, batch.K[2], batch.inv_K[2], T_cv, O_q,
                                               use_cv, cost_volume_options());

    // Samples with a cost-volume augmentation drop the terms that depend on the cost volume.
    const Tensor augmented = per_sample(maximum(batch.static_camera, batch.zero_pose));
    const Tensor not_augmented = one_minus(augmented);
    Tensor cv_depth_full, confidence_full;
    {
      NoGradGuard no_grad;
      // The cost volume lives at 1/4 scale (MatchingEncoder).
      cv_depth_full = upsample_nearest2d(mf.cost_volume.argmin_depth, 4);
      confidence_full = upsample_nearest2d(mf.cost_volume.confidence, 4);
    }
    std::vector<Tensor> identity;
    multi_scales.resize(4);
    for (int s = 0; s < 4; ++s) {
      const Tensor depth = full_resolution_depth(mf.disparities[s], H, W, min_d, max_d);
      if (s == 0) result.depth = depth.detach();
      const PhotometricScale ps = photometric_scale(s);
      const Tensor target = ps.image(I_t);
      if (!c.loss_switching && (s == 0 || per_scale)) {
        identity = {photometric_error(target, ps.image(I_prev), gamma),
                    photometric_error(target, ps.image(I_next), gamma)};
      }
      const Tensor depth_ps = ps.depth(mf.disparities[s], depth, min_d, max_d);
      // The poses are detached here: the pose net learns from the depth prior's loss only. With
      // the multi-frame loss's gradient too, training from scratch collapsed to a constant depth
      // within 40 steps (both nets' smoothness terms went to 0; measured at 192x64, lr 1e-4),
      // and it did not with this detach (docs/METHOD_NOTES.md).
      const Tensor& K_ps = batch.K[ps.level];
      const Tensor& inv_K_ps = batch.inv_K[ps.level];
      WarpedSource wp =
          warp_source(ps.image(d_prev.image), c.domd ? ps.image(d_prev.occluded) : Tensor(),
                      depth_ps, T_prev.detach(), K_ps, inv_K_ps);
      WarpedSource wn =
          warp_source(ps.image(d_next.image), c.domd ? ps.image(d_next.occluded) : Tensor(),
                      depth_ps, T_next.detach(), K_ps, inv_K_ps);
      if (c.off_image_masking) {  // Eq. S1 and M_a then treat an off-image sample as occluded
        wp = off_image_as_occluded(wp);
        wn = off_image_as_occluded(wn);
      }
      const Tensor eo_prev = c.loss_masking ? occlusion_masked_error(target, wp, gamma)
                                            : photometric_error(target, wp.image, gamma);
      const Tensor eo_next = c.loss_masking ? occlusion_masked_error(target, wn, gamma)
                                            : photometric_error(target, wn.image, gamma);
      // ManyDepth's reliable pixels: the cost volume's argmin agrees with D^pr, and the sample
      // has no cost-volume augmentation. multi_reprojection restricts D_t's photometric loss to
      // them ("reliable"), or to them and the augmented samples ("consistent").
      Tensor reliable, where_reliable;
      if (c.manydepth_consistency) {
        NoGradGuard no_grad;
        Tensor consistent =
            consistency_mask(cv_depth_full, depth_prior[s].detach(), confidence_full);
        // With DOMD the cost volume on S_t is matched against I^d, which D^pr painted, so its
        // argmin agrees with D^pr there by construction and ManyDepth's check never finds those
        // pixels unreliable; consistency_on_dynamic counts them as unreliable.
        if (c.consistency_on_dynamic) consistent = mul(consistent, one_minus(S_t));
        reliable = mul(consistent, not_augmented);
        if (c.multi_reprojection == "reliable") where_reliable = reliable;
        if (c.multi_reprojection == "consistent") where_reliable = maximum(consistent, augmented);
      }
      if (c.loss_switching) {
        multi_scales[s].reprojection =
            occlusion_switched_loss(eo_prev, wp.occluded, eo_next, wn.occluded, where_reliable)
                .loss;
      } else {
        const AutomaskedLoss a = automasked_reprojection_loss(
            {min_error(eo_prev, wp), min_error(eo_next, wn)}, identity, gen);
        if (where_reliable.defined()) {
          const Tensor kept = mul(a.kept, where_reliable);
          multi_scales[s].reprojection = sum(a.per_pixel * kept) / (sum(kept) + 1e-7f);
        } else {
          multi_scales[s].reprojection = a.loss;
        }
      }
      Tensor consistency;
      if (c.manydepth_consistency) {
        consistency = manydepth_consistency_loss(depth, depth_prior[s], reliable);
        if (s == 0) result.terms.emplace_back("multi/manydepth_consistency", consistency);
      }
      if (c.cycle_consistency && train_prior) {
        const Tensor l_c = cycle_consistency_loss(depth, depth_prior[s], mul(S_t, not_augmented));
        if (s == 0) result.terms.emplace_back("multi/cycle", l_c);
        consistency = consistency.defined() ? add(consistency, l_c) : l_c;
      }
      multi_scales[s].consistency = consistency;
      multi_scales[s].smoothness = smoothness_loss(mf.disparities[s], at_scale(I_t, s));
    }
    Tensor multi_total = total_loss(multi_scales, float(c.smoothness_weight));
    result.terms.emplace_back("multi/reprojection", multi_scales[0].reprojection);
    if (multi_scales[0].consistency.defined()) {  // the sum of the two above
      result.terms.emplace_back("multi/consistency", multi_scales[0].consistency);
    }
    add_coarse_scale_terms(result, "multi", multi_scales);
    result.terms.emplace_back("multi/smoothness", multi_scales[0].smoothness);
    result.terms.emplace_back("multi/total", multi_total);
    result.total = multi_total;
  }
  if (train_prior) {
    Tensor prior_total = total_loss(prior_scales, float(c.smoothness_weight));
    add_coarse_scale_terms(result, "prior", prior_scales);
    result.terms.emplace_back("prior/reprojection", prior_scales[0].reprojection);
    result.terms.emplace_back("prior/smoothness", prior_scales[0].smoothness);
    result.terms.emplace_back("prior/total", prior_total);
    result.total = result.total.defined() ? add(result.total, prior_total) : prior_total;
  }
  result.terms.emplace_back("total", result.total);
  result.depth_prior = depth_prior[0].detach();
  if (!result.depth.defined()) result.depth = result.depth_prior;
  return result;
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
