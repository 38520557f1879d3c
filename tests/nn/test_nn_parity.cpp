// Parity of the networks with PyTorch: ResNet18Encoder (train, eval, two frames; and at stem
// widths 32 and 16), DepthDecoder (and at width 8), PoseDecoder (and with 64 hidden channels) and
// Adam against tests/reference/gen_nn_fixtures.py (tests/reference/FORMAT_NN.md), and a weight
// file made by tools/convert_torch_weights.py loaded by name.
//
// No weights are stored: every parameter, input and output weight g_i is recomputed here from the
// hash of tests/reference/nn_reference.py (first checked bit for bit). We run forward, then
// backward of L = sum_i sum(out_i * g_i), and compare with PyTorch's float64 results (rounded once
// to float32), so every difference is our float32 arithmetic.
//
// Tolerances. Deep networks accumulate float32 rounding (each convolution sums up to 4608
// products; an error 20 layers deep is amplified by every layer after it), so absolute
// tolerances are relative to the size of the tensor compared, rms = sqrt(mean(ref^2)):
//   forward  (outputs, BatchNorm running statistics): |ours - torch| <= 1e-4 rms + 1e-3 |torch|
//   gradient (inputs, parameter elements):            |ours - torch| <= 3e-4 rms + 3e-3 |torch|
//                                                                      + kink allowance
// and for a parameter gradient g of n elements, of which sums are stored, with eps = 1e-4:
//   |d sum(g)| <= eps sqrt(n) |g|,  |d sum(g^2)| <= 2 eps |g|^2,  |d sum(g probe)| <= eps |g|
// (each beyond its kink allowance). The first two hold whenever |dg| <= eps |g|; the probe is
// uniform in [-1, 1) and independent of the error, so sum(dg probe) has standard deviation
// |dg| / sqrt(3) and the bound asks |dg| / |g| <~ 2e-4.
// Measured worst (GCC 12 -O3 -march=native, 2 threads; DD_PARITY_VERBOSE=1 prints every
// comparison): forward 3.8e-5 rms (out4, the deepest map; normwise 5.8e-6); gradients, away
// from kinks, 4.2e-5 rms (ResNet, layer4.1.conv1.weight), 1.4e-5 rms (DepthDecoder),
// 2.5e-6 rms (PoseDecoder); sums 7.3e-6 of their bound's scale. So the bounds leave 2.5x to 7x
// (forward) and 7x (gradients) of margin for other compilers and thread counts, and are still
// 1000x tighter than any wiring mistake (a wrong stride, padding, skip connection, BatchNorm
// mode or gradient term gives errors of order rms). The narrower networks (width 32 and 16
// encoders, width-8 depth decoder, 64-channel pose decoder) at their smaller sizes: forward
// 2.4e-5 rms, gradients 6.0e-5 rms, sums 1.0e-5; at worst 0.10 of a bound (err / bound).
//
// Kinks. A ReLU input or max-pool gap closer to its kink than float32's error can be decided the
// other way by any float32 implementation; that element's gradient then takes the other path,
// and the layers below spread the change (measured: up to 20% of rms on a BatchNorm bias, 0.6%
// normwise on the input gradient, from one flipped ReLU at layer4.0). At this size about two
// such flips per ResNet case are expected, so they cannot be designed away. The generator lists
// every decision within 8 float32-error widths of its kink (meta "near_kinks", about 10 per
// case), reruns the reference with each one flipped, and stores the sum of the changes as a
// per-element allowance ("kink:" tensors, 0 where no near-kink reaches). Elements that need it
// are counted in the messages.
#include <catch2/catch.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "core/autograd.h"
#include "core/ops.h"
#include "fixture.h"
#include "nn/decoders.h"
#include "nn/optim.h"
#include "nn/resnet.h"
#include "nn/safetensors.h"

