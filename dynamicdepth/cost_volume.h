// The occlusion-aware cost volume of DynamicDepth, Eq. 3-4 (METHOD.md section 5).
//
// At 1/4 scale, for each depth hypothesis p_i every target pixel is backprojected at depth p_i,
// moved by T_{t->s}, projected into the source (lookup) frame, and the source features F_s (the
// DOMD-corrected F^d_{t-1}) are sampled bilinearly there (zeros outside):
//   Eq. 3   CV[p, y, x] = 1/C sum_c |F_t[c, y, x] - F_s[c](pos_p(y, x))|
// computed by the fused kernel dd::plane_sweep_cost (core/plane_sweep.h), which never
// materialises the P warped copies. Then, per voxel:
//  - missing:  its sample falls outside [border, w - border] x [border, h - border] (border = 2,
//    ManyDepth's test, which also avoids the zero-padding artefacts of the features at the edge);
//  - occluded: its sample falls on O_s (O_s sampled bilinearly with the same positions, > 0.5);
//  - visible:  neither.
//   Eq. 4   an occluded voxel takes the cost of the nearest visible bin among p - 1, p + 1,
//           p - 2, p + 2, ... up to the radius r (default 3; the nearer bin first, p - 1 before
//           p + 1); if there is none it is treated as missing;
//  - missing voxels take the pixel's maximum cost over its visible bins (ManyDepth's
//    set_missing_to_max); a pixel with no visible bin at all gets 0 everywhere;
//  - confidence of a pixel = all P bins inside the image (no missing bin), and at least one
//    visible bin (a pixel all of whose samples are occluded has no cost to fill from). The cost
//    volume is multiplied by it.
// The gradient of a voxel flows to the voxel whose cost it holds (itself, the neighbour it copied,
// or the pixel's maximum it took): the filling is a gather.
//
// The authors' variant (OcclusionFill::FeatureMax, not the default): occluded *warped features*
// are replaced by a (2 r' + 1)^3 max (r' = 1: 3x3x3) over neighbouring bins, rows and columns of
// the warped features with the occluded ones set to 0 (their cv_pool with max_pool3d); the costs
// are then computed from those features and only the missing rule applies. This needs the P warped
// copies of F_s materialised: a slow path (grid_sample per plane and engine ops, one batch element
// at a time: about 8 tensors of P x C x h x w floats, about 80 MB each at 96 x 64 x 32 x 104).
//
// Note on gradients: ManyDepth and the authors build the whole cost volume under no_grad (the
// cost volume feeds the network but the matching is not trained through). Here F_t gets the
// gradient if it requires one; wrap the call in NoGradGuard to reproduce theirs (and to skip the
// backward's cost).
#pragma once

#include "core/tensor.h"

