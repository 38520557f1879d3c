// The losses of losses.h, written with the engine's differentiable ops. Masks are computed on
// detached tensors (they carry no gradient); every division by a pixel count uses a count
// taken as a plain number, so it never enters the graph.
#include "dynamicdepth/losses.h"

#include <algorithm>
#include <cmath>

#include "core/autograd.h"
#include "core/error.h"
#include "core/ops.h"
#include "geometry/project.h"

namespace dd::dynamicdepth {
namespace {

bool is_map(const Tensor& x, const Shape& like) {  // [B, 1, H, W] with like's B, H, W
  return x.dim() == 4 && x.size(0) == like[0] && x.size(1) == 1 && x.size(2) == like[2] &&
         x.size(3) == like[3];
}

void check_map(const Tensor& x, const Shape& like, const char* op, const char* name) {
  DD_CHECK(x.defined() && is_map(x, like), op, ": ", name, " must be [B, 1, H, W] = [", like[0],
           ", 1, ", like[2], ", ", like[3], "], got ",
           x.defined() ? x.shape_str() : std::string("undefined"));
}

void check_4d(const Tensor& x, const char* op, const char* name) {
  DD_CHECK(x.defined() && x.dim() == 4, op, ": ", name, " must be [B, C, H, W], got ",
           x.defined() ? x.shape_str() : std::string("undefined"));
}

// Per-pixel minimum over a list of [B, 1, H, W] maps (the gradient goes to the first minimum).
Tensor min_over(const std::vector<Tensor>& maps) {
  if (maps.size() == 1) return maps[0];
  return min(concat(maps, 1), 1, /*keepdim=*/true).first;
}

float count(const Tensor& mask) {
  return sum(mask).item();
}

}  // namespace

Tensor photometric_error(const Tensor& a, const Tensor& b, float gamma) {
  check_4d(a, "photometric_error", "a");
  DD_CHECK(b.defined() && a.shape() == b.shape(), "photometric_error: a and b must have one shape",
           ", got a ", a.shape_str(), " and b ", b.defined() ? b.shape_str() : "undefined");
  const Tensor ssim = mean(ssim_loss(a, b), {1}, true);  // clamp((1 - SSIM) / 2, 0, 1)
  const Tensor l1 = mean(abs(a - b), {1}, true);
  return ssim * gamma + l1 * (1.f - gamma);
}

Tensor full_resolution_depth(const Tensor& disp, int64_t height, int64_t width, float min_depth,
                             float max_depth) {
  DD_CHECK(disp.defined() && disp.dim() == 4 && disp.size(1) == 1,
           "full_resolution_depth: disp must be [B, 1, h, w], got ",
           disp.defined() ? disp.shape_str() : std::string("undefined"));
  const bool same = disp.size(2) == height && disp.size(3) == width;
  const Tensor up = same ? disp : upsample_bilinear2d(disp, height, width, false);
  return geometry::disp_to_depth(up, min_depth, max_depth);
}

WarpedSource warp_source(const Tensor& source, const Tensor& occlusion, const Tensor& depth_t,
                         const Tensor& T_ts, const Tensor& K, const Tensor& inv_K) {
  check_4d(source, "warp_source", "source");
  check_map(depth_t, source.shape(), "warp_source", "depth_t");
  if (occlusion.defined()) check_map(occlusion, source.shape(), "warp_source", "occlusion");
  const geometry::Warped w = geometry::warp(source, depth_t, T_ts, K, inv_K, Padding::Border);
  WarpedSource out{w.image, Tensor(), w.grid};
  const int64_t B = source.size(0), H = source.size(2), W = source.size(3);
  if (occlusion.defined()) {
    NoGradGuard no_grad;
    const Tensor o = grid_sample(occlusion.detach(), w.grid.detach(), Padding::Border, true);
    out.occluded = gt(o, 0.5f);
  } else {
    out.occluded = Tensor::zeros({B, 1, H, W});
  }
  return out;
}

Tensor off_image(const Tensor& grid) {
  DD_CHECK(grid.defined() && grid.dim() == 4 && grid.size(3) == 2,
           "off_image: grid must be [B, H, W, 2], got ",
           grid.defined() ? grid.shape_str() : std::string("undefined"));
  // align_corners=True puts the outer pixel centres at -1 and 1, so the image's edges (half a
  // pixel beyond them) are at +-(1 + 1 / (W - 1)); a sample exactly at a centre is on the image
  // even when rounding puts it a hair past.
  NoGradGuard no_grad;
  const Tensor g = grid.detach();
  const int64_t B = g.size(0), H = g.size(1), W = g.size(2);
  const float edge_x = 1.f + 1.f / float(std::max<int64_t>(W - 1, 1));
  const float edge_y = 1.f + 1.f / float(std::max<int64_t>(H - 1, 1));
  const Tensor off =
      maximum(gt(abs(g.narrow(3, 0, 1)), edge_x), gt(abs(g.narrow(3, 1, 1)), edge_y));
  return off.reshape({B, 1, H, W});
}

WarpedSource off_image_as_occluded(const WarpedSource& source) {
  WarpedSource out = source;
  NoGradGuard no_grad;
  out.occluded = maximum(source.occluded.detach(), off_image(source.grid));
  return out;
}

Tensor off_image_penalised(const Tensor& error, const WarpedSource& source) {
  const Tensor off = off_image(source.grid);
  check_map(off, error.shape(), "off_image_penalised", "the grid's off-image map");
  return error + off * 1e3f;
}

Tensor mask_occluded(const Tensor& target, const Tensor& occluded) {
  check_4d(target, "mask_occluded", "target");
  check_map(occluded, target.shape(), "mask_occluded", "occluded");
  // target * (1 - occluded) allocates a new tensor: the target is left untouched.
  return target * (1.f - occluded.detach());
}

Tensor occlusion_masked_error(const Tensor& target, const WarpedSource& source, float gamma) {
  return photometric_error(mask_occluded(target, source.occluded), source.image, gamma);
}

SwitchedLoss occlusion_switched_loss(const Tensor& eo_prev, const Tensor& occ_prev,
                                     const Tensor& eo_next, const Tensor& occ_next,
                                     const Tensor& mask) {
  const char* op = "occlusion_switched_loss";
  check_4d(eo_prev, op, "eo_prev");
  const Shape& like = eo_prev.shape();
  check_map(eo_prev, like, op, "eo_prev");
  check_map(eo_next, like, op, "eo_next");
  check_map(occ_prev, like, op, "occ_prev");
  check_map(occ_next, like, op, "occ_next");
  if (mask.defined()) check_map(mask, like, op, "mask");
  Tensor both, either, counted;
  {
    NoGradGuard no_grad;
    const Tensor vis_prev = 1.f - occ_prev.detach(), vis_next = 1.f - occ_next.detach();
    both = vis_prev * vis_next;
    either = maximum(vis_prev, vis_next);  // = 1 - (O_{t-1} and O_{t+1})
    counted = mask.defined() ? either * mask.detach() : either;
  }
  // Visible in one: where(vis_prev, EO_prev, EO_next) picks the visible one (where both are
  // visible the outer where takes the minimum instead, where neither it takes 0).
  const Tensor one = where(occ_prev.detach(), eo_next, eo_prev);
  const Tensor zero = Tensor::zeros({1});
  Tensor e_or = where(both, minimum(eo_prev, eo_next), where(either, one, zero));
  if (mask.defined()) e_or = e_or * counted;
  const float n = count(counted);
  return SwitchedLoss{sum(e_or) / std::max(n, 1.f), e_or, counted};
}

AutomaskedLoss automasked_reprojection_loss(const std::vector<Tensor>& reprojection,
                                            const std::vector<Tensor>& identity, Generator& gen,
                                            float noise_std) {
  const char* op = "automasked_reprojection_loss";
  DD_CHECK(!reprojection.empty(), op, ": needs at least one reprojection error map");
  check_4d(reprojection[0], op, "reprojection[0]");
  const Shape like = reprojection[0].shape();
  for (const Tensor& r : reprojection) check_map(r, like, op, "each reprojection error");
  for (const Tensor& i : identity) check_map(i, like, op, "each identity error");
  const Tensor r = min_over(reprojection);
  Tensor kept;
  {
    NoGradGuard no_grad;
    if (identity.empty()) {
      kept = Tensor::ones(like);
    } else {
      std::vector<Tensor> id;
      for (const Tensor& i : identity) id.push_back(i.detach());
      const Tensor i_min = min_over(id) + Tensor::randn(like, gen, 0.f, noise_std);
      kept = 1.f - gt(r.detach(), i_min);  // r <= identity: the warped source explains it
    }
  }
  return AutomaskedLoss{sum(r * kept) / (sum(kept) + 1e-7f), r, kept};
}

Tensor inconsistent_pixels(const Tensor& depth_a, const Tensor& depth_b) {
  check_4d(depth_a, "inconsistent_pixels", "depth_a");
  check_map(depth_a, depth_a.shape(), "inconsistent_pixels", "depth_a");
  check_map(depth_b, depth_a.shape(), "inconsistent_pixels", "depth_b");
  NoGradGuard no_grad;
  const Tensor a = depth_a.detach(), b = depth_b.detach();
  return gt(abs(a - b) / minimum(a, b), 1.f);
}

Tensor cycle_consistency_loss(const Tensor& depth_mf, const Tensor& depth_prior,
                              const Tensor& dynamic, CycleRegion region) {
  const char* op = "cycle_consistency_loss";
  check_4d(depth_mf, op, "depth_mf");
  check_map(depth_mf, depth_mf.shape(), op, "depth_mf");
  check_map(depth_prior, depth_mf.shape(), op, "depth_prior");
  check_map(dynamic, depth_mf.shape(), op, "dynamic");
  Tensor in_region;
  {
    NoGradGuard no_grad;
    const Tensor A = inconsistent_pixels(depth_mf, depth_prior);
    const Tensor S = gt(dynamic.detach(), 0.5f);
    in_region = region == CycleRegion::Intersection ? A * S : maximum(A, S);
  }
  // D_t detached: the multi-frame depth is the target, the depth prior learns (Eq. 6).
  const Tensor diff = abs(depth_mf.detach() - depth_prior);
  return sum(diff * in_region) / std::max(count(in_region), 1.f);
}

Tensor manydepth_consistency_loss(const Tensor& depth_mf, const Tensor& depth_prior,
                                  const Tensor& reliable) {
  const char* op = "manydepth_consistency_loss";
  check_4d(depth_mf, op, "depth_mf");
  check_map(depth_mf, depth_mf.shape(), op, "depth_mf");
  check_map(depth_prior, depth_mf.shape(), op, "depth_prior");
  check_map(reliable, depth_mf.shape(), op, "reliable");
  // ManyDepth trainer.compute_losses (nianticlabs/manydepth, manydepth/trainer.py), is_multi:
  //   reprojection_loss_mask = consistency_mask * (1 - augmentation_mask)   (automask ignored)
  //   consistency_mask = 1 - reprojection_loss_mask
  //   mono_depth = outputs[("mono_depth", 0, scale)].detach()
  //   consistency_loss = (|multi_depth - mono_depth| * consistency_mask).mean()
  // i.e. a plain L1 on depth (not log), averaged over all pixels; `reliable` here is ManyDepth's
  // reprojection_loss_mask (confidence * compute_matching_mask * (1 - augmentation_mask)).
  return mean(abs(depth_mf - depth_prior.detach()) * (1.f - reliable.detach()));
}

Tensor smoothness_loss(const Tensor& disp, const Tensor& image) {
  check_4d(disp, "smoothness_loss", "disp");
  check_4d(image, "smoothness_loss", "image");
  DD_CHECK(disp.size(1) == 1 && image.size(0) == disp.size(0) && image.size(2) == disp.size(2) &&
               image.size(3) == disp.size(3) && disp.size(2) >= 2 && disp.size(3) >= 2,
           "smoothness_loss: disp [B, 1, h, w] and image [B, C, h, w] must share B, h, w >= 2, ",
           "got disp ", disp.shape_str(), " and image ", image.shape_str());
  const int64_t h = disp.size(2), w = disp.size(3);
  // Monodepth2's norm_disp = disp / (disp.mean(2, True).mean(3, True) + 1e-7).
  const Tensor d = disp / (mean(disp, {2, 3}, true) + 1e-7f);
  const Tensor dx_d = abs(d.narrow(3, 0, w - 1) - d.narrow(3, 1, w - 1));
  const Tensor dy_d = abs(d.narrow(2, 0, h - 1) - d.narrow(2, 1, h - 1));
  const Tensor img = image.detach();
  const Tensor dx_i = mean(abs(img.narrow(3, 0, w - 1) - img.narrow(3, 1, w - 1)), {1}, true);
  const Tensor dy_i = mean(abs(img.narrow(2, 0, h - 1) - img.narrow(2, 1, h - 1)), {1}, true);
  return mean(dx_d * exp(-dx_i)) + mean(dy_d * exp(-dy_i));
}

Tensor total_loss(const std::vector<ScaleLoss>& scales, float smoothness_weight) {
  DD_CHECK(!scales.empty(), "total_loss: needs at least one scale");
  Tensor total = Tensor::scalar(0.f);
  for (size_t s = 0; s < scales.size(); ++s) {
    const ScaleLoss& l = scales[s];
    if (l.reprojection.defined()) total = total + l.reprojection;
    if (l.consistency.defined()) total = total + l.consistency;
    if (l.smoothness.defined()) {
      total = total + l.smoothness * (smoothness_weight / std::ldexp(1.f, static_cast<int>(s)));
    }
  }
  return total / static_cast<float>(scales.size());
}

}  // namespace dd::dynamicdepth