namespace {

using dd::Shape;
using dd::Tensor;
using dd::nn::Module;
using dd::test::Fixture;
using json = nlohmann::json;

// ---- the hash of nn_reference.py ----

uint32_t fnv1a32(const std::string& key) {
  uint32_t h = 2166136261u;
  for (unsigned char c : key) {
    h ^= c;
    h *= 16777619u;
  }
  return h;
}

// Wellons' lowbias32: a 32-bit integer hash with good avalanche.
uint32_t mix32(uint32_t x) {
  x ^= x >> 16;
  x *= 0x7feb352du;
  x ^= x >> 15;
  x *= 0x846ca68bu;
  x ^= x >> 16;
  return x;
}

// Fills `t` (contiguous) with float32(offset + scale * (v_i - 0.5)). scale is a float32 number,
// so the product is exact in double and a fused multiply-add gives the same result.
void fill_hashed(Tensor& t, const json& rule) {
  REQUIRE(t.is_contiguous());
  const uint32_t h = fnv1a32(rule.at("key").get<std::string>());
  const double offset = rule.at("offset").get<double>(), scale = rule.at("scale").get<double>();
  float* p = t.data();
  for (int64_t i = 0; i < t.numel(); ++i) {
    const uint32_t u = mix32(h + static_cast<uint32_t>(i) * 0x9E3779B9u);
    const double v = static_cast<double>(u >> 8) * 0x1p-24;
    p[i] = static_cast<float>(offset + scale * (v - 0.5));
  }
}

Tensor hashed(const json& rule) {
  Tensor t = Tensor::empty(rule.at("shape").get<Shape>());
  fill_hashed(t, rule);
  return t;
}

// ---- comparisons ----

bool verbose() {
  const char* v = std::getenv("DD_PARITY_VERBOSE");
  return v && *v && std::string(v) != "0";
}

struct Tol {
  double atol_rms, rtol;  // |d| <= atol_rms * rms(ref) + rtol * |ref|
};
constexpr Tol kForward{1e-4, 1e-3};
constexpr Tol kGrad{3e-4, 3e-3};
constexpr double kGradNorm = 1e-4;  // eps of the normwise checks

std::string index_str(int64_t flat, const Shape& shape) {
  Shape idx(shape.size());
  for (size_t d = shape.size(); d-- > 0;) {
    idx[d] = flat % shape[d];
    flat /= shape[d];
  }
  return dd::shape_str(idx);
}

double rms_of(const std::vector<float>& w) {
  double s = 0;
  for (float x : w) s += double(x) * x;
  return w.empty() ? 0 : std::sqrt(s / double(w.size()));
}

// Elementwise check of `got` against `want`: |got - want| <= atol_rms rms + rtol |want| + allow,
// where `allow` (empty: 0) is the kink allowance of each element. `idx` (optional) gives the
// flat index of element i in a tensor of `shape`, for messages.
void check_values(const std::vector<float>& g, const std::vector<float>& w, double rms, Tol tol,
                  const std::string& what, const Shape& shape, const std::vector<int64_t>& idx = {},
                  const std::vector<float>& allow = {}) {
  REQUIRE(g.size() == w.size());
  REQUIRE((allow.empty() || allow.size() == w.size()));
  double worst_ratio = 0, max_abs = 0, err2 = 0, ref2 = 0;
  int64_t worst = -1, failing = 0, kinked = 0;
  for (size_t i = 0; i < g.size(); ++i) {
    const double err = std::fabs(double(g[i]) - double(w[i]));
    const double base = tol.atol_rms * rms + tol.rtol * std::fabs(double(w[i]));
    const double bound = base + (allow.empty() ? 0.0 : double(allow[i]));
    failing += !(err <= bound);  // NaN fails
    kinked += err > base && err <= bound;
    const double ratio = std::isnan(err) ? INFINITY : bound > 0 ? err / bound : (err > 0) * 1e30;
    if (worst < 0 || ratio > worst_ratio) worst_ratio = ratio, worst = int64_t(i);
    if (std::isnan(err) || err > max_abs) max_abs = err;
    err2 += err * err;
    ref2 += double(w[i]) * w[i];
  }
  std::ostringstream msg;
  msg << what << ": " << g.size() << " elements, rms " << rms << ", " << failing << " outside "
      << tol.atol_rms << " rms + " << tol.rtol << " |ref|";
  if (!allow.empty()) msg << " + kink allowance (" << kinked << " need it)";
  msg << "; max |err| " << max_abs << " (" << max_abs / (rms > 0 ? rms : 1) << " rms), normwise "
      << std::sqrt(err2 / (ref2 > 0 ? ref2 : 1));
  if (worst >= 0) {
    const int64_t flat = idx.empty() ? worst : idx[size_t(worst)];
    msg << "; worst " << index_str(flat, shape) << " ours " << g[size_t(worst)] << " torch "
        << w[size_t(worst)] << " (err/bound " << worst_ratio << ")";
  }
  if (verbose()) std::printf("parity %s\n", msg.str().c_str());
  INFO(msg.str());
  CHECK(failing == 0);
}

std::vector<float> allowance(const Fixture& f, const std::string& name) {
  return f.has("kink:" + name) ? f.tensor("kink:" + name).to_vector() : std::vector<float>{};
}

void check_tensor(const Tensor& got, const Tensor& want, Tol tol, const std::string& what,
                  const std::vector<float>& allow = {}) {
  REQUIRE(got.defined());
  INFO(what << ": shape ours " << got.shape_str() << ", torch " << want.shape_str());
  REQUIRE(got.shape() == want.shape());
  const std::vector<float> w = want.to_vector();
  check_values(got.to_vector(), w, rms_of(w), tol, what, want.shape(), {}, allow);
}

// A parameter's gradient against its stored statistics and samples (or its whole gradient).
void check_param_grad(const Fixture& f, const std::string& name, const Tensor& grad,
                      const json& rule, const std::string& what) {
  INFO(what);
  REQUIRE(grad.defined());
  const std::vector<float> g = grad.to_vector();
  const int64_t n = int64_t(g.size());
  const std::vector<float> stats = f.tensor("grad_stats:" + name).to_vector();  // sum, sum^2, probe
  const double norm = std::sqrt(double(stats[1]));
  const double rms = norm / std::sqrt(double(n));

  if (f.has("grad:" + name)) {
    check_tensor(grad, f.tensor("grad:" + name), kGrad, what, allowance(f, "grad:" + name));
  } else {
    const std::vector<float> fidx = f.tensor("grad_idx:" + name).to_vector();
    const std::vector<float> want = f.tensor("grad_sample:" + name).to_vector();
    std::vector<int64_t> idx;
    std::vector<float> got;
    for (float x : fidx) {
      idx.push_back(int64_t(x));
      got.push_back(g[size_t(x)]);
    }
    check_values(got, want, rms, kGrad, what + " (64 samples)", grad.shape(), idx,
                 allowance(f, "grad_sample:" + name));
  }

  json probe_rule = rule;
  probe_rule["key"] = "probe:" + rule.at("key").get<std::string>();
  probe_rule["shape"] = Shape{n};
  probe_rule["offset"] = 0.0;
  probe_rule["scale"] = 2.0;
  const std::vector<float> probe = hashed(probe_rule).to_vector();
  double sum = 0, sum2 = 0, dot = 0;
  for (int64_t i = 0; i < n; ++i) {
    sum += g[size_t(i)];
    sum2 += double(g[size_t(i)]) * g[size_t(i)];
    dot += double(g[size_t(i)]) * probe[size_t(i)];
  }
  // Each statistic's error, less its kink allowance, relative to its scale.
  std::vector<float> u = allowance(f, "grad_stats:" + name);
  if (u.empty()) u.assign(3, 0.f);
  auto excess = [](double got, double want, double allow) {
    return std::max(0.0, std::fabs(got - want) - allow);
  };
  const double d_sum = excess(sum, stats[0], u[0]) / (std::sqrt(double(n)) * norm);
  const double d_sum2 = excess(sum2, stats[1], u[1]) / (2 * double(stats[1]));
  const double d_dot = excess(dot, stats[2], u[2]) / norm;
  std::ostringstream msg;
  msg << what << " stats: |g| " << norm << "; d sum / (sqrt(n) |g|) " << d_sum
      << ", d sum(g^2) / (2 |g|^2) " << d_sum2 << ", d probe / |g| " << d_dot << " (bound "
      << kGradNorm << "; beyond the kink allowances " << u[0] << ", " << u[1] << ", " << u[2]
      << ")";
  if (verbose()) std::printf("parity %s\n", msg.str().c_str());
  INFO(msg.str());
  CHECK(d_sum <= kGradNorm);
  CHECK(d_sum2 <= kGradNorm);
  CHECK(d_dot <= kGradNorm);
}

Fixture load_nn_fixture(const std::string& name) {
  return dd::test::load_fixture(std::string(DD_FIXTURE_DIR) + "/nn/" + name + ".bin");
}

// Our parameter names must be the fixture's (torch's named_parameters order), then each is filled
// with its hash.
void hash_parameters(Module& m, const Fixture& f) {
  std::vector<std::string> ours;
  for (const auto& [name, p] : m.named_parameters()) ours.push_back(name);
  const auto theirs = f.meta.at("params").get<std::vector<std::string>>();
  REQUIRE(ours == theirs);
  for (auto& [name, p] : m.named_parameters()) {
    Tensor t = p;
    const json& rule = f.meta.at("hashed").at(name);
    INFO("parameter " << name << ": ours " << t.shape_str());
    REQUIRE(t.shape() == rule.at("shape").get<Shape>());  // e.g. a network of another width
    fill_hashed(t, rule);
  }
}

// Forward through `run`, backward of sum_i sum(out_i * g_i), then every comparison.
template <typename Run>
void check_network(Module& m, const Fixture& f, Run run) {
  const json& hashes = f.meta.at("hashed");
  if (verbose())
    for (const auto& k : f.meta.at("near_kinks"))
      std::printf("parity %s near kink: %s %s value %g (float32 width %g)\n", f.name().c_str(),
                  k.at("site").get<std::string>().c_str(), k.at("index").dump().c_str(),
                  k.at("value").get<double>(), k.at("width").get<double>());
  std::vector<Tensor> inputs;
  for (const auto& name : f.meta.at("inputs").get<std::vector<std::string>>())
    inputs.push_back(hashed(hashes.at(name)).set_requires_grad());
  const std::vector<Tensor> outs = run(inputs);
  const auto out_names = f.meta.at("outputs").get<std::vector<std::string>>();
  REQUIRE(outs.size() == out_names.size());
  Tensor loss;
  for (size_t i = 0; i < outs.size(); ++i) {
    check_tensor(outs[i], f.tensor(out_names[i]), kForward, f.name() + " " + out_names[i]);
    Tensor term = dd::sum(dd::mul(outs[i], hashed(hashes.at("gout" + std::to_string(i)))));
    loss = loss.defined() ? dd::add(loss, term) : term;
  }
  loss.backward();
  const auto in_names = f.meta.at("inputs").get<std::vector<std::string>>();
  for (size_t i = 0; i < inputs.size(); ++i)
    check_tensor(inputs[i].grad(), f.tensor("grad_" + in_names[i]), kGrad,
                 f.name() + " grad_" + in_names[i], allowance(f, "grad_" + in_names[i]));
  for (const auto& [name, p] : m.named_parameters())
    check_param_grad(f, name, p.grad(), hashes.at(name), f.name() + " grad " + name);
}

void check_resnet(const std::string& case_name) {
  const Fixture f = load_nn_fixture(case_name);
  INFO("fixture " << f.path);
  const int frames = f.meta.at("num_frames").get<int>();
  const bool training = f.meta.at("training").get<bool>();
  const int64_t width = f.meta.value("width", int64_t{64});  // stem width; 64 unless the meta says
  dd::Generator gen(1);
  dd::nn::ResNet18Encoder enc(frames, gen, width);
  REQUIRE(enc.channels == dd::nn::resnet18_channels(width));
  hash_parameters(enc, f);
  dd::nn::StateDict sd = enc.state_dict();
  const auto bns = f.meta.at("batch_norms").get<std::vector<std::string>>();
  if (!training) {
    dd::NoGradGuard no_grad;
    for (const auto& bn : bns) {
      sd.at(bn + ".running_mean").copy_(f.tensor("running_mean:" + bn));
      sd.at(bn + ".running_var").copy_(f.tensor("running_var:" + bn));
    }
  }
  enc.train(training);
  check_network(enc, f, [&](const std::vector<Tensor>& in) { return enc.forward(in[0]); });
  for (const auto& bn : bns) {
    if (training) {
      check_tensor(sd.at(bn + ".running_mean"), f.tensor("running_mean_out:" + bn), kForward,
                   f.name() + " " + bn + ".running_mean after");
      check_tensor(sd.at(bn + ".running_var"), f.tensor("running_var_out:" + bn), kForward,
                   f.name() + " " + bn + ".running_var after");
    } else {  // eval leaves the statistics alone
      CHECK(sd.at(bn + ".running_mean").to_vector() == f.tensor("running_mean:" + bn).to_vector());
    }
    CHECK(sd.at(bn + ".num_batches_tracked").item() == (training ? 1.f : 0.f));
  }
}

// A DepthDecoder of the fixture's "width" over encoder maps of "encoder_channels" (absent:
// Monodepth2's decoder, width 16 over ResNet18's 64, 64, 128, 256, 512).
void check_depth_decoder(const std::string& case_name) {
  const Fixture f = load_nn_fixture(case_name);
  INFO("fixture " << f.path);
  const auto enc_channels =
      f.meta.value("encoder_channels", std::array<int64_t, 5>{64, 64, 128, 256, 512});
  const int64_t width = f.meta.value("width", int64_t{16});
  dd::Generator gen(2);
  dd::nn::DepthDecoder dec(gen, enc_channels, width);
  hash_parameters(dec, f);
  check_network(dec, f, [&](const std::vector<Tensor>& in) { return dec.forward(in); });
}

// A PoseDecoder of the fixture's "hidden" channels over "encoder_channels" (absent: Monodepth2's,
// 512 -> 256).
void check_pose_decoder(const std::string& case_name) {
  const Fixture f = load_nn_fixture(case_name);
  INFO("fixture " << f.path);
  dd::Generator gen(3);
  dd::nn::PoseDecoder dec(gen, f.meta.value("encoder_channels", int64_t{512}),
                          f.meta.value("hidden", int64_t{256}));
  hash_parameters(dec, f);
  check_network(dec, f, [&](const std::vector<Tensor>& in) {
    return std::vector<Tensor>{dec.forward(in[0])};
  });
}

}  // namespace

