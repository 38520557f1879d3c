// Training checkpoints: everything a resumed run needs to continue as if it had never stopped.
//
// One safetensors file: the model's parameters and buffers ("model.<name>", the adaptive depth
// bins included), Adam's moments ("adam.<name>.exp_avg", ...), the weight average when the run
// keeps one ("ema.<name>" and "ema.num_updates", nn/weight_average.h), and in the metadata the
// config (JSON), the step, the epoch, the next batch of that epoch, the scheduler's epoch, whether
// the prior is frozen, and the random generator's state. Written atomically (temporary file, fsync,
// rename), so a crash mid-write leaves the previous checkpoint intact.
#pragma once

#include <cstdint>
#include <string>

#include "core/tensor.h"
#include "dynamicdepth/config.h"
#include "nn/module.h"
#include "nn/optim.h"
#include "nn/weight_average.h"

namespace dd::dynamicdepth {

struct TrainPosition {
  int64_t step = 0;   // optimiser steps done
  int64_t epoch = 0;  // the epoch the next step belongs to
  int64_t batch = 0;  // the index of the next batch within that epoch
  bool frozen = false;
};

// `average` may be null (a run without ema_decay).
void save_checkpoint(const std::string& path, const nn::Module& model, const nn::Adam& adam,
                     const Config& config, const TrainPosition& position, const Generator& gen,
                     const nn::WeightAverage* average = nullptr);

struct LoadedCheckpoint {
  Config config;
  TrainPosition position;
};
// Loads into an already-built model and optimiser (all-or-nothing for each; errors name the file)
// and restores the generator, and the weight average when `average` is given (the checkpoint
// must then hold one). Returns the stored config and position.
LoadedCheckpoint load_checkpoint(const std::string& path, nn::Module& model, nn::Adam& adam,
                                 Generator& gen, nn::WeightAverage* average = nullptr);
// Only the stored config (to build the model before loading).
Config checkpoint_config(const std::string& path);
// The folder a checkpoint is in ("." for a bare file name): where a resume goes on by default.
std::string checkpoint_folder(const std::string& path);
// Which of a checkpoint's weights load_model_weights reads.
enum class WeightChoice {
  Final,  // the weight average when the checkpoint holds one, else the trained weights
  Live,   // the trained weights themselves, even where an average was kept
};
// Only the model's weights (for eval, infer and init_from), from a checkpoint or a plain weights
// file. Returns true when it loaded the checkpoint's weight average.
bool load_model_weights(const std::string& path, nn::Module& model,
                        WeightChoice choice = WeightChoice::Final);

}  // namespace dd::dynamicdepth
