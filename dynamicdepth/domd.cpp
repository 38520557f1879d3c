// DOMD (see domd.h for what and why). Two passes per batch element inside one parallel region:
//   1. splat: the pixels of each row of t (rows split between threads) go into the calling
//      thread's own z-buffer of keys (depth bits << 32 | source pixel index), so no two threads
//      ever write one word;
//   2. resolve: per pixel of s (pixels split between threads) the minimum key over the thread
//      buffers names the nearest sub-point; V, O, and the colour follow (the backward fetch).
// The minimum of unique keys does not depend on the order of the writes, hence determinism.
#include "dynamicdepth/domd.h"

#include <omp.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <vector>

#include "core/error.h"
#include "core/profile.h"
#include "geometry/convert.h"

namespace dd::dynamicdepth {
namespace {

constexpr uint64_t kEmpty = std::numeric_limits<uint64_t>::max();

// A positive float's bits order like the float itself, so (bits << 32 | index) sorts by depth
// first and breaks exact ties by the lower sub-point index.
uint32_t float_bits(float z) {
  uint32_t u;
  std::memcpy(&u, &z, sizeof u);
  return u;
}
float bits_float(uint32_t u) {
  float z;
  std::memcpy(&z, &u, sizeof z);
  return z;
}

// p = depth * M [u v 1]^T + m: the projection, in pixels (before the divide), of the pixel (u, v)
// of one camera at `depth` into another. M = (K T)_{3x3} K^-1_{3x3}, m = (K T)_{0:3, 3}.
struct Affine {
  double M[9];
  double m[3];
};

Affine pixel_map(const Eigen::Matrix4d& K, const Eigen::Matrix4d& T, const Eigen::Matrix4d& inv_K) {
  const Eigen::Matrix4d KT = K * T;
  const Eigen::Matrix3d M = KT.topLeftCorner<3, 3>() * inv_K.topLeftCorner<3, 3>();
  Affine a;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) a.M[r * 3 + c] = M(r, c);
    a.m[r] = KT(r, 3);
  }
  return a;
}

struct Plane {  // one batch element, contiguous NCHW
  const float* I_t;
  const float* I_s;
  const float* S_t;
  const float* S_s;
  const float* depth;
  float* I_d;
  float* V;
  float* O;
};

// The projection of pixel coordinates (x, y) of t at depth d into s, in pixels, with the
// convention u = p_x / (p_z + 1e-7) (METHOD.md section 2); false if not in front of camera s.
inline bool project_point(const Affine& f, double d, double x, double y, double min_z, double& u,
                          double& v, double& z) {
  const double* A = f.M;
  z = d * (A[6] * x + A[7] * y + A[8]) + f.m[2];
  if (!(z > min_z)) return false;  // also drops NaN
  u = (d * (A[0] * x + A[1] * y + A[2]) + f.m[0]) / (z + 1e-7);
  v = (d * (A[3] * x + A[4] * y + A[5]) + f.m[1]) / (z + 1e-7);
  return true;
}

// z-buffer key: depth bits, then the source pixel of t.
inline uint64_t make_key(double z, int64_t src) {
  return (static_cast<uint64_t>(float_bits(static_cast<float>(z))) << 32) |
         static_cast<uint64_t>(src);
}

