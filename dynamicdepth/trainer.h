// `ddepth train`: the training loop of METHOD.md section 7.
//
// Adam + StepLR over the three networks, the freeze schedule and the two-phase schedule without
// joint training, the adaptive bins after every step, a progress bar with the loss terms, a JSONL
// log of every term (out_dir/log.jsonl), periodic validation on the held-out split, curves drawn to
// PNG, and checkpoints (out_dir/checkpoint.safetensors) every N steps, at the end and on Ctrl-C.
// A NaN or Inf in any loss term or gradient stops the step before the optimiser touches the
// weights, with a message naming the term; it never reaches a checkpoint.
// Resuming (`resume` = a checkpoint path) continues so that the run ends with the same weights as
// one that never stopped: the data order and augmentation are functions of (seed, epoch, sample),
// and the generator, optimiser, bins, weight average and position are restored.
// With ema_decay > 0 an exponential average of the weights follows every step; validation reads
// it, and so do eval, infer and init_from (load_model_weights).
#pragma once

#include <functional>
#include <memory>
#include <string>

#include "core/kernels/conv.h"
#include "dynamicdepth/checkpoint.h"
#include "dynamicdepth/config.h"
#include "dynamicdepth/data/dataset.h"
#include "dynamicdepth/model.h"

namespace dd::dynamicdepth {

// Opens the data set a config names (synthetic / KITTI / Cityscapes) for `split`, with training
// augmentation when `training`.
std::shared_ptr<data::Dataset> open_dataset(const Config& config, const std::string& split,
                                            bool training);

// The frame list `split` reads on KITTI and Cityscapes: split_file with every "{split}" replaced
// by the split's name (splits/eigen_zhou/{split}_files.txt), or split_file as it is, which then
// lists the frames of every split. Empty: no list (every frame under the root).
std::string split_list(const Config& config, const std::string& split);

// True when `split` of a KITTI config reads the same frames whatever its name: KITTI has no split
// folders, so without "{split}" in split_file the name selects nothing.
bool kitti_split_ignored(const Config& config);

struct TrainOptions {
  std::string resume;            // checkpoint to continue from ("" = start afresh)
  int64_t stop_after_steps = 0;  // stop (with a checkpoint) after this many steps in this call
  bool quiet = false;            // no progress bar
  // Called after validation with the step and the validation abs_rel of D_t (for the demo).
  std::function<void(int64_t, double)> on_validation;
  // Time every op of the training steps (core/profile.h) and write out_dir/profile.md; the first
  // step of the run is left out (it allocates what the later steps reuse).
  bool profile = false;
};

struct TrainSummary {
  int64_t steps = 0;
  double seconds = 0;
  double samples_per_second = 0;
  std::string checkpoint;
  bool interrupted = false;
  std::string profile;  // out_dir/profile.md when TrainOptions::profile, else ""
};

class Trainer {
 public:
  Trainer(const Config& config, const TrainOptions& options);
  TrainSummary run();
  DynamicDepthModel& model() { return *model_; }

 private:
  Phase phase_for(int64_t step) const;
  // The step schedule counting epochs (lr_step_steps 0): its StepLR moves at each epoch's end.
  bool steps_by_epoch() const {
    return config_.lr_schedule == "step" && config_.lr_step_steps == 0;
  }
  void apply_phase(Phase phase);
  double validate(int64_t step);
  void write_curves() const;

  Config config_;
  TrainOptions options_;
  Generator gen_;
  std::shared_ptr<DynamicDepthModel> model_;
  std::unique_ptr<nn::Adam> adam_;
  std::unique_ptr<nn::StepLR> scheduler_;
  std::unique_ptr<nn::WeightAverage> average_;  // when ema_decay > 0
  std::shared_ptr<data::Dataset> train_set_, val_set_;
  TrainPosition position_;
  int64_t total_steps_ = 0;
  ConvPrecision conv_precision_ = ConvPrecision::fp32;  // of the training steps' convolutions
};

// Stops the step and names the term when a value is NaN or Inf.
void check_finite(const std::string& what, float value, int64_t step);

}  // namespace dd::dynamicdepth