TEST_CASE("nn parity: the C++ hash reproduces nn_reference.py bit for bit", "[parity][nn]") {
  const Fixture f = load_nn_fixture("hash-check");
  for (const char* name : {"a", "b", "c", "d"}) {
    INFO("tensor " << name);
    const Tensor got = hashed(f.meta.at("hashed").at(name));
    REQUIRE(got.shape() == f.tensor(name).shape());
    CHECK(got.to_vector() == f.tensor(name).to_vector());  // exact
  }
  const json& r = f.meta.at("idx");
  const uint32_t h = fnv1a32(r.at("key").get<std::string>());
  const std::vector<float> idx = f.tensor("idx").to_vector();
  for (size_t k = 0; k < idx.size(); ++k)
    CHECK(float(mix32(h + uint32_t(k) * 0x9E3779B9u) % r.at("numel").get<uint32_t>()) == idx[k]);
}

// ResNet18 at batch 2, 3 x 64 x 208 (208 = 6.5 x 32: layer4 is 13 -> 7 wide), training mode
// (batch statistics; the running statistics after the step are compared too).
TEST_CASE("nn parity: ResNet18Encoder in training mode matches torchvision", "[parity][nn]") {
  check_resnet("resnet18-train");
}

TEST_CASE("nn parity: ResNet18Encoder in eval mode (running statistics) matches torchvision",
          "[parity][nn]") {
  check_resnet("resnet18-eval");
}

