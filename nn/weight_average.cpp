#include "nn/weight_average.h"

#include <algorithm>

#include "core/autograd.h"
#include "core/error.h"
#include "core/profile.h"

namespace dd::nn {
namespace {

const char* kUpdates = "num_updates";

bool is_counter(const std::string& name) {
  const std::string suffix = "num_batches_tracked";
  return name.size() >= suffix.size() &&
         name.compare(name.size() - suffix.size(), suffix.size(), suffix) == 0;
}

}  // namespace

WeightAverage::WeightAverage(const Module& model, double decay) : decay_(decay) {
  DD_CHECK(decay >= 0.0 && decay < 1.0, "weight average: decay must be in [0, 1), got ", decay);
  NoGradGuard no_grad;
  for (const auto& [name, t] : model.state_dict()) {
    DD_CHECK(name != kUpdates, "weight average: the model has a tensor named '", kUpdates, "'");
    average_[name] = t.clone();
  }
}

double WeightAverage::decay_at(int64_t n) const {
  return std::min(decay_, (1.0 + double(n)) / (10.0 + double(n)));
}

void WeightAverage::update(const Module& model) {
  const profile::Scope profile_scope("weight_average");
  NoGradGuard no_grad;
  const StateDict live = model.state_dict();
  DD_CHECK(live.size() == average_.size(), "weight average: the model has ", live.size(),
           " tensors, the average ", average_.size());
  // a <- a + (1 - d)(w - a), the same as d a + (1 - d) w with one rounding less.
  const float keep_out = static_cast<float>(1.0 - decay_at(updates_));
  for (auto& [name, a] : average_) {
    auto it = live.find(name);
    DD_CHECK(it != live.end() && it->second.shape() == a.shape(),
             "weight average: the model's tensor '", name, "' is missing or has another shape");
    const Tensor w = it->second.contiguous();
    if (is_counter(name)) {
      a.copy_(w);
      continue;
    }
    float* ap = a.data();
    const float* wp = w.data();
    const int64_t n = a.numel();
#pragma omp parallel for simd schedule(static) if (n > 65536)
    for (int64_t i = 0; i < n; ++i) ap[i] += keep_out * (wp[i] - ap[i]);
  }
  updates_++;
}

StateDict WeightAverage::state_dict() const {
  StateDict out = average_;
  out[kUpdates] = Tensor::scalar(static_cast<float>(updates_));
  return out;
}

void WeightAverage::load_state_dict(const StateDict& state, const std::string& source) {
  for (const auto& [name, a] : average_) {
    auto it = state.find(name);
    DD_CHECK(it != state.end(), source, ": missing averaged tensor '", name, "'");
    DD_CHECK(it->second.shape() == a.shape(), source, ": averaged tensor '", name, "' has shape ",
             it->second.shape_str(), " but the model's is ", a.shape_str());
  }
  auto count = state.find(kUpdates);
  DD_CHECK(count != state.end() && count->second.numel() == 1, source,
           ": the weight average lacks its update count '", kUpdates, "'");
  DD_CHECK(state.size() == average_.size() + 1, source, ": the weight average has ",
           state.size() - 1, " tensors, the model ", average_.size());
  NoGradGuard no_grad;
  for (auto& [name, a] : average_) a.copy_(state.at(name));
  // Stored as float: exact for counts below 2^24 updates.
  updates_ = static_cast<int64_t>(count->second.item());
}

AveragedWeightsScope::AveragedWeightsScope(Module& model, const WeightAverage& average)
    : model_(model) {
  NoGradGuard no_grad;
  for (const auto& [name, t] : model.state_dict()) live_[name] = t.clone();
  model_.load_state_dict(average.averaged(), "weight average");
}

AveragedWeightsScope::~AveragedWeightsScope() {
  model_.load_state_dict(live_, "the model's own weights");
}

}  // namespace dd::nn
