// The occlusion-aware cost volume, Eq. 3-4: see cost_volume.h for the semantics.
#include "dynamicdepth/cost_volume.h"

#include <omp.h>

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "core/autograd.h"
#include "core/ops.h"
#include "core/plane_sweep.h"
#include "core/profile.h"
#include "geometry/convert.h"

namespace dd::dynamicdepth {
namespace {

void check_mat4(const Tensor& m, int64_t B, const char* op, const char* name) {
  DD_CHECK(m.dim() == 3 && m.size(0) == B && m.size(1) == 4 && m.size(2) == 4, op, ": ", name,
           " must be [B, 4, 4] with B = ", B, ", got ", m.shape_str());
}

// hypotheses [P] or [B, P] -> B * P depths, row b the hypotheses of sample b.
std::vector<float> hypotheses_per_sample(const Tensor& hyp, int64_t B, const char* op) {
  DD_CHECK((hyp.dim() == 1 && hyp.size(0) >= 1) || (hyp.dim() == 2 && hyp.size(0) == B), op,
           ": hypotheses must be [P] or [B, P] with B = ", B, ", got ", hyp.shape_str());
  const std::vector<float> v = hyp.contiguous().to_vector();
  if (hyp.dim() == 2) return v;
  std::vector<float> out;
  for (int64_t b = 0; b < B; ++b) out.insert(out.end(), v.begin(), v.end());
  return out;
}

void check_volume(const Tensor& t, const Shape& shape, const char* op, const char* name) {
  DD_CHECK(t.shape() == shape, op, ": ", name, " must be ", shape_str(shape), ", got ",
           t.shape_str());
}

// out[b, p, pix] = raw[b, src[b, p, pix], pix] (0 where src < 0): the filling as one gather, so
// that the gradient of each voxel flows to the voxel whose cost it holds. src [B, P, h, w] holds
// bin indices as exact small integers in float (the engine's convention), from the pool.
Tensor gather_bins(const Tensor& raw, const Tensor& src) {
  const Shape shape = raw.shape();
  const int64_t B = shape[0], P = shape[1], HW = shape[2] * shape[3];
  const Tensor rc = raw.detach().contiguous();
  Tensor out = Tensor::empty(shape);
  const float *r = rc.data(), *s = src.data();
  float* o = out.data();
#pragma omp parallel for schedule(static)
  for (int64_t bp = 0; bp < B * P; ++bp) {
    const int64_t b = bp / P;
    for (int64_t i = 0; i < HW; ++i) {
      const float from = s[bp * HW + i];
      o[bp * HW + i] = from >= 0.f ? r[(b * P + static_cast<int64_t>(from)) * HW + i] : 0.f;
    }
  }
  record("fill_cost_volume", out, {raw}, [src, shape](const Tensor& g, const Needs&) {
    const int64_t B = shape[0], P = shape[1], HW = shape[2] * shape[3];
    const Tensor gc = g.contiguous();
    Tensor d = Tensor::zeros(shape);
    const float *gp = gc.data(), *s = src.data();
    float* dp = d.data();
    // A voxel's gradient goes to a bin of the same pixel: threads own whole runs of pixels of
    // one image, the bins walked outside so every access is a contiguous run.
    constexpr int64_t kBlk = 256;
    const int64_t nblk = (HW + kBlk - 1) / kBlk;
#pragma omp parallel for schedule(static)
    for (int64_t task = 0; task < B * nblk; ++task) {
      const int64_t b = task / nblk, i0 = task % nblk * kBlk, i1 = std::min(i0 + kBlk, HW);
      for (int64_t p = 0; p < P; ++p) {
        const int64_t v0 = (b * P + p) * HW;
        for (int64_t i = i0; i < i1; ++i) {
          const float from = s[v0 + i];
          if (from >= 0.f) dp[(b * P + static_cast<int64_t>(from)) * HW + i] += gp[v0 + i];
        }
      }
    }
    return Grads{d};
  });
  return out;
}

// plane [H, W] sampled bilinearly at (x, y) in pixels, zeros outside (grid_sample's Zeros padding
// with align_corners), PyTorch's weights.
inline float bilinear_zeros(const float* plane, int64_t H, int64_t W, float x, float y) {
  if (!(x > -1.f && x < static_cast<float>(W) && y > -1.f && y < static_cast<float>(H))) {
    return 0.f;  // no tap inside (NaN included)
  }
  const float fx = std::floor(x), fy = std::floor(y);
  const int64_t x0 = static_cast<int64_t>(fx), y0 = static_cast<int64_t>(fy);
  const float ax[2] = {(fx + 1.f) - x, x - fx}, ay[2] = {(fy + 1.f) - y, y - fy};
  float v = 0.f;
  for (int dy = 0; dy < 2; ++dy) {
    for (int dx = 0; dx < 2; ++dx) {
      const int64_t xi = x0 + dx, yi = y0 + dy;
      if (xi >= 0 && xi < W && yi >= 0 && yi < H) v += ax[dx] * ay[dy] * plane[yi * W + xi];
    }
  }
  return v;
}

}  // namespace

Tensor sweep_positions(const Tensor& K, const Tensor& inv_K, const Tensor& T_ts,
                       const Tensor& hypotheses, int64_t h, int64_t w) {
  DD_CHECK(K.dim() == 3, "sweep_positions: K must be [B, 4, 4], got ", K.shape_str());
  const int64_t B = K.size(0), HW = h * w;
  check_mat4(K, B, "sweep_positions", "K");
  check_mat4(inv_K, B, "sweep_positions", "inv_K");
  check_mat4(T_ts, B, "sweep_positions", "T_ts");
  DD_CHECK(h > 0 && w > 0, "sweep_positions: h and w must be > 0, got ", h, " x ", w);
  const std::vector<float> depth = hypotheses_per_sample(hypotheses, B, "sweep_positions");
  const int64_t P = hypotheses.size(-1);
  Tensor pos = Tensor::empty({B, P, h, w, 2});
  float* out = pos.data();
  std::vector<Eigen::Vector3d> ray(HW);  // M[:3, :3] K^-1 [x y 1]^T of each pixel
  for (int64_t b = 0; b < B; ++b) {
    // sample = M[:3, :3] (d K^-1 [x y 1]^T) + M[:3, 3], M = K T (as geometry::project).
    const Eigen::Matrix4d M = geometry::to_matrix4d(K, b) * geometry::to_matrix4d(T_ts, b);
    const Eigen::Matrix3d Ki = geometry::to_matrix4d(inv_K, b).topLeftCorner<3, 3>();
    const Eigen::Matrix3d A = M.topLeftCorner<3, 3>() * Ki;
    const Eigen::Vector3d t = M.topRightCorner<3, 1>();
    for (int64_t y = 0; y < h; ++y) {
      for (int64_t x = 0; x < w; ++x)
        ray[y * w + x] = A * Eigen::Vector3d(double(x), double(y), 1.0);
    }
#pragma omp parallel for schedule(static)
    for (int64_t p = 0; p < P; ++p) {
      const double d = depth[b * P + p];
      float* o = out + (b * P + p) * HW * 2;
      for (int64_t i = 0; i < HW; ++i) {
        const Eigen::Vector3d c = d * ray[i] + t;
        o[2 * i] = static_cast<float>(c.x() / (c.z() + 1e-7));
        o[2 * i + 1] = static_cast<float>(c.y() / (c.z() + 1e-7));
      }
    }
  }
  return pos;
}

Tensor missing_mask(const Tensor& pos, int64_t h, int64_t w, float border) {
  DD_CHECK(pos.dim() == 5 && pos.size(2) == h && pos.size(3) == w && pos.size(4) == 2,
           "missing_mask: pos must be [B, P, h, w, 2] with h = ", h, ", w = ", w, ", got ",
           pos.shape_str());
  const Tensor pc = pos.detach().contiguous();
  Tensor m = Tensor::empty({pos.size(0), pos.size(1), h, w});
  const float* q = pc.data();
  float* o = m.data();
  const float x_hi = static_cast<float>(w) - border, y_hi = static_cast<float>(h) - border;
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < m.numel(); ++i) {
    const float x = q[2 * i], y = q[2 * i + 1];
    const bool inside = x >= border && x <= x_hi && y >= border && y <= y_hi;  // NaN: outside
    o[i] = inside ? 0.f : 1.f;
  }
  return m;
}