TEST_CASE("nn parity: the two-frame (6-channel) ResNet18Encoder matches torchvision",
          "[parity][nn]") {
  check_resnet("resnet18_2frames-train");
}

TEST_CASE("nn parity: DepthDecoder matches Monodepth2's decoder", "[parity][nn]") {
  check_depth_decoder("depth_decoder-train");
}

TEST_CASE("nn parity: PoseDecoder matches Monodepth2's pose decoder", "[parity][nn]") {
  check_pose_decoder("pose_decoder-train");
}

// The narrower networks of configs 'encoder_width', 'decoder_width' and 'pose_width', on smaller
// inputs (batch 2, 36 x 40 for the encoders: odd sizes at every stride down to 2 x 2 at layer4;
// one 64 x 64 image's maps for the depth decoder, 2 x 2 at the deepest), against the same layouts
// built in PyTorch (nn_reference.py), with the same tolerances as the full-width cases. (Not 32
// rows: 1 row at layer4 leaves train-mode BatchNorm 4 values per channel there, so ill-conditioned
// that torch's own float32 pass misses these bounds by up to 1.2x; at 36 x 40 it reaches 0.17x.)
TEST_CASE("nn parity: ResNet18Encoder of width 32 in training mode matches PyTorch",
          "[parity][nn]") {
  check_resnet("resnet18_w32-train");
}

