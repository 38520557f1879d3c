#include "dynamicdepth/step_losses.h"

#include "core/autograd.h"
#include "core/ops.h"
#include "dynamicdepth/batch_views.h"
#include "dynamicdepth/cost_volume.h"
#include "dynamicdepth/losses.h"

namespace dd::dynamicdepth {
namespace {

// Image pyramid level: bilinear resize to H / 2^s, W / 2^s.
Tensor at_scale(const Tensor& image, int s) {
  if (s == 0) return image;
  return upsample_bilinear2d(image, image.size(2) >> s, image.size(3) >> s, false);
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

// What both nets' losses read of the batch.
struct LossContext {
  const Config& c;
  const data::Batch& batch;
  Tensor I_prev, I_t, I_next, S_t;  // the plain frames [B, 3, H, W] and S_t [B, 1, H, W]
  int64_t H, W;
  float min_d, max_d, gamma, automask_noise;
  bool per_scale;

  PhotometricScale photometric_scale(int s) const { return PhotometricScale{per_scale ? s : 0}; }
  // A warped source's error for a per-pixel minimum, with off_image_masking penalised off-image.
  Tensor min_error(const Tensor& error, const WarpedSource& w) const {
    return c.off_image_masking ? off_image_penalised(error, w) : error;
  }
  Tensor source_error(const Tensor& target, const WarpedSource& w) const {
    return min_error(photometric_error(target, w.image, gamma), w);
  }
  // E_p of the target against the unwarped sources, for automasking at that scale.
  std::vector<Tensor> identity_errors(const PhotometricScale& ps, const Tensor& target) const {
    return {photometric_error(target, ps.image(I_prev), gamma),
            photometric_error(target, ps.image(I_next), gamma)};
  }
};

// The depth prior's own self-supervised loss at scales 0..3: min reprojection + automask +
// smoothness, on the plain (not DOMD-corrected) sources.
std::vector<ScaleLoss> prior_scale_losses(const LossContext& x, const NetworkOutputs& out,
                                          const std::vector<Tensor>& depth_prior, Generator& gen) {
  std::vector<ScaleLoss> scales(4);
  std::vector<Tensor> identity;
  for (int s = 0; s < 4; ++s) {
    const PhotometricScale ps = x.photometric_scale(s);
    const Tensor target = ps.image(x.I_t);
    if (s == 0 || x.per_scale) identity = x.identity_errors(ps, target);
    const Tensor depth = ps.depth(out.disp_prior[s], depth_prior[s], x.min_d, x.max_d);
    const Tensor& K = x.batch.K[ps.level];
    const Tensor& inv_K = x.batch.inv_K[ps.level];
    const WarpedSource wp = warp_source(ps.image(x.I_prev), Tensor(), depth, out.T_prev, K, inv_K);
    const WarpedSource wn = warp_source(ps.image(x.I_next), Tensor(), depth, out.T_next, K, inv_K);
    scales[s].reprojection =
        automasked_reprojection_loss({x.source_error(target, wp), x.source_error(target, wn)},
                                     identity, gen, x.automask_noise)
            .loss;
    scales[s].smoothness = smoothness_loss(out.disp_prior[s], at_scale(x.I_t, s));
  }
  return scales;
}

// The multi-frame net's loss at scales 0..3 (Eq. 9, S1, 5-6, ManyDepth's consistency term, Eq.
// 10). Sets result.depth and the scale-0 consistency terms of result.terms.
std::vector<ScaleLoss> multi_scale_losses(const LossContext& x, const NetworkOutputs& out,
                                          const std::vector<Tensor>& depth_prior, bool train_prior,
                                          Generator& gen, StepResult& result) {
  const Config& c = x.c;
  const data::Batch& batch = x.batch;
  const DomdResult& d_prev = out.domd_prev;
  const DomdResult& d_next = out.domd_next;
  // Samples with a cost-volume augmentation drop the terms that depend on the cost volume.
  const Tensor augmented = per_sample(maximum(batch.static_camera, batch.zero_pose));
  const Tensor not_augmented = one_minus(augmented);
  Tensor cv_depth_full, confidence_full;
  {
    NoGradGuard no_grad;
    // The cost volume lives at 1/4 scale (MatchingEncoder).
    cv_depth_full = upsample_nearest2d(out.cv_argmin_depth, 4);
    confidence_full = upsample_nearest2d(out.cv_confidence, 4);
  }
  std::vector<Tensor> identity;
  std::vector<ScaleLoss> scales(4);
  for (int s = 0; s < 4; ++s) {
    const Tensor depth = full_resolution_depth(out.disp_multi[s], x.H, x.W, x.min_d, x.max_d);
    if (s == 0) result.depth = depth.detach();
    const PhotometricScale ps = x.photometric_scale(s);
    const Tensor target = ps.image(x.I_t);
    if (!c.loss_switching && (s == 0 || x.per_scale)) identity = x.identity_errors(ps, target);
    const Tensor depth_ps = ps.depth(out.disp_multi[s], depth, x.min_d, x.max_d);
    // The poses are detached here: the pose net learns from the depth prior's loss only. With
    // the multi-frame loss's gradient too, training from scratch collapsed to a constant depth
    // within 40 steps (both nets' smoothness terms went to 0; measured at 192x64, lr 1e-4),
    // and it did not with this detach (docs/METHOD_NOTES.md).
    const Tensor& K_ps = batch.K[ps.level];
    const Tensor& inv_K_ps = batch.inv_K[ps.level];
    WarpedSource wp =
        warp_source(ps.image(d_prev.image), c.domd ? ps.image(d_prev.occluded) : Tensor(), depth_ps,
                    out.T_prev.detach(), K_ps, inv_K_ps);
    WarpedSource wn =
        warp_source(ps.image(d_next.image), c.domd ? ps.image(d_next.occluded) : Tensor(), depth_ps,
                    out.T_next.detach(), K_ps, inv_K_ps);
    if (c.off_image_masking) {  // Eq. S1 and M_a then treat an off-image sample as occluded
      wp = off_image_as_occluded(wp);
      wn = off_image_as_occluded(wn);
    }
    const Tensor eo_prev = c.loss_masking ? occlusion_masked_error(target, wp, x.gamma)
                                          : photometric_error(target, wp.image, x.gamma);
    const Tensor eo_next = c.loss_masking ? occlusion_masked_error(target, wn, x.gamma)
                                          : photometric_error(target, wn.image, x.gamma);
    // ManyDepth's reliable pixels: the cost volume's argmin agrees with D^pr, and the sample
    // has no cost-volume augmentation. multi_reprojection restricts D_t's photometric loss to
    // them ("reliable"), or to them and the augmented samples ("consistent").
    Tensor reliable, where_reliable;
    if (c.manydepth_consistency) {
      NoGradGuard no_grad;
      // ManyDepth's compute_matching_mask judges every scale against the finest D^pr.
      const Tensor& judge = c.matching_mask == "manydepth" ? depth_prior[0] : depth_prior[s];
      Tensor consistent = consistency_mask(cv_depth_full, judge.detach(), confidence_full);
      // With DOMD the cost volume on S_t is matched against I^d, which D^pr painted, so its
      // argmin agrees with D^pr there by construction and ManyDepth's check never finds those
      // pixels unreliable; consistency_on_dynamic counts them as unreliable.
      if (c.consistency_on_dynamic) consistent = mul(consistent, one_minus(x.S_t));
      reliable = mul(consistent, not_augmented);
      if (c.multi_reprojection == "reliable") where_reliable = reliable;
      if (c.multi_reprojection == "consistent") where_reliable = maximum(consistent, augmented);
    }
    if (c.loss_switching) {
      scales[s].reprojection =
          occlusion_switched_loss(eo_prev, wp.occluded, eo_next, wn.occluded, where_reliable).loss;
    } else {
      const AutomaskedLoss a = automasked_reprojection_loss(
          {x.min_error(eo_prev, wp), x.min_error(eo_next, wn)}, identity, gen, x.automask_noise);
      if (where_reliable.defined()) {
        const Tensor kept = mul(a.kept, where_reliable);
        scales[s].reprojection = sum(a.per_pixel * kept) / (sum(kept) + 1e-7f);
      } else {
        scales[s].reprojection = a.loss;
      }
    }
    Tensor consistency;
    if (c.manydepth_consistency) {
      consistency = manydepth_consistency_loss(depth, depth_prior[s], reliable);
      if (s == 0) result.terms.emplace_back("multi/manydepth_consistency", consistency);
    }
    if (c.cycle_consistency && train_prior) {
      const Tensor l_c = cycle_consistency_loss(depth, depth_prior[s], mul(x.S_t, not_augmented));
      if (s == 0) result.terms.emplace_back("multi/cycle", l_c);
      consistency = consistency.defined() ? add(consistency, l_c) : l_c;
    }
    scales[s].consistency = consistency;
    scales[s].smoothness = smoothness_loss(out.disp_multi[s], at_scale(x.I_t, s));
  }
  return scales;
}

}  // namespace

StepResult step_losses(const Config& c, const data::Batch& batch, const NetworkOutputs& out,
                       Phase phase, Generator& gen, float automask_noise) {
  const bool train_prior = phase != Phase::MultiFrame;
  const bool train_multi = phase != Phase::PriorOnly;
  DD_CHECK(out.disp_prior.size() == 4, "step_losses: ", out.disp_prior.size(),
           " scales of the depth prior's disparity, not 4");
  DD_CHECK(!train_multi || out.disp_multi.size() == 4, "step_losses: ", out.disp_multi.size(),
           " scales of the multi-frame disparity, not 4");
  const LossContext x{c,
                      batch,
                      frame(batch.frames, 0),
                      frame(batch.frames, 1),
                      frame(batch.frames, 2),
                      frame(batch.masks, 1),
                      batch.frames.size(3),
                      batch.frames.size(4),
                      float(c.min_depth),
                      float(c.max_depth),
                      float(c.ssim_weight),
                      automask_noise,
                      c.photometric_scales == "per_scale"};
  std::vector<Tensor> depth_prior(4);
  for (int s = 0; s < 4; ++s)
    depth_prior[s] = full_resolution_depth(out.disp_prior[s], x.H, x.W, x.min_d, x.max_d);

  StepResult result;
  std::vector<ScaleLoss> prior_scales;
  if (train_prior) prior_scales = prior_scale_losses(x, out, depth_prior, gen);
  if (train_multi) {
    const std::vector<ScaleLoss> multi_scales =
        multi_scale_losses(x, out, depth_prior, train_prior, gen, result);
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

}  // namespace dd::dynamicdepth
