#include "dynamicdepth/checkpoint.h"

#include <filesystem>
#include <random>
#include <sstream>

#include "nn/safetensors.h"

namespace dd::dynamicdepth {
namespace {

const char* kModel = "model.";
const char* kAdam = "adam.";
const char* kAverage = "ema.";

nn::StateDict with_prefix(const nn::StateDict& d, const std::string& prefix) {
  nn::StateDict out;
  for (const auto& [name, t] : d) out[prefix + name] = t;
  return out;
}

nn::StateDict strip_prefix(const nn::StateDict& d, const std::string& prefix) {
  nn::StateDict out;
  for (const auto& [name, t] : d) {
    if (name.rfind(prefix, 0) == 0) out[name.substr(prefix.size())] = t;
  }
  return out;
}

int64_t meta_int(const nn::Metadata& meta, const std::string& key, const std::string& path) {
  auto it = meta.find(key);
  DD_CHECK(it != meta.end(), path, ": checkpoint metadata lacks '", key, "'");
  try {
    return std::stoll(it->second);
  } catch (const std::exception&) {
    throw_error(path, ": checkpoint metadata '", key, "' is not an integer: ", it->second);
  }
}

}  // namespace

void save_checkpoint(const std::string& path, const nn::Module& model, const nn::Adam& adam,
                     const Config& config, const TrainPosition& pos, const Generator& gen,
                     const nn::WeightAverage* average) {
  nn::StateDict all = with_prefix(model.state_dict(), kModel);
  for (auto& [name, t] : with_prefix(adam.state_dict(), kAdam)) all[name] = t;
  if (average) {
    for (auto& [name, t] : with_prefix(average->state_dict(), kAverage)) all[name] = t;
  }
  std::ostringstream rng;
  rng << const_cast<Generator&>(gen).engine();
  const nn::Metadata meta = {{"format", "ddepth-checkpoint-1"},
                             {"config", config_to_json(config)},
                             {"step", std::to_string(pos.step)},
                             {"epoch", std::to_string(pos.epoch)},
                             {"batch", std::to_string(pos.batch)},
                             {"frozen", pos.frozen ? "1" : "0"},
                             {"rng", rng.str()}};
  nn::save_safetensors(path, all, meta);
}

LoadedCheckpoint load_checkpoint(const std::string& path, nn::Module& model, nn::Adam& adam,
                                 Generator& gen, nn::WeightAverage* average) {
  nn::Metadata meta;
  const nn::StateDict all = nn::load_safetensors(path, &meta);
  DD_CHECK(meta.count("format") && meta.at("format") == "ddepth-checkpoint-1", path,
           ": not a ddepth training checkpoint (no format ddepth-checkpoint-1 in its metadata)");
  LoadedCheckpoint out;
  DD_CHECK(meta.count("config"), path, ": checkpoint metadata lacks 'config'");
  out.config = config_from_json(meta.at("config"), path + " (stored config)");
  out.position.step = meta_int(meta, "step", path);
  out.position.epoch = meta_int(meta, "epoch", path);
  out.position.batch = meta_int(meta, "batch", path);
  out.position.frozen = meta_int(meta, "frozen", path) != 0;
  DD_CHECK(meta.count("rng"), path, ": checkpoint metadata lacks 'rng'");
  std::mt19937_64 engine;
  std::istringstream rng(meta.at("rng"));
  rng >> engine;
  DD_CHECK(!rng.fail(), path, ": checkpoint metadata 'rng' is not a generator state");
  nn::StateDict stored_average;
  if (average) {
    stored_average = strip_prefix(all, kAverage);
    DD_CHECK(!stored_average.empty(), path,
             ": the run keeps a weight average (ema_decay) but the checkpoint holds none");
  }
  // The metadata, the generator state and the weight average's presence are checked before
  // anything changes; each load below is all-or-nothing on its own (a mismatch in a later part
  // leaves the earlier ones loaded, and the caller stops with the error).
  model.load_state_dict(strip_prefix(all, kModel), path);
  adam.load_state_dict(strip_prefix(all, kAdam), path);
  if (average) average->load_state_dict(stored_average, path);
  gen.engine() = engine;
  return out;
}

std::string checkpoint_folder(const std::string& path) {
  const std::string parent = std::filesystem::path(path).parent_path().string();
  return parent.empty() ? "." : parent;
}

Config checkpoint_config(const std::string& path) {
  nn::Metadata meta;
  nn::load_safetensors(path, &meta);
  DD_CHECK(meta.count("config"), path, ": no stored config (not a ddepth checkpoint?)");
  return config_from_json(meta.at("config"), path + " (stored config)");
}

bool load_model_weights(const std::string& path, nn::Module& model, WeightChoice choice) {
  const nn::StateDict all = nn::load_safetensors(path);
  nn::StateDict average = strip_prefix(all, kAverage);
  if (choice == WeightChoice::Final && !average.empty()) {
    average.erase("num_updates");
    model.load_state_dict(average, path + " (weight average)");
    return true;
  }
  const nn::StateDict model_part = strip_prefix(all, kModel);
  model.load_state_dict(model_part.empty() ? all : model_part, path);
  return false;
}

}  // namespace dd::dynamicdepth