namespace dd::dynamicdepth {

enum class OcclusionFill {
  NeighbourCost,  // the paper's Eq. 4 (default)
  FeatureMax,     // the authors' code: 3x3x3 max of the warped features (slow path)
};

struct CostVolumeOptions {
  float border = 2.f;  // missing: sample outside [border, w - border] x ...
  // Missing also every voxel of a TARGET pixel within this many pixels of the map's edge
  // (ManyDepth's current_mask, against its ResNet's zero padding: 2; METHOD.md: 0).
  int target_border = 0;
  float occlusion_threshold = 0.5f;  // occluded: bilinear O_s at the sample > threshold
  int radius = 3;                    // Eq. 4: the bins p +- 1 .. p +- radius are searched
  OcclusionFill fill = OcclusionFill::NeighbourCost;
  int feature_max_radius = 1;  // FeatureMax: window 2 r + 1 along bins, rows and columns
};

struct CostVolume {
  Tensor cost;          // [B, P, h, w]: filled, times confidence; differentiable in F_t and F_s
  Tensor confidence;    // [B, 1, h, w] 0/1
  Tensor missing;       // [B, P, h, w] 0/1: the sample is outside the image margin
  Tensor occluded;      // [B, P, h, w] 0/1: the sample is on O_s (zeros when O_s is not given)
  Tensor argmin_depth;  // [B, 1, h, w]: the hypothesis of lowest filled cost (first on ties)
};

// F_t, F_s [B, C, h, w] target and source features; K [B, 4, 4] the SOURCE camera at feature
// scale ([K 0; 0 1] in pixels of the h x w map, geometry/camera.h), inv_K [B, 4, 4] the TARGET
// camera's inverse (the same camera for a video; two for a stereo pair with different principal
// points, as geometry::warp); T_ts [B, 4, 4] = T_{t->s}; hypotheses [P] or [B, P] depths;
// O_s [B, 1, h, w] the occlusion mask of the source at feature size (undefined: no occlusion).
CostVolume build_cost_volume(const Tensor& F_t, const Tensor& F_s, const Tensor& K,
                             const Tensor& inv_K, const Tensor& T_ts, const Tensor& hypotheses,
                             const Tensor& O_s = Tensor(), const CostVolumeOptions& options = {});

// ---- the steps, public for tests and for callers that already have some of them ----

// Where each hypothesis samples the source: [B, P, h, w, 2], (x, y) in pixels of the source,
// pos = pi(K T_ts (d_p K^-1 [x y 1]^T)) with pi(p) = (p_x, p_y) / (p_z + 1e-7), exactly
// geometry::project's formula (computed in double). No gradient.
Tensor sweep_positions(const Tensor& K, const Tensor& inv_K, const Tensor& T_ts,
                       const Tensor& hypotheses, int64_t h, int64_t w);

// pos [B, P, h, w, 2] -> [B, P, h, w] 0/1: x outside [border, w - border] or y outside
// [border, h - border] (NaN is outside).
Tensor missing_mask(const Tensor& pos, int64_t h, int64_t w, float border = 2.f);

// O_s [B, 1, h, w], pos [B, P, h, w, 2] -> [B, P, h, w] 0/1: the bilinear sample of O_s at pos
// (zeros outside, the features' own convention) > threshold.
Tensor occlusion_mask(const Tensor& O_s, const Tensor& pos, float threshold = 0.5f);

struct FilledCost {
  Tensor cost;        // [B, P, h, w]: filled (Eq. 4, missing -> max over visible), times confidence
  Tensor confidence;  // [B, 1, h, w]
  Tensor argmin;      // [B, 1, h, w]: index of the lowest filled cost (before the confidence)
};
// raw [B, P, h, w] (Eq. 3, differentiable), missing and occluded [B, P, h, w] 0/1 (occluded may
// be undefined: nothing occluded) -> the filling described at the top of this file.
FilledCost fill_cost_volume(const Tensor& raw, const Tensor& missing, const Tensor& occluded,
                            int radius = 3);

// The authors' FeatureMax raw cost (see the top of this file): F_t, F_s [B, C, h, w], pos
// [B, P, h, w, 2], occluded [B, P, h, w] -> [B, P, h, w]. Slow path.
Tensor feature_max_cost(const Tensor& F_t, const Tensor& F_s, const Tensor& pos,
                        const Tensor& occluded, int radius = 1);

// hypotheses [P] or [B, P], argmin [B, 1, h, w] (indices) -> depth [B, 1, h, w].
Tensor index_to_depth(const Tensor& hypotheses, const Tensor& argmin);

// ManyDepth's consistency mask (METHOD.md section 5): 1 where the cost volume's argmin depth D_cv
// and the depth prior D_pr [B, 1, h, w] agree, |D_cv - D_pr| / D_pr < 1 and
// |D_pr - D_cv| / D_cv < 1 (for positive depths: each less than twice the other), times
// confidence [B, 1, h, w] (broadcast; D_cv and D_pr must be at the confidence's resolution).
// No gradient.
Tensor consistency_mask(const Tensor& D_cv, const Tensor& D_pr, const Tensor& confidence);

}  // namespace dd::dynamicdepth
