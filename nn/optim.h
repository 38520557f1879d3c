// Adam and StepLR with PyTorch's semantics, and their state for checkpoints.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "nn/module.h"

namespace dd::nn {

struct AdamOptions {
  // Hyper-parameters in double, as PyTorch holds them: (1 - 0.999) computed from a float 0.999
  // would be off by 1.3e-5 relative in the second moment.
  double lr = 1e-4;
  double beta1 = 0.9, beta2 = 0.999;
  double eps = 1e-8;
  double weight_decay = 0.0;  // L2 added to the gradient, as torch.optim.Adam (not AdamW)
};

// torch.optim.Adam: m = b1 m + (1 - b1) g; v = b2 v + (1 - b2) g^2;
// p -= (lr / (1 - b1^t)) * m / (sqrt(v) / sqrt(1 - b2^t) + eps).
// Parameters without a gradient are skipped (and keep their step count), as in PyTorch.
class Adam {
 public:
  Adam(NamedTensors params, AdamOptions options);
  void step();
  void zero_grad();
  double lr() const { return options_.lr; }
  void set_lr(double lr) { options_.lr = lr; }

  // "<param>.exp_avg", "<param>.exp_avg_sq", "<param>.step" for every parameter.
  StateDict state_dict() const;
  // All-or-nothing, like Module::load_state_dict.
  void load_state_dict(const StateDict& state, const std::string& source = "optimizer state");

 private:
  struct Slot {
    std::string name;
    Tensor param, exp_avg, exp_avg_sq;
    int64_t step = 0;
  };
  std::vector<Slot> slots_;
  AdamOptions options_;
};

// torch.optim.lr_scheduler.StepLR: lr = base_lr * gamma^(epoch / step_size) (integer division).
class StepLR {
 public:
  StepLR(Adam& optimizer, int64_t step_size, double gamma);
  void step();  // call once per epoch, after the optimiser steps of that epoch
  int64_t epoch() const { return epoch_; }
  void set_epoch(int64_t epoch);  // for resuming

 private:
  Adam& optimizer_;
  double base_lr_;
  int64_t step_size_;
  double gamma_;
  int64_t epoch_ = 0;
};

// torch.optim.lr_scheduler.CosineAnnealingLR's closed form: the rate of step k (from 0) of a run
// of total_steps falls along half a cosine from base_lr at k = 0 to min_lr at k = total_steps,
//   lr = min_lr + (base_lr - min_lr) * (1 + cos(pi * k / total_steps)) / 2.
// A function of the step alone, so a resumed run follows it exactly.
double cosine_annealing_lr(double base_lr, double min_lr, int64_t step, int64_t total_steps);

}  // namespace dd::nn
