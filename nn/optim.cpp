#include "nn/optim.h"

#include <cmath>

#include "core/autograd.h"
#include "core/profile.h"

namespace dd::nn {

Adam::Adam(NamedTensors params, AdamOptions options) : options_(options) {
  for (auto& [name, p] : params) {
    Slot s;
    s.name = name;
    s.param = p;
    s.exp_avg = Tensor::zeros(p.shape());
    s.exp_avg_sq = Tensor::zeros(p.shape());
    slots_.push_back(std::move(s));
  }
}

void Adam::step() {
  const profile::Scope profile_scope("adam");
  NoGradGuard no_grad;
  // Per-step scalars in double, then rounded once to float for the loop.
  const double b1d = options_.beta1, b2d = options_.beta2;
  const float b1 = static_cast<float>(b1d), b2 = static_cast<float>(b2d);
  const float one_minus_b1 = static_cast<float>(1.0 - b1d),
              one_minus_b2 = static_cast<float>(1.0 - b2d);
  const float wd = static_cast<float>(options_.weight_decay),
              eps = static_cast<float>(options_.eps);
  for (Slot& s : slots_) {
    const Tensor g = s.param.grad();
    if (!g.defined()) continue;
    DD_CHECK(s.param.is_contiguous(), "Adam: parameter '", s.name, "' is not contiguous");
    s.step++;
    const double bias1 = 1.0 - std::pow(b1d, static_cast<double>(s.step));
    const double bias2 = 1.0 - std::pow(b2d, static_cast<double>(s.step));
    const float step_size = static_cast<float>(options_.lr / bias1);
    const float bias2_sqrt = static_cast<float>(std::sqrt(bias2));
    float* p = s.param.data();
    float* m = s.exp_avg.data();
    float* v = s.exp_avg_sq.data();
    const float* gp = g.data();
    const int64_t n = s.param.numel();
#pragma omp parallel for simd schedule(static) if (n > 65536)
    for (int64_t i = 0; i < n; ++i) {
      const float gi = gp[i] + wd * p[i];
      m[i] = b1 * m[i] + one_minus_b1 * gi;
      v[i] = b2 * v[i] + one_minus_b2 * gi * gi;
      p[i] -= step_size * m[i] / (std::sqrt(v[i]) / bias2_sqrt + eps);
    }
  }
}

void Adam::zero_grad() {
  for (Slot& s : slots_) s.param.zero_grad();
}

StateDict Adam::state_dict() const {
  StateDict out;
  for (const Slot& s : slots_) {
    out[s.name + ".exp_avg"] = s.exp_avg;
    out[s.name + ".exp_avg_sq"] = s.exp_avg_sq;
    out[s.name + ".step"] = Tensor::scalar(static_cast<float>(s.step));
  }
  return out;
}

void Adam::load_state_dict(const StateDict& state, const std::string& source) {
  for (const Slot& s : slots_) {
    for (const char* key : {".exp_avg", ".exp_avg_sq", ".step"}) {
      auto it = state.find(s.name + key);
      DD_CHECK(it != state.end(), source, ": missing optimizer state '", s.name + key, "'");
      const Shape want = std::string(key) == ".step" ? Shape{} : s.param.shape();
      DD_CHECK(it->second.shape() == want, source, ": optimizer state '", s.name + key,
               "' has shape ", it->second.shape_str(), " but the parameter needs ",
               shape_str(want));
    }
  }
  DD_CHECK(state.size() == 3 * slots_.size(), source, ": optimizer state has ", state.size(),
           " tensors, expected ", 3 * slots_.size());
  NoGradGuard no_grad;
  for (Slot& s : slots_) {
    s.exp_avg.copy_(state.at(s.name + ".exp_avg"));
    s.exp_avg_sq.copy_(state.at(s.name + ".exp_avg_sq"));
    s.step = static_cast<int64_t>(state.at(s.name + ".step").item());
  }
}

StepLR::StepLR(Adam& optimizer, int64_t step_size, double gamma)
    : optimizer_(optimizer), base_lr_(optimizer.lr()), step_size_(step_size), gamma_(gamma) {
  DD_CHECK(step_size > 0, "StepLR: step_size must be > 0, got ", step_size);
}

void StepLR::step() {
  set_epoch(epoch_ + 1);
}

void StepLR::set_epoch(int64_t epoch) {
  epoch_ = epoch;
  optimizer_.set_lr(base_lr_ * std::pow(gamma_, static_cast<double>(epoch_ / step_size_)));
}

double cosine_annealing_lr(double base_lr, double min_lr, int64_t step, int64_t total_steps) {
  DD_CHECK(total_steps > 0, "cosine_annealing_lr: total_steps must be > 0, got ", total_steps);
  DD_CHECK(step >= 0 && step <= total_steps, "cosine_annealing_lr: step ", step,
           " is outside the run's 0..", total_steps);
  const double progress = static_cast<double>(step) / static_cast<double>(total_steps);
  return min_lr + (base_lr - min_lr) * 0.5 * (1.0 + std::cos(M_PI * progress));
}

}  // namespace dd::nn