Tensor occlusion_mask(const Tensor& O_s, const Tensor& pos, float threshold) {
  DD_CHECK(pos.dim() == 5 && pos.size(4) == 2, "occlusion_mask: pos must be [B, P, h, w, 2], got ",
           pos.shape_str());
  const int64_t B = pos.size(0), P = pos.size(1), HW = pos.size(2) * pos.size(3);
  DD_CHECK(O_s.dim() == 4 && O_s.size(0) == B && O_s.size(1) == 1,
           "occlusion_mask: O_s must be [B, 1, h, w] with B = ", B, ", got ", O_s.shape_str());
  const int64_t hs = O_s.size(2), ws = O_s.size(3);
  const Tensor oc = O_s.detach().contiguous(), pc = pos.detach().contiguous();
  Tensor m = Tensor::zeros({B, P, pos.size(2), pos.size(3)});
  // Most frames have no occlusion at all (no dynamic object): skip those samples.
  std::vector<char> any(B, 0);
  for (int64_t b = 0; b < B; ++b) {
    const float* o = oc.data() + b * hs * ws;
    any[b] = std::any_of(o, o + hs * ws, [](float v) { return v != 0.f; });
  }
  const float* o = oc.data();
  const float* q = pc.data();
  float* out = m.data();
#pragma omp parallel for schedule(static)
  for (int64_t bp = 0; bp < B * P; ++bp) {
    const int64_t b = bp / P;
    if (!any[b]) continue;
    for (int64_t i = 0; i < HW; ++i) {
      const int64_t v = bp * HW + i;
      const float s = bilinear_zeros(o + b * hs * ws, hs, ws, q[2 * v], q[2 * v + 1]);
      out[v] = s > threshold ? 1.f : 0.f;
    }
  }
  return m;
}