TEST_CASE("nn parity: the two-frame ResNet18Encoder of width 16 (the pose encoder) matches PyTorch",
          "[parity][nn]") {
  check_resnet("resnet18_w16_2frames-train");
}

TEST_CASE("nn parity: DepthDecoder of width 8 over the width-32 encoder matches PyTorch",
          "[parity][nn]") {
  check_depth_decoder("depth_decoder_w8-train");
}

TEST_CASE("nn parity: PoseDecoder with 64 hidden channels over 128 input channels matches PyTorch",
          "[parity][nn]") {
  check_pose_decoder("pose_decoder_h64-train");
}

// Three steps of torch.optim.Adam, with exact-zero gradients and gradients near eps. Parameters
// are O(1): one float32 rounding per step is 6e-8; the bound 1e-6 + 1e-6 |p| allows a few
// roundings of each step and nothing more (a wrong bias correction moves p by ~1e-4); measured
// worst 1.2e-7. exp_avg matches to 5e-7 of its rms. AdamOptions holds the betas in double, as
// torch does, so (1 - beta2) is the double 1 - 0.999 rounded once and exp_avg_sq matches to a
// few float32 roundings too (with a float beta2 it was 1.287e-5 relative low in every element).
TEST_CASE("nn parity: Adam matches torch.optim.Adam", "[parity][nn]") {
  for (const char* case_name : {"adam-wd0", "adam-wd0.01"}) {
    const Fixture f = load_nn_fixture(case_name);
    INFO("fixture " << f.path);
    const auto names = f.meta.at("params").get<std::vector<std::string>>();
    dd::nn::NamedTensors params;
    for (const auto& n : names) params.emplace_back(n, f.tensor(n).clone().set_requires_grad());
    dd::nn::AdamOptions opt;
    opt.lr = f.meta.at("lr").get<double>();
    opt.beta1 = f.meta.at("beta1").get<double>();
    opt.beta2 = f.meta.at("beta2").get<double>();
    opt.eps = f.meta.at("eps").get<double>();
    opt.weight_decay = f.meta.at("weight_decay").get<double>();
    dd::nn::Adam adam(params, opt);
    const int steps = f.meta.at("steps").get<int>();
    for (int k = 1; k <= steps; ++k) {
      for (auto& [n, p] : params)
        p.impl().grad = f.tensor("grad" + std::to_string(k) + ":" + n).clone().impl_ptr();
      adam.step();
      for (auto& [n, p] : params) {
        const std::string what = f.name() + " step " + std::to_string(k) + " " + n;
        const std::vector<float> w = f.tensor("param" + std::to_string(k) + ":" + n).to_vector();
        const std::vector<float> g = p.to_vector();
        for (size_t i = 0; i < w.size(); ++i) {
          INFO(what << " element " << i << ": ours " << g[i] << " torch " << w[i]);
          CHECK(std::fabs(double(g[i]) - w[i]) <= 1e-6 + 1e-6 * std::fabs(double(w[i])));
        }
      }
    }
    const dd::nn::StateDict state = adam.state_dict();
    for (const auto& n : names) {
      check_tensor(state.at(n + ".exp_avg"), f.tensor("exp_avg:" + n), {1e-5, 1e-5},
                   f.name() + " exp_avg " + n);
      check_tensor(state.at(n + ".exp_avg_sq"), f.tensor("exp_avg_sq:" + n), {1e-6, 1e-6},
                   f.name() + " exp_avg_sq " + n);
      CHECK(state.at(n + ".step").item() == float(steps));
    }
  }
}