// Footprint splat of source row v into `zbuf`: pixel (u, v) of t is the square [u - 1/2, u + 1/2)
// x [v - 1/2, v + 1/2) at depth D(u, v); its image in s is, to first order, the parallelogram
// c + a e_x + b e_y, |a|, |b| <= 1/2, from the projected centre c and the projected edge vectors.
// Every pixel of s whose centre lies inside it (half-open, so neighbours tile without overlap)
// receives the point: the forward twin of casting a ray through each pixel centre of s.
void splat_row_footprint(const Plane& p, const Affine& f, int64_t v, int64_t H, int64_t W,
                         double min_z, uint64_t* zbuf) {
  for (int64_t u = 0; u < W; ++u) {
    const double d = p.depth[v * W + u];
    if (!(d > 0)) continue;
    double cx, cy, cz, x0, y0, x1, y1, z_;
    if (!project_point(f, d, u, v, min_z, cx, cy, cz)) continue;
    if (!project_point(f, d, u - 0.5, v, min_z, x0, y0, z_)) continue;
    if (!project_point(f, d, u + 0.5, v, min_z, x1, y1, z_)) continue;
    const double ex = x1 - x0, ey = y1 - y0;  // edge along u
    if (!project_point(f, d, u, v - 0.5, min_z, x0, y0, z_)) continue;
    if (!project_point(f, d, u, v + 0.5, min_z, x1, y1, z_)) continue;
    const double fx = x1 - x0, fy = y1 - y0;  // edge along v
    const double det = ex * fy - ey * fx;
    if (!(std::fabs(det) > 1e-12)) continue;
    const double hx = 0.5 * (std::fabs(ex) + std::fabs(fx)),
                 hy = 0.5 * (std::fabs(ey) + std::fabs(fy));
    const int64_t qx0 = std::max<int64_t>(0, static_cast<int64_t>(std::ceil(cx - hx)));
    const int64_t qx1 = std::min<int64_t>(W - 1, static_cast<int64_t>(std::floor(cx + hx)));
    const int64_t qy0 = std::max<int64_t>(0, static_cast<int64_t>(std::ceil(cy - hy)));
    const int64_t qy1 = std::min<int64_t>(H - 1, static_cast<int64_t>(std::floor(cy + hy)));
    const uint64_t key = make_key(cz, v * W + u);
    for (int64_t qy = qy0; qy <= qy1; ++qy) {
      for (int64_t qx = qx0; qx <= qx1; ++qx) {
        const double rx = qx - cx, ry = qy - cy;  // q - c = a e + b f
        const double a = (rx * fy - ry * fx) / det, b = (ex * ry - ey * rx) / det;
        if (a < -0.5 || a >= 0.5 || b < -0.5 || b >= 0.5) continue;
        uint64_t& slot = zbuf[qy * W + qx];
        if (key < slot) slot = key;
      }
    }
  }
}

// Supersampled splat of source row v (the authors' way): n x n sub-points per pixel at offsets
// (k + 1/2) / n - 1/2, each onto the nearest pixel of s. Leaves holes where the local
// magnification exceeds n and dilates each patch by up to (1 - 1/n) / 2 px per edge.
void splat_row_supersampled(const Plane& p, const Affine& f, int64_t v, int64_t H, int64_t W, int n,
                            double min_z, uint64_t* zbuf) {
  for (int sy = 0; sy < n; ++sy) {
    const double y = v + (sy + 0.5) / n - 0.5;
    for (int64_t u = 0; u < W; ++u) {
      const double d = p.depth[v * W + u];
      if (!(d > 0)) continue;
      const uint64_t src = v * W + u;
      for (int sx = 0; sx < n; ++sx) {
        double x, yy, z;
        if (!project_point(f, d, u + (sx + 0.5) / n - 0.5, y, min_z, x, yy, z)) continue;
        const double qx = std::floor(x + 0.5), qy = std::floor(yy + 0.5);
        if (qx < 0 || qx >= W || qy < 0 || qy >= H) continue;
        uint64_t& slot = zbuf[static_cast<int64_t>(qy) * W + static_cast<int64_t>(qx)];
        const uint64_t key = make_key(z, src);
        if (key < slot) slot = key;
      }
    }
  }
}