FilledCost fill_cost_volume(const Tensor& raw, const Tensor& missing, const Tensor& occluded,
                            int radius) {
  const profile::Scope profile_scope("fill_cost_volume");
  DD_CHECK(raw.dim() == 4, "fill_cost_volume: raw must be [B, P, h, w], got ", raw.shape_str());
  check_volume(missing, raw.shape(), "fill_cost_volume", "missing");
  if (occluded.defined()) check_volume(occluded, raw.shape(), "fill_cost_volume", "occluded");
  DD_CHECK(radius >= 0, "fill_cost_volume: radius must be >= 0, got ", radius);
  const int64_t B = raw.size(0), P = raw.size(1), h = raw.size(2), w = raw.size(3), HW = h * w;
  const Tensor rc = raw.detach().contiguous(), mc = missing.detach().contiguous();
  const Tensor oc = occluded.defined() ? occluded.detach().contiguous() : Tensor();
  const float *r = rc.data(), *mi = mc.data(), *oi = oc.defined() ? oc.data() : nullptr;
  Tensor src = Tensor::empty({B, P, h, w});
  FilledCost out;
  out.confidence = Tensor::empty({B, 1, h, w});
  out.argmin = Tensor::empty({B, 1, h, w});
  float *conf = out.confidence.data(), *amin = out.argmin.data(), *s = src.data();
  // Blocks of kBlk consecutive pixels of one image, bins outside and pixels inside: every pass
  // reads and writes the [P, HW] planes in contiguous runs, and the block's visibility
  // (P x kBlk bytes) stays in L1 for Eq. 4's neighbour search.
  constexpr int64_t kBlk = 64;
  const int64_t nblk = (HW + kBlk - 1) / kBlk;
#pragma omp parallel
  {
    std::vector<uint8_t> vis(P * kBlk);
    int32_t best[kBlk], low[kBlk];
    float best_v[kBlk], low_v[kBlk];
    bool confident[kBlk];
#pragma omp for schedule(static)
    for (int64_t task = 0; task < B * nblk; ++task) {
      const int64_t b = task / nblk, i0 = task % nblk * kBlk, n = std::min(kBlk, HW - i0);
      const int64_t base = b * P * HW + i0;  // voxel (b, p, i0 + j) is base + p * HW + j
      // Visibility, the maximum over visible bins (the first on ties), any missing bin.
      for (int64_t j = 0; j < n; ++j) {
        best[j] = -1;
        best_v[j] = 0.f;
        confident[j] = true;
      }
      for (int64_t p = 0; p < P; ++p) {
        const int64_t v0 = base + p * HW;
        for (int64_t j = 0; j < n; ++j) {
          const bool miss = mi[v0 + j] != 0.f, occ = oi && oi[v0 + j] != 0.f;
          vis[p * kBlk + j] = !miss && !occ;
          confident[j] = confident[j] && !miss;
          if (!miss && !occ && (best[j] < 0 || r[v0 + j] > best_v[j])) {
            best[j] = static_cast<int32_t>(p);
            best_v[j] = r[v0 + j];
          }
        }
      }
      // A pixel is confident when no bin is missing and one at least is visible.
      for (int64_t j = 0; j < n; ++j) {
        confident[j] = confident[j] && best[j] >= 0;
        conf[b * HW + i0 + j] = confident[j] ? 1.f : 0.f;
        low[j] = 0;
        low_v[j] = 0.f;
      }
      // The source bin of every voxel, and the lowest filled cost (the first on ties; all 0 when
      // nothing is visible -> bin 0), which ignores the confidence.
      for (int64_t p = 0; p < P; ++p) {
        const int64_t v0 = base + p * HW;
        for (int64_t j = 0; j < n; ++j) {
          int32_t from = -1;
          if (vis[p * kBlk + j]) {
            from = static_cast<int32_t>(p);
          } else if (mi[v0 + j] == 0.f) {
            // Eq. 4: occluded, inside the image -> the nearest visible bin within the radius.
            for (int64_t k = 1; k <= radius && from < 0; ++k) {
              if (p - k >= 0 && vis[(p - k) * kBlk + j]) {
                from = static_cast<int32_t>(p - k);
              } else if (p + k < P && vis[(p + k) * kBlk + j]) {
                from = static_cast<int32_t>(p + k);
              }
            }
          }
          if (from < 0) from = best[j];  // missing, or occluded with no visible bin near
          const float v = from >= 0 ? r[base + from * HW + j] : 0.f;
          if (p == 0 || v < low_v[j]) {
            low_v[j] = v;
            low[j] = static_cast<int32_t>(p);
          }
          s[v0 + j] = confident[j] ? static_cast<float>(from) : -1.f;  // -1: times confidence 0
        }
      }
      for (int64_t j = 0; j < n; ++j) amin[b * HW + i0 + j] = static_cast<float>(low[j]);
    }
  }
  out.cost = gather_bins(raw, src);
  return out;
}

