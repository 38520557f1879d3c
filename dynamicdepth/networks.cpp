#include "dynamicdepth/networks.h"

#include <algorithm>

#include "core/autograd.h"
#include "core/ops.h"
#include "core/profile.h"

namespace dd::dynamicdepth {

DepthNet::DepthNet(Generator& gen, NetworkWidths widths) {
  encoder =
      register_module("encoder", std::make_shared<nn::ResNet18Encoder>(1, gen, widths.encoder));
  depth = register_module(
      "depth", std::make_shared<nn::DepthDecoder>(gen, encoder->channels, widths.decoder));
}

std::vector<Tensor> DepthNet::forward(const Tensor& image) {
  return depth->forward(encoder->forward(image));
}

PoseNet::PoseNet(Generator& gen, NetworkWidths widths) {
  encoder = register_module("encoder", std::make_shared<nn::ResNet18Encoder>(2, gen, widths.pose));
  pose = register_module(
      "pose", std::make_shared<nn::PoseDecoder>(gen, encoder->channels[4], 4 * widths.pose));
}

void PoseNet::set_initial_forward_motion(double distance) {
  constexpr int kTranslationZ = 5;  // outputs: axis-angle 0-2, translation 3-5
  pose->net[3]->bias.data()[kTranslationZ] = float(-distance / nn::PoseDecoder::kOutputScale);
}

Tensor PoseNet::forward(const Tensor& earlier, const Tensor& later) {
  DD_CHECK(earlier.shape() == later.shape(), "PoseNet: frames have shapes ", earlier.shape_str(),
           " and ", later.shape_str());
  return pose->forward(encoder->forward(concat({earlier, later}, 1))[4]);
}

MatchingEncoder::MatchingEncoder(int64_t bins, AdaptiveBins initial, Generator& gen, int64_t width)
    : nn::ResNet18Encoder(1, gen, width), num_bins(bins), spacing(initial.spacing) {
  DD_CHECK(bins >= 2, "MatchingEncoder: need at least 2 depth bins, got ", bins);
  auto seq = register_module("reduce_conv", std::make_shared<nn::Module>());
  reduce_conv = seq->register_module(
      "0", std::make_shared<nn::Conv2d>(channels[1] + bins, channels[1], 3, 1, 1, true, gen));
  min_depth_bin = register_buffer("min_depth_bin", Tensor::scalar(float(initial.min_depth)));
  max_depth_bin = register_buffer("max_depth_bin", Tensor::scalar(float(initial.max_depth)));
}

void MatchingEncoder::load_pretrained_backbone(const nn::StateDict& imagenet,
                                               const std::string& source) {
  nn::StateDict values = imagenet;
  for (const auto& [name, t] : state_dict()) {
    if (name.rfind("reduce_conv.", 0) == 0 || name == "min_depth_bin" || name == "max_depth_bin") {
      values[name] = t.clone();
    }
  }
  load_pretrained(values, source);
}

Tensor MatchingEncoder::hypotheses() const {
  const float lo = min_depth_bin.item(), hi = max_depth_bin.item();
  if (spacing == BinSpacing::kLinear) return Tensor::linspace(lo, hi, num_bins);
  // Evenly spaced disparities from 1/hi up to 1/lo, read backwards so depth increases with i.
  std::vector<float> depths(num_bins);
  for (int64_t i = 0; i < num_bins; ++i) {
    const double t = double(num_bins - 1 - i) / double(num_bins - 1);
    depths[i] = float(1.0 / (1.0 / hi + (1.0 / lo - 1.0 / hi) * t));
  }
  depths.front() = lo;  // exact ends, as linspace gives them
  depths.back() = hi;
  return Tensor::from_vector(depths, {num_bins});
}

void MatchingEncoder::update_bins(const Tensor& prior_depth, double floor, double momentum,
                                  double min_factor, double max_factor) {
  const profile::Scope profile_scope("update_bins");
  DD_CHECK(prior_depth.dim() == 4 && prior_depth.size(1) == 1,
           "MatchingEncoder::update_bins: depth must be [B, 1, H, W], got ",
           prior_depth.shape_str());
  NoGradGuard no_grad;
  const Tensor flat = prior_depth.detach().reshape({prior_depth.size(0), -1});
  const double mean_min = mean(min(flat, 1).first).item();
  const double mean_max = mean(max(flat, 1).first).item();
  const double new_min = std::max(floor, min_factor * mean_min);
  const double new_max = max_factor * mean_max;
  min_depth_bin.data()[0] = float(momentum * min_depth_bin.item() + (1 - momentum) * new_min);
  max_depth_bin.data()[0] = float(momentum * max_depth_bin.item() + (1 - momentum) * new_max);
}

MatchingEncoder::Output MatchingEncoder::forward(const Tensor& image, const Tensor& lookup,
                                                 const Tensor& K_q, const Tensor& inv_K_q,
                                                 const Tensor& T, const Tensor& occlusion_q,
                                                 const std::vector<bool>& use_cv,
                                                 const CostVolumeOptions& options) {
  DD_CHECK(image.shape() == lookup.shape(), "MatchingEncoder: image ", image.shape_str(),
           " and lookup ", lookup.shape_str(), " differ");
  const int64_t B = image.size(0);
  DD_CHECK(static_cast<int64_t>(use_cv.size()) == B, "MatchingEncoder: use_cv has ", use_cv.size(),
           " flags for a batch of ", B);
  Output out;
  out.features.push_back(stem(image));
  const Tensor current =
      run_layer(1, nn::max_pool_3x3_s2(out.features.back()));  // [B, w, H/4, W/4]
  out.features.push_back(current);
  {
    NoGradGuard no_grad;
    const Tensor lookup_features = run_layer(1, nn::max_pool_3x3_s2(stem(lookup)));
    out.cost_volume = build_cost_volume(current.detach(), lookup_features, K_q, inv_K_q, T,
                                        hypotheses(), occlusion_q, options);
    // Samples without a usable lookup frame see a zero cost volume (ManyDepth).
    if (std::find(use_cv.begin(), use_cv.end(), false) != use_cv.end()) {
      std::vector<float> keep(use_cv.begin(), use_cv.end());
      const Tensor k = Tensor::from_vector(keep, {B, 1, 1, 1});
      out.cost_volume.cost = mul(out.cost_volume.cost, k);
      out.cost_volume.confidence = mul(out.cost_volume.confidence, k);
    }
  }
  Tensor x = relu(reduce_conv->forward(concat({current, out.cost_volume.cost}, 1)));
  for (int l = 2; l <= 4; ++l) {
    x = run_layer(l, x);
    out.features.push_back(x);
  }
  return out;
}

MatchingNet::MatchingNet(int64_t bins, AdaptiveBins initial, Generator& gen, NetworkWidths widths) {
  encoder = register_module("encoder",
                            std::make_shared<MatchingEncoder>(bins, initial, gen, widths.encoder));
  depth = register_module(
      "depth", std::make_shared<nn::DepthDecoder>(gen, encoder->channels, widths.decoder));
}

MatchingNet::Output MatchingNet::forward(const Tensor& image, const Tensor& lookup,
                                         const Tensor& K_q, const Tensor& inv_K_q, const Tensor& T,
                                         const Tensor& occlusion_q, const std::vector<bool>& use_cv,
                                         const CostVolumeOptions& options) {
  MatchingEncoder::Output enc =
      encoder->forward(image, lookup, K_q, inv_K_q, T, occlusion_q, use_cv, options);
  return {depth->forward(enc.features), enc.cost_volume};
}

}  // namespace dd::dynamicdepth