// One batch element. keys: nt * H * W words, one z-buffer per thread.
void domd_plane(const Plane& p, const Affine& fwd, const Affine& bwd, int64_t C, int64_t H,
                int64_t W, const DomdOptions& opt, uint64_t* keys, int nt) {
  const int64_t HW = H * W;
  const float thr = opt.mask_threshold;
  const double* Bm = bwd.M;
  const double* b = bwd.m;
#pragma omp parallel num_threads(nt)
  {
    uint64_t* mine = keys + static_cast<size_t>(omp_get_thread_num()) * HW;
    std::fill(mine, mine + HW, kEmpty);
    // ---- pass 1: splat the rows of t into this thread's z-buffer ----
#pragma omp for schedule(static)
    for (int64_t v = 0; v < H; ++v) {
      if (opt.splat == Splat::Footprint) {
        splat_row_footprint(p, fwd, v, H, W, opt.min_depth, mine);
      } else {
        splat_row_supersampled(p, fwd, v, H, W, opt.supersample, opt.min_depth, mine);
      }
    }
    // (the implicit barrier of the loop above: every buffer of the team is complete)
    const int team = omp_get_num_threads();
    // ---- pass 2: resolve each pixel of s ----
#pragma omp for schedule(static)
    for (int64_t q = 0; q < HW; ++q) {
      uint64_t best = kEmpty;
      for (int k = 0; k < team; ++k) best = std::min(best, keys[static_cast<size_t>(k) * HW + q]);
      bool vis = false;
      if (best != kEmpty && p.S_t[static_cast<uint32_t>(best)] > thr) {
        // The winner is dynamic. Carry the centre of q, at the winning depth, back into t by the
        // exact inverse: q is in V iff that preimage's nearest pixel is dynamic too (this undoes
        // the splat's dilation), and its colour is I_t sampled there bilinearly over the dynamic
        // taps, weights renormalised (the nearest tap is among them: weight >= 1/4).
        const double z = bits_float(static_cast<uint32_t>(best >> 32));
        const double x = static_cast<double>(q % W), y = static_cast<double>(q / W);
        const double tz = z * (Bm[6] * x + Bm[7] * y + Bm[8]) + b[2];
        const double tx = (z * (Bm[0] * x + Bm[1] * y + Bm[2]) + b[0]) / tz;
        const double ty = (z * (Bm[3] * x + Bm[4] * y + Bm[5]) + b[1]) / tz;
        const double nx = std::floor(tx + 0.5), ny = std::floor(ty + 0.5);
        vis = tz > 0 && nx >= 0 && nx < W && ny >= 0 && ny < H &&
              p.S_t[static_cast<int64_t>(ny) * W + static_cast<int64_t>(nx)] > thr;
        if (vis) {
          const double fx = std::floor(tx), fy = std::floor(ty);
          const double wx = tx - fx, wy = ty - fy;
          const double ws[4] = {(1 - wx) * (1 - wy), wx * (1 - wy), (1 - wx) * wy, wx * wy};
          int64_t tap[4];
          double w[4], wsum = 0;
          int ntap = 0;
          for (int k = 0; k < 4; ++k) {
            const double ux = fx + (k & 1), vy = fy + (k >> 1);
            if (ws[k] <= 0 || ux < 0 || ux >= W || vy < 0 || vy >= H) continue;
            const int64_t i = static_cast<int64_t>(vy) * W + static_cast<int64_t>(ux);
            if (!(p.S_t[i] > thr)) continue;
            tap[ntap] = i;
            w[ntap++] = ws[k];
            wsum += ws[k];
          }
          for (int64_t ch = 0; ch < C; ++ch) {
            const float* img = p.I_t + ch * HW;
            double acc = 0;
            for (int k = 0; k < ntap; ++k) acc += w[k] * img[tap[k]];
            p.I_d[ch * HW + q] = static_cast<float>(acc / wsum);
          }
        }
      }
      const bool occ = !vis && p.S_s[q] > thr;
      p.V[q] = vis ? 1.f : 0.f;
      p.O[q] = occ ? 1.f : 0.f;
      if (!vis) {
        for (int64_t ch = 0; ch < C; ++ch) p.I_d[ch * HW + q] = occ ? 0.f : p.I_s[ch * HW + q];
      }
    }
  }
}