Tensor feature_max_cost(const Tensor& F_t, const Tensor& F_s, const Tensor& pos,
                        const Tensor& occluded, int radius) {
  DD_CHECK(F_t.dim() == 4 && F_s.shape() == F_t.shape(),
           "feature_max_cost: F_t and F_s must be [B, C, h, w] of one shape, got ", F_t.shape_str(),
           " and ", F_s.shape_str());
  const int64_t B = F_t.size(0), C = F_t.size(1), h = F_t.size(2), w = F_t.size(3);
  DD_CHECK(pos.dim() == 5 && pos.size(0) == B && pos.size(2) == h && pos.size(3) == w &&
               pos.size(4) == 2,
           "feature_max_cost: pos must be [B, P, h, w, 2] with B = ", B, ", h = ", h, ", w = ", w,
           ", got ", pos.shape_str());
  const int64_t P = pos.size(1);
  check_volume(occluded, {B, P, h, w}, "feature_max_cost", "occluded");
  DD_CHECK(radius >= 0, "feature_max_cost: radius must be >= 0, got ", radius);
  DD_CHECK(h > 1 && w > 1, "feature_max_cost: features must be at least 2x2, got ",
           F_t.shape_str());
  Tensor grid;
  {
    NoGradGuard no_grad;
    const Tensor scale = Tensor::from_vector(
        {2.f / static_cast<float>(w - 1), 2.f / static_cast<float>(h - 1)}, {2});
    grid = pos.detach() * scale - 1.f;  // [B, P, h, w, 2]
  }
  const Tensor occ = occluded.detach();
  const int k = 2 * radius + 1;
  std::vector<Tensor> costs;
  for (int64_t b = 0; b < B; ++b) {
    // The P warped copies of this sample's source features, planes as the batch: [P, C, h, w].
    const Tensor fs_b = F_s.narrow(0, b, 1);
    std::vector<Tensor> planes;
    for (int64_t p = 0; p < P; ++p) {
      planes.push_back(grid_sample(fs_b, grid.narrow(0, b, 1).select(1, p), Padding::Zeros, true));
    }
    const Tensor warped = concat(planes, 0);
    const Tensor occ_b = occ.narrow(0, b, 1).reshape({P, 1, h, w});  // broadcast over channels
    // The authors' cv_pool: occluded features set to 0, then a k x k x k max over bins, rows and
    // columns (-inf padding, as max_pool3d), taken where occluded.
    const Tensor zeroed = warped * (1.f - occ_b);
    const Tensor spatial = max_pool2d(zeroed, k, 1, radius);
    Tensor pooled = spatial;
    if (radius > 0) {
      const Tensor pad = Tensor::full({radius, C, h, w}, -std::numeric_limits<float>::infinity());
      const Tensor padded = concat({pad, spatial, pad}, 0);  // [P + 2 r, C, h, w]
      pooled = padded.narrow(0, 0, P);
      // The earlier bin wins a tie and takes the gradient, as max_pool3d's first index does
      // (maximum would split it).
      for (int j = 1; j < k; ++j) {
        const Tensor next = padded.narrow(0, j, P);
        pooled = where(lt(pooled, next), next, pooled);
      }
    }
    const Tensor feat = warped + occ_b * (pooled - warped);
    costs.push_back(mean(abs(F_t.narrow(0, b, 1) - feat), {1}).unsqueeze(0));  // [1, P, h, w]
  }
  return concat(costs, 0);
}

