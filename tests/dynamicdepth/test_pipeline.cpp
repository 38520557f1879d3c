// The loss pipeline on real rendered frames: with the true depth and the true relative pose the
// warped source must match the target far better than with wrong depths. This is what training
// relies on: if it failed, the networks could not learn depth from the photometric loss.
#include <catch2/catch.hpp>

#include "core/autograd.h"
#include "core/ops.h"
#include "data/data_test_util.h"
#include "dynamicdepth/data/synthetic.h"
#include "dynamicdepth/losses.h"
#include "street_util.h"

using namespace dd;
using namespace dd::dynamicdepth;

TEST_CASE("true depth and pose give the lowest photometric error", "[pipeline]") {
  // Rendered afresh into this process's own folder (removed at exit): a folder kept from an
  // earlier run could hold an older renderer's frames.
  const dd_test::TempDir tmp;
  const std::string dir = tmp.str();
  dd_test::render_street(dir, 1, 4, 192, 64, 11);
  data::SyntheticOptions so;
  so.root = dir;
  so.split = "all";
  so.width = 192;
  so.height = 64;
  so.load_depth = true;
  so.load_poses = true;
  data::SyntheticDataset ds(so);
  Generator gen(0);
  const data::Sample s = ds.get(1, gen);  // frames 0, 1, 2
  REQUIRE(s.has_depth);
  REQUIRE(s.has_poses);
  const Tensor I_t = s.frames.select(0, 1).unsqueeze(0).contiguous();
  const Tensor I_next = s.frames.select(0, 2).unsqueeze(0).contiguous();
  const Tensor T = s.gt_poses.select(0, 2).unsqueeze(0).contiguous();  // T_{t->t+1}
  const Tensor K = s.K[0].unsqueeze(0), inv_K = s.inv_K[0].unsqueeze(0);
  // The rendered depth is at the training size here; sky (0) set far.
  Tensor depth = s.depth_gt.unsqueeze(0).contiguous();
  REQUIRE(depth.size(2) == 64);
  const Tensor valid = gt(depth, 0.f);
  depth = where(valid, depth, Tensor::full(depth.shape(), 80.f));
  const Tensor static_px =
      mul(valid, sub(Tensor::ones(valid.shape()), s.masks.select(0, 1).unsqueeze(0)));
  auto error = [&](const Tensor& d) {
    const WarpedSource w = warp_source(I_next, Tensor(), d, T, K, inv_K);
    const Tensor e = photometric_error(I_t, w.image);
    return sum(mul(e, static_px)).item() / sum(static_px).item();
  };
  const double e_true = error(depth);
  const double e_near = error(mul(depth, 0.5f)), e_far = error(mul(depth, 2.f));
  const double e_const = error(Tensor::full(depth.shape(), 10.f));
  const double e_tiny = error(Tensor::full(depth.shape(), 0.1f));
  INFO("true " << e_true << " x0.5 " << e_near << " x2 " << e_far << " const10 " << e_const
               << " const0.1 " << e_tiny);
  CHECK(e_true < 0.6 * e_near);
  CHECK(e_true < 0.6 * e_far);
  CHECK(e_true < 0.6 * e_const);
  CHECK(e_true < 0.6 * e_tiny);
  // And the true length of the motion: the translation 10 % shorter or longer fits worse (the
  // depth-to-pose scale of trained models, docs/METHOD_NOTES.md, is not the data's).
  auto error_scaled = [&](float scale) {
    Tensor Ts = T.clone();
    for (int r = 0; r < 3; ++r) Ts.data()[r * 4 + 3] *= scale;
    const WarpedSource w = warp_source(I_next, Tensor(), depth, Ts, K, inv_K);
    return sum(mul(photometric_error(I_t, w.image), static_px)).item() / sum(static_px).item();
  };
  const double e_short = error_scaled(0.9f), e_long = error_scaled(1.1f);
  INFO("translation x0.9 " << e_short << " x1.1 " << e_long);
  CHECK(e_true < e_short);
  CHECK(e_true < e_long);
}
