// An exponential moving average of a module's weights (Polyak averaging), kept beside training.
//
// After every optimiser step each averaged tensor moves as  a <- d a + (1 - d) w  with
//   d = min(decay, (1 + n) / (10 + n)),  n = the updates made before this one,
// TensorFlow's ExponentialMovingAverage with num_updates: the first updates follow the weights
// closely (d = 0.1, 0.18, ...), so the average does not remember the random initialisation for
// the 1 / (1 - decay) steps that a fixed decay would. Parameters and buffers are averaged alike
// (BatchNorm's running statistics, the adaptive depth bins); counters (`num_batches_tracked`)
// are copied. Nothing here has a gradient: the average is only read (validation, evaluation).
#pragma once

#include <cstdint>
#include <string>

#include "nn/module.h"

namespace dd::nn {

class WeightAverage {
 public:
  // Starts as a copy of `model`'s current state. decay in [0, 1).
  WeightAverage(const Module& model, double decay);

  // One update from the model's current state (the same names and shapes it was built from).
  void update(const Module& model);
  // The factor d of the (n+1)-th update.
  double decay_at(int64_t n) const;
  int64_t updates() const { return updates_; }

  // The averaged tensors by the model's names (the tensors themselves, not copies).
  const StateDict& averaged() const { return average_; }

  // The averages under the model's names plus "num_updates" (a scalar), for checkpoints.
  StateDict state_dict() const;
  // All-or-nothing, like Module::load_state_dict; `source` names the file for messages.
  void load_state_dict(const StateDict& state, const std::string& source = "weight average");

 private:
  StateDict average_;
  double decay_;
  int64_t updates_ = 0;
};

// Puts the average into a model for as long as it lives and its own weights back afterwards
// (validation during training reads the average, the next step trains the live weights).
class AveragedWeightsScope {
 public:
  AveragedWeightsScope(Module& model, const WeightAverage& average);
  ~AveragedWeightsScope();
  AveragedWeightsScope(const AveragedWeightsScope&) = delete;
  AveragedWeightsScope& operator=(const AveragedWeightsScope&) = delete;

 private:
  Module& model_;
  StateDict live_;  // copies of the model's own values
};

}  // namespace dd::nn