Tensor index_to_depth(const Tensor& hypotheses, const Tensor& argmin) {
  DD_CHECK(argmin.dim() == 4 && argmin.size(1) == 1,
           "index_to_depth: argmin must be [B, 1, h, w], got ", argmin.shape_str());
  const int64_t B = argmin.size(0), HW = argmin.size(2) * argmin.size(3);
  const std::vector<float> depth = hypotheses_per_sample(hypotheses, B, "index_to_depth");
  const int64_t P = hypotheses.size(-1);
  const Tensor ac = argmin.detach().contiguous();
  Tensor out = Tensor::empty(argmin.shape());
  for (int64_t b = 0; b < B; ++b) {
    for (int64_t i = 0; i < HW; ++i) {
      const int64_t p = static_cast<int64_t>(ac.data()[b * HW + i]);
      DD_CHECK(p >= 0 && p < P, "index_to_depth: index ", p, " outside [0, ", P, ")");
      out.data()[b * HW + i] = depth[b * P + p];
    }
  }
  return out;
}

Tensor consistency_mask(const Tensor& D_cv, const Tensor& D_pr, const Tensor& confidence) {
  DD_CHECK(D_cv.dim() == 4 && D_cv.size(1) == 1 && D_pr.shape() == D_cv.shape(),
           "consistency_mask: D_cv and D_pr must be [B, 1, h, w] of one shape, got ",
           D_cv.shape_str(), " and ", D_pr.shape_str());
  DD_CHECK(confidence.shape() == D_cv.shape(), "consistency_mask: confidence must be ",
           D_cv.shape_str(), ", got ", confidence.shape_str());
  NoGradGuard no_grad;
  const Tensor cv = D_cv.detach(), pr = D_pr.detach();
  return lt(abs(cv - pr) / pr, 1.f) * lt(abs(pr - cv) / cv, 1.f) * confidence.detach();
}

