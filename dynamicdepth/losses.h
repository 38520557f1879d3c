// The training losses of DynamicDepth (METHOD.md section 6), each a plain function of engine
// tensors, differentiable through the engine's ops. Equation numbers are the paper's; docs/
// EQUATIONS.md maps each to its function and test.
//
// Conventions: images [B, 3, H, W] in [0, 1]; per-pixel maps [B, 1, H, W]; masks are 0/1 floats
// without gradient; depths are metric-like depths (after disp_to_depth), not disparities.
// What the caller does: picks the scales, builds the transforms, detaches what the method says
// (the pose for the multi-frame loss), and weights the terms (total_loss).
#pragma once

#include <vector>

#include "core/tensor.h"

namespace dd::dynamicdepth {

// ---- photometric (Eq. 8, 9, S1) ----

// Eq. 8: E_p[a, b] = gamma * clamp((1 - SSIM(a, b)) / 2, 0, 1) + (1 - gamma) * |a - b|, both
// averaged over channels. a, b [B, C, H, W] -> [B, 1, H, W].
Tensor photometric_error(const Tensor& a, const Tensor& b, float gamma = 0.85f);

// A decoder's sigmoid disparity at any scale [B, 1, h, w] -> depth [B, 1, H, W] at full
// resolution: bilinear upsampling (align_corners=False, Monodepth2's F.interpolate), then
// geometry::disp_to_depth.
Tensor full_resolution_depth(const Tensor& disp, int64_t height, int64_t width,
                             float min_depth = 0.1f, float max_depth = 100.f);

struct WarpedSource {
  Tensor image;     // I_{t'->t} [B, C, H, W]: the source sampled at the target's projection
  Tensor occluded;  // [B, 1, H, W], 0/1: the target pixel lands on O_{t'} (sample > 0.5)
  Tensor grid;      // [B, H, W, 2]: where each target pixel was sampled (align_corners=True)
};
// source (I^d_{t'}) [B, C, H, W], occlusion (O_{t'}) [B, 1, H, W] or undefined (nothing occluded),
// depth_t [B, 1, H, W], T_{t->t'}, K, inv_K [B, 4, 4] -> the warped source and its occlusion.
// Both are sampled with the same grid and border padding, so `occluded` says whether the colour
// that was actually fetched came from O (an off-image sample fetches the border pixel, and is
// occluded exactly when that pixel is).
WarpedSource warp_source(const Tensor& source, const Tensor& occlusion, const Tensor& depth_t,
                         const Tensor& T_ts, const Tensor& K, const Tensor& inv_K);

// Off-image masking (the config's off_image_masking; not in METHOD.md, off by default): a target
// pixel whose sample falls off the source image counts as not visible in that source, as if it
// landed on O. For Eq. S1 and M_a: `occluded` becomes occluded or off_image. For a per-pixel
// minimum (automasking): the error there is raised by 1e3, above any real error (Eq. 8 is at most
// 1), so the minimum takes the other source and the automask drops a pixel off both images.
// off_image: grid [B, H, W, 2] (align_corners=True) -> [B, 1, H, W], 0/1: the sample falls
// outside the source image's area (more than half a pixel past the outer pixel centres).
Tensor off_image(const Tensor& grid);
WarpedSource off_image_as_occluded(const WarpedSource& source);
Tensor off_image_penalised(const Tensor& error, const WarpedSource& source);

// M_a (Eq. 9): a NEW image, target [B, C, H, W] with the pixels where occluded [B, 1, H, W] is
// set painted black. The target itself is never modified (the authors' code zeroes it in place,
// so the black-outs of t-1 and t+1 accumulate).
Tensor mask_occluded(const Tensor& target, const Tensor& occluded);

// Eq. 9: EO_{t'} = E_p[M_a(I_t), I_{t'->t}] -> [B, 1, H, W].
Tensor occlusion_masked_error(const Tensor& target, const WarpedSource& source,
                              float gamma = 0.85f);

struct SwitchedLoss {
  Tensor loss;       // scalar L_or
  Tensor per_pixel;  // E_or [B, 1, H, W]
  Tensor counted;    // [B, 1, H, W], 0/1: the pixels in the denominator
};
// Eq. S1, per target pixel: visible in both -> min(EO_{t-1}, EO_{t+1}); visible in one -> that
// one's EO; visible in neither -> 0. L_or = sum_i E_or^i / |I_t - (O_{t-1} and O_{t+1})|, over the
// whole batch. eo_* [B, 1, H, W]; occ_* [B, 1, H, W] 0/1 (WarpedSource::occluded). `mask` (0/1,
// [B, 1, H, W], optional) further restricts numerator and denominator, e.g. to ManyDepth's
// reliable-cost-volume pixels. An empty denominator gives 0.
SwitchedLoss occlusion_switched_loss(const Tensor& eo_prev, const Tensor& occ_prev,
                                     const Tensor& eo_next, const Tensor& occ_next,
                                     const Tensor& mask = Tensor());

// ---- automasking (Monodepth2), for the depth prior's own loss ----

struct AutomaskedLoss {
  Tensor loss;       // scalar: mean of the kept per-pixel minimum reprojection error
  Tensor per_pixel;  // [B, 1, H, W]: min over the warped sources' errors
  Tensor kept;       // [B, 1, H, W], 0/1: the warped minimum beat the identity minimum
};
// reprojection: E_p[I_t, I_{t'->t}] per source, identity: E_p[I_t, I_{t'}] (unwarped) per source,
// each [B, 1, H, W]. Per pixel: r = min over reprojection, i = min over identity + 1e-5 * randn
// (gen: Monodepth2's tie breaker, reproducible); kept where r <= i (ManyDepth's argmin over
// [r, i] keeps r on ties); loss = sum(r * kept) / (sum(kept) + 1e-7), ManyDepth's form. An empty
// identity list keeps every pixel.
AutomaskedLoss automasked_reprojection_loss(const std::vector<Tensor>& reprojection,
                                            const std::vector<Tensor>& identity, Generator& gen,
                                            float noise_std = 1e-5f);

// ---- depth consistency (Eq. 5-6, and ManyDepth's term) ----

// A (Eq. 5) = { i : |a - b| / min(a, b) > 1 } as a 0/1 map; a, b [B, 1, H, W] > 0.
Tensor inconsistent_pixels(const Tensor& depth_a, const Tensor& depth_b);

enum class CycleRegion {
  Intersection,  // A and S: the dynamic pixels where the two depths disagree (default)
  Union,         // A or S
};
// Eq. 6: L_c = mean over the region of |D_t - D^pr|, D_t detached, so the gradient goes only into
// D^pr (the multi-frame depth supervises the depth prior). depth_mf (D_t), depth_prior (D^pr),
// dynamic (S, 0/1) [B, 1, H, W] -> scalar; 0 when the region is empty.
// "Mean over A and S" (METHOD.md) is read as A and S by default; Union is the other reading.
Tensor cycle_consistency_loss(const Tensor& depth_mf, const Tensor& depth_prior,
                              const Tensor& dynamic,
                              CycleRegion region = CycleRegion::Intersection);

// ManyDepth's consistency loss, the opposite direction: D_t pulled towards a detached D^pr where
// the cost volume is unreliable: mean over ALL pixels of |D_t - D^pr| * (1 - reliable) (ManyDepth
// takes .mean(), not a masked mean). reliable [B, 1, H, W] 0/1 -> scalar; gradient only into D_t.
// `reliable` is ManyDepth's reprojection mask: consistency_mask (dynamicdepth/cost_volume.h: the
// argmin depth and the prior within a factor 2, times the confidence), upsampled nearest to the
// loss's resolution, times 1 - augmented.
Tensor manydepth_consistency_loss(const Tensor& depth_mf, const Tensor& depth_prior,
                                  const Tensor& reliable);

// ---- smoothness (Eq. 10) ----

// mean |dx d*| exp(-|dx I|) + mean |dy d*| exp(-|dy I|), d* = d / (mean_{H,W} d + 1e-7) per sample,
// |dx I| averaged over channels. disp [B, 1, h, w], image [B, C, h, w] (the target at that scale)
// -> scalar. Unweighted: the caller (total_loss) applies 1e-3 / 2^s.
Tensor smoothness_loss(const Tensor& disp, const Tensor& image);

// ---- total (Eq. 11) ----

struct ScaleLoss {      // scalars; an undefined term is left out
  Tensor reprojection;  // L_or (multi-frame) or the automasked loss (depth prior)
  Tensor consistency;   // L_c and/or ManyDepth's consistency term
  Tensor smoothness;    // smoothness_loss at this scale, unweighted
};
// L = mean over scales s = 0, 1, ... of [reprojection + consistency + w / 2^s * smoothness].
Tensor total_loss(const std::vector<ScaleLoss>& scales, float smoothness_weight = 1e-3f);

}  // namespace dd::dynamicdepth