// tools/convert_torch_weights.py on a torchvision BasicBlock state dict (with fc.*, an int64
// num_batches_tracked and a float64 tensor): the file loads into nn::BasicBlock by name, and every
// value is exactly the hashed float32 value PyTorch held.
TEST_CASE("nn parity: a state dict converted by convert_torch_weights.py loads by name",
          "[parity][nn]") {
  const Fixture f = load_nn_fixture("convert-basicblock");
  const std::string path =
      std::string(DD_FIXTURE_DIR) + "/nn/" + f.meta.at("safetensors").get<std::string>();
  const dd::nn::StateDict file = dd::nn::load_safetensors(path);
  for (const auto& n : f.meta.at("dropped").get<std::vector<std::string>>())
    CHECK(file.count(n) == 0);
  dd::Generator gen(4);
  dd::nn::BasicBlock block(4, 8, 2, gen);
  std::vector<std::string> ours, theirs = f.meta.at("names").get<std::vector<std::string>>();
  for (const auto& [n, t] : block.state_dict()) ours.push_back(n);
  std::sort(theirs.begin(), theirs.end());
  CHECK(ours == theirs);  // state_dict() is a std::map: sorted
  block.load_state_dict(file, path);
  const dd::nn::StateDict sd = block.state_dict();
  for (const auto& [n, rule] : f.meta.at("hashed").items()) {
    INFO("tensor " << n);
    REQUIRE(sd.count(n));
    CHECK(sd.at(n).to_vector() == hashed(rule).to_vector());  // exact: the conversion is lossless
  }
  for (const char* bn : {"bn1", "bn2", "downsample.1"})
    CHECK(sd.at(std::string(bn) + ".num_batches_tracked").item() ==
          f.meta.at("num_batches_tracked").get<float>());
}