CostVolume build_cost_volume(const Tensor& F_t, const Tensor& F_s, const Tensor& K,
                             const Tensor& inv_K, const Tensor& T_ts, const Tensor& hypotheses,
                             const Tensor& O_s, const CostVolumeOptions& options) {
  DD_CHECK(F_t.dim() == 4, "build_cost_volume: F_t must be [B, C, h, w], got ", F_t.shape_str());
  DD_CHECK(F_s.shape() == F_t.shape(), "build_cost_volume: F_s must have F_t's shape ",
           F_t.shape_str(), ", got ", F_s.shape_str());
  const int64_t B = F_t.size(0), h = F_t.size(2), w = F_t.size(3);
  check_mat4(K, B, "build_cost_volume", "K");
  check_mat4(inv_K, B, "build_cost_volume", "inv_K");
  check_mat4(T_ts, B, "build_cost_volume", "T_ts");
  if (O_s.defined()) {
    DD_CHECK(O_s.dim() == 4 && O_s.size(0) == B && O_s.size(1) == 1 && O_s.size(2) == h &&
                 O_s.size(3) == w,
             "build_cost_volume: O_s must be [B, 1, h, w] = ", shape_str({B, 1, h, w}), ", got ",
             O_s.shape_str());
  }
  DD_CHECK(options.border >= 0.f, "build_cost_volume: border must be >= 0, got ", options.border);
  DD_CHECK(options.target_border >= 0, "build_cost_volume: target_border must be >= 0, got ",
           options.target_border);
  hypotheses_per_sample(hypotheses, B, "build_cost_volume");  // checks the shape
  const int64_t P = hypotheses.size(-1);

  CostVolume cv;
  Tensor pos;
  {
    NoGradGuard no_grad;
    pos = sweep_positions(K.detach(), inv_K.detach(), T_ts.detach(), hypotheses.detach(), h, w);
    cv.missing = missing_mask(pos, h, w, options.border);
    if (options.target_border > 0) {
      const int64_t e = options.target_border;
      Tensor edge = Tensor::zeros({1, 1, h, w});  // [1, 1, h, w], broadcast over B and P
      float* m = edge.data();
      for (int64_t y = 0; y < h; ++y)
        for (int64_t x = 0; x < w; ++x)
          m[y * w + x] = (y < e || y >= h - e || x < e || x >= w - e) ? 1.f : 0.f;
      cv.missing = maximum(cv.missing, edge);
    }
    cv.occluded = O_s.defined() ? occlusion_mask(O_s, pos, options.occlusion_threshold)
                                : Tensor::zeros({B, P, h, w});
  }
  const bool paper = options.fill == OcclusionFill::NeighbourCost;
  const Tensor raw = paper
                         ? plane_sweep_cost(F_t, F_s, pos)
                         : feature_max_cost(F_t, F_s, pos, cv.occluded, options.feature_max_radius);
  // FeatureMax already repaired the occluded voxels' features: only the missing rule is left.
  FilledCost filled = fill_cost_volume(
      raw, cv.missing, paper && O_s.defined() ? cv.occluded : Tensor(), options.radius);
  cv.cost = filled.cost;
  cv.confidence = filled.confidence;
  cv.argmin_depth = index_to_depth(hypotheses.detach(), filled.argmin);
  return cv;
}

}  // namespace dd::dynamicdepth
