// One training step's losses against PyTorch: dynamicdepth::step_losses on fixed network outputs
// (disparities of D^pr and D_t at four scales, poses, DOMD's I^d and O, the cost volume's argmin
// and confidence) and a fixed batch, against tests/reference/gen_step_fixtures.py, which computes
// every named term of METHOD.md section 6 and the gradient of the total with respect to every
// disparity and pose in float64, written from METHOD.md in the style of Monodepth2's and
// ManyDepth's trainers rather than from our code. Five cases: the defaults; switching, masking
// off with ManyDepth's reliable pixels and off-image masking; the per-scale photometric loss with
// ManyDepth's term on S_t; the "consistent" pixels without cycle consistency; matching_mask
// manydepth (every scale's consistency mask against the finest D^pr).
#include <catch2/catch.hpp>
#include <cmath>
#include <string>
#include <vector>

#include "core/ops.h"
#include "dynamicdepth/step_losses.h"
#include "fixture.h"

using namespace dd;
using namespace dd::dynamicdepth;

namespace {

constexpr int kScales = 4;

dd::test::Fixture load_step_fixture(const std::string& name) {
  return dd::test::load_fixture(std::string(DD_FIXTURE_DIR) + "/step/step_losses-" + name + ".bin");
}

// The batch the losses read: frames {t-1, t, t+1} (the same as the jittered copy: the losses
// compare the plain frames), S_t in the target's slot, K at four levels, the flags.
data::Batch batch_of(const dd::test::Fixture& f) {
  const Tensor I_t = f.tensor("I_t");
  data::Batch b;
  b.size = I_t.size(0);
  b.frames = stack({f.tensor("I_prev"), I_t, f.tensor("I_next")}, 1);  // [B, 3, 3, H, W]
  b.frames_aug = b.frames;
  b.offsets = {-1, 0, 1};
  b.target = 1;
  const Tensor S_t = f.tensor("S_t"), none = Tensor::zeros(S_t.shape());
  b.masks = stack({none, S_t, none}, 1);  // [B, 3, 1, H, W]
  for (int s = 0; s < kScales; ++s) {
    b.K[s] = f.tensor("K" + std::to_string(s));
    b.inv_K[s] = f.tensor("inv_K" + std::to_string(s));
  }
  b.static_camera = f.tensor("static_camera");
  b.zero_pose = f.tensor("zero_pose");
  b.colour_jittered = Tensor::zeros({b.size});
  return b;
}

// The network outputs, the disparities and poses as leaves that collect the total's gradient.
NetworkOutputs outputs_of(const dd::test::Fixture& f) {
  NetworkOutputs out;
  // A fixture's tensors are shared leaves: each case takes its own copies to differentiate.
  const auto leaf = [&f](const std::string& name) {
    Tensor t = f.tensor(name).clone();
    t.set_requires_grad();
    return t;
  };
  out.T_prev = leaf("T_prev");
  out.T_next = leaf("T_next");
  for (int s = 0; s < kScales; ++s) {
    out.disp_prior.push_back(leaf("disp_prior" + std::to_string(s)));
    out.disp_multi.push_back(leaf("disp_multi" + std::to_string(s)));
  }
  const Tensor zeros = Tensor::zeros(f.tensor("S_t").shape());
  // V is DOMD's output for the lookup frame's picture; no loss reads it.
  out.domd_prev = {f.tensor("Id_prev"), zeros, f.tensor("O_prev")};
  out.domd_next = {f.tensor("Id_next"), zeros, f.tensor("O_next")};
  out.cv_argmin_depth = f.tensor("cv_argmin_depth");
  out.cv_confidence = f.tensor("cv_confidence");
  return out;
}

Config config_of(const dd::test::Fixture& f) {
  Config c;
  std::vector<std::string> overrides;
  for (const auto& [key, value] : f.meta["params"].items())
    overrides.push_back(key + "=" + value.get<std::string>());
  apply_overrides(c, overrides);
  return c;
}

// |ours - reference| <= rtol * max |reference| + atol, element by element; reports the worst.
void check_close(const std::string& what, const Tensor& ours, const Tensor& ref, double rtol,
                 double atol) {
  INFO(what);
  REQUIRE(ours.defined());
  REQUIRE(ours.shape() == ref.shape());
  const std::vector<float> a = ours.to_vector(), b = ref.to_vector();
  double scale = 0, worst = 0;
  int64_t worst_at = -1;
  for (float v : b) scale = std::max(scale, std::abs(double(v)));
  for (size_t i = 0; i < a.size(); ++i) {
    const double d = std::abs(double(a[i]) - double(b[i]));
    if (d > worst) worst = d, worst_at = static_cast<int64_t>(i);
  }
  INFO("largest difference " << worst << " at element " << worst_at << " (reference scale " << scale
                             << ")");
  CHECK(worst <= rtol * scale + atol);
}

void check_case(const std::string& name) {
  const dd::test::Fixture f = load_step_fixture(name);
  INFO(f.name());
  const Config c = config_of(f);
  const data::Batch batch = batch_of(f);
  const NetworkOutputs out = outputs_of(f);
  Generator gen(0);  // unused: no automasking noise
  const StepResult r = step_losses(c, batch, out, Phase::Joint, gen, /*automask_noise=*/0.f);

  // Every term the reference computed, and no term it did not.
  std::vector<std::pair<std::string, Tensor>> ours = r.terms;
  ours.insert(ours.end(), r.coarse_terms.begin(), r.coarse_terms.end());
  size_t reference_terms = 0;
  for (const std::string& name_in_file : f.order)
    reference_terms += name_in_file.rfind("term:", 0) == 0;
  CHECK(ours.size() == reference_terms);
  for (const auto& [term, value] : ours) {
    REQUIRE(f.has("term:" + term));
    // Float32 sums of a few thousand float32 terms against float64: 1e-5 of the value.
    check_close(term, value, f.tensor("term:" + term), 1e-5, 1e-7);
  }

  r.total.backward();
  // The gradients pass through bilinear sampling, SSIM and a per-pixel minimum; float32 against
  // float64 keeps every element within 1e-4 of the largest one.
  for (int s = 0; s < kScales; ++s) {
    const std::string at = std::to_string(s);
    check_close("gradient of disp_prior" + at, out.disp_prior[s].grad(),
                f.tensor("grad_disp_prior" + at), 1e-4, 1e-9);
    check_close("gradient of disp_multi" + at, out.disp_multi[s].grad(),
                f.tensor("grad_disp_multi" + at), 1e-4, 1e-9);
  }
  check_close("gradient of T_prev", out.T_prev.grad(), f.tensor("grad_T_prev"), 1e-4, 1e-9);
  check_close("gradient of T_next", out.T_next.grad(), f.tensor("grad_T_next"), 1e-4, 1e-9);
}

}  // namespace

TEST_CASE("step parity: the default losses of a training step and their gradients match PyTorch",
          "[parity][step]") {
  check_case("default");
}

TEST_CASE("step parity: switching and masking off with the reliable pixels match PyTorch",
          "[parity][step]") {
  check_case("ablations");
}

TEST_CASE("step parity: the per-scale photometric losses match PyTorch", "[parity][step]") {
  check_case("per_scale");
}

TEST_CASE("step parity: the consistent pixels without cycle consistency match PyTorch",
          "[parity][step]") {
  check_case("consistent");
}

TEST_CASE("step parity: ManyDepth's matching mask judged by the finest prior matches PyTorch",
          "[parity][step]") {
  check_case("manydepth_mask");
}