void check_map(const Tensor& x, int64_t B, int64_t H, int64_t W, const char* name) {
  DD_CHECK(x.dim() == 4 && x.size(0) == B && x.size(1) == 1 && x.size(2) == H && x.size(3) == W,
           "domd: ", name, " must be [B, 1, H, W] = [", B, ", 1, ", H, ", ", W, "], got ",
           x.shape_str());
}

void check_mat(const Tensor& x, int64_t B, const char* name) {
  DD_CHECK(x.dim() == 3 && x.size(0) == B && x.size(1) == 4 && x.size(2) == 4, "domd: ", name,
           " must be [B, 4, 4] with B = ", B, ", got ", x.shape_str());
}

}  // namespace

DomdResult domd(const Tensor& I_t, const Tensor& I_s, const Tensor& S_t, const Tensor& S_s,
                const Tensor& depth_t, const Tensor& T_ts, const Tensor& K, const Tensor& inv_K,
                const DomdOptions& options) {
  const profile::Scope profile_scope("domd");
  DD_CHECK(I_t.dim() == 4, "domd: I_t must be [B, C, H, W], got ", I_t.shape_str());
  DD_CHECK(I_s.shape() == I_t.shape(), "domd: I_s must have I_t's shape ", I_t.shape_str(),
           ", got ", I_s.shape_str());
  const int64_t B = I_t.size(0), C = I_t.size(1), H = I_t.size(2), W = I_t.size(3);
  check_map(S_t, B, H, W, "S_t");
  check_map(S_s, B, H, W, "S_s");
  check_map(depth_t, B, H, W, "depth_t");
  check_mat(T_ts, B, "T_ts");
  check_mat(K, B, "K");
  check_mat(inv_K, B, "inv_K");
  DD_CHECK(options.supersample >= 1, "domd: supersample must be >= 1, got ", options.supersample);
  // The source pixel index lives in the low 32 bits of a z-buffer key.
  DD_CHECK(H * W < (int64_t{1} << 32), "domd: ", H, "x", W, " has more than 2^32 pixels");

  // Detached contiguous copies: DOMD carries no gradient (METHOD.md section 4).
  const Tensor It = I_t.detach().contiguous(), Is = I_s.detach().contiguous();
  const Tensor St = S_t.detach().contiguous(), Ss = S_s.detach().contiguous();
  const Tensor D = depth_t.detach().contiguous();
  DomdResult out{Tensor::empty({B, C, H, W}), Tensor::empty({B, 1, H, W}),
                 Tensor::empty({B, 1, H, W})};

  const int nt = std::max(1, omp_get_max_threads());
  std::vector<uint64_t> keys(static_cast<size_t>(nt) * H * W);
  const int64_t HW = H * W;
  for (int64_t b = 0; b < B; ++b) {
    const Eigen::Matrix4d Kb = geometry::to_matrix4d(K, b);
    const Eigen::Matrix4d iKb = geometry::to_matrix4d(inv_K, b);
    const Eigen::Matrix4d T = geometry::to_matrix4d(T_ts, b);
    // T_{s->t} by a general 4x4 inverse in double: exact to rounding for any invertible T (for a
    // rigid one it is [R^T | -R^T t]); the authors' Euler round trip is not (METHOD.md sec. 9).
    const Eigen::Matrix4d T_inv = T.inverse();
    const Plane p{It.data() + b * C * HW,      Is.data() + b * C * HW,
                  St.data() + b * HW,          Ss.data() + b * HW,
                  D.data() + b * HW,           out.image.data() + b * C * HW,
                  out.visible.data() + b * HW, out.occluded.data() + b * HW};
    domd_plane(p, pixel_map(Kb, T, iKb), pixel_map(Kb, T_inv, iKb), C, H, W, options, keys.data(),
               nt);
  }
  return out;
}

}  // namespace dd::dynamicdepth
