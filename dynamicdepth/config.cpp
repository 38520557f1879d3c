#include "dynamicdepth/config.h"

#include <algorithm>
#include <functional>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>

#include "core/error.h"
#include "core/file_io.h"

namespace dd::dynamicdepth {
namespace {

using nlohmann::json;

// One entry per key: how to read it from JSON and write it back. The table is the schema: a key
// not in it is unknown.
struct Field {
  std::function<void(Config&, const json&, const std::string& where)> read;
  std::function<json(const Config&)> write;
};

template <typename T>
Field field(T Config::*member) {
  Field f;
  f.read = [member](Config& c, const json& v, const std::string& where) {
    if constexpr (std::is_same_v<T, bool>) {
      DD_CHECK(v.is_boolean(), where, " must be true or false, got ", v.dump());
    } else if constexpr (std::is_same_v<T, std::string>) {
      DD_CHECK(v.is_string(), where, " must be a string, got ", v.dump());
    } else if constexpr (std::is_integral_v<T>) {
      DD_CHECK(v.is_number_integer(), where, " must be an integer, got ", v.dump());
      // nlohmann keeps a non-negative integer as unsigned and a negative one as signed; read each
      // as what it is, so that neither wraps around.
      if constexpr (std::is_unsigned_v<T>) {
        DD_CHECK(v.is_number_unsigned(), where, " must be >= 0, got ", v.dump());
      } else {
        DD_CHECK(
            !v.is_number_unsigned() || v.get<uint64_t>() <= uint64_t(std::numeric_limits<T>::max()),
            where, " is too large, got ", v.dump());
      }
    } else {
      DD_CHECK(v.is_number(), where, " must be a number, got ", v.dump());
    }
    c.*member = v.get<T>();
  };
  f.write = [member](const Config& c) { return json(c.*member); };
  return f;
}

const std::map<std::string, Field>& schema() {
  static const std::map<std::string, Field> fields = {
      {"dataset", field(&Config::dataset)},
      {"data_path", field(&Config::data_path)},
      {"split", field(&Config::split)},
      {"val_split", field(&Config::val_split)},
      {"split_file", field(&Config::split_file)},
      {"mask_dir", field(&Config::mask_dir)},
      {"gt_depth", field(&Config::gt_depth)},
      {"width", field(&Config::width)},
      {"height", field(&Config::height)},
      {"batch_size", field(&Config::batch_size)},
      {"num_workers", field(&Config::num_workers)},
      {"encoder_width", field(&Config::encoder_width)},
      {"decoder_width", field(&Config::decoder_width)},
      {"pose_width", field(&Config::pose_width)},
      {"num_depth_bins", field(&Config::num_depth_bins)},
      {"depth_binning", field(&Config::depth_binning)},
      {"min_depth", field(&Config::min_depth)},
      {"max_depth", field(&Config::max_depth)},
      {"min_depth_bin", field(&Config::min_depth_bin)},
      {"max_depth_bin", field(&Config::max_depth_bin)},
      {"initial_depth", field(&Config::initial_depth)},
      {"initial_forward_motion", field(&Config::initial_forward_motion)},
      {"zero_init_residual", field(&Config::zero_init_residual)},
      {"photometric_scales", field(&Config::photometric_scales)},
      {"bins_momentum", field(&Config::bins_momentum)},
      {"bins_min_factor", field(&Config::bins_min_factor)},
      {"bins_max_factor", field(&Config::bins_max_factor)},
      {"pretrained", field(&Config::pretrained)},
      {"init_from", field(&Config::init_from)},
      {"domd", field(&Config::domd)},
      {"cycle_consistency", field(&Config::cycle_consistency)},
      {"manydepth_consistency", field(&Config::manydepth_consistency)},
      {"consistency_on_dynamic", field(&Config::consistency_on_dynamic)},
      {"multi_reprojection", field(&Config::multi_reprojection)},
      {"matching_mask", field(&Config::matching_mask)},
      {"occlusion_aware_cv", field(&Config::occlusion_aware_cv)},
      {"occluded_voxels", field(&Config::occluded_voxels)},
      {"occlusion_radius", field(&Config::occlusion_radius)},
      {"loss_switching", field(&Config::loss_switching)},
      {"loss_masking", field(&Config::loss_masking)},
      {"off_image_masking", field(&Config::off_image_masking)},
      {"joint_training", field(&Config::joint_training)},
      {"lr", field(&Config::lr)},
      {"epochs", field(&Config::epochs)},
      {"max_steps", field(&Config::max_steps)},
      {"lr_schedule", field(&Config::lr_schedule)},
      {"lr_step_epochs", field(&Config::lr_step_epochs)},
      {"lr_step_steps", field(&Config::lr_step_steps)},
      {"lr_gamma", field(&Config::lr_gamma)},
      {"lr_warmup_steps", field(&Config::lr_warmup_steps)},
      {"ema_decay", field(&Config::ema_decay)},
      {"freeze_after_steps", field(&Config::freeze_after_steps)},
      {"ssim_weight", field(&Config::ssim_weight)},
      {"smoothness_weight", field(&Config::smoothness_weight)},
      {"seed", field(&Config::seed)},
      {"threads", field(&Config::threads)},
      {"conv_precision", field(&Config::conv_precision)},
      {"color_jitter", field(&Config::color_jitter)},
      {"flip", field(&Config::flip)},
      {"cv_augmentation", field(&Config::cv_augmentation)},
      {"out_dir", field(&Config::out_dir)},
      {"log_every", field(&Config::log_every)},
      {"val_every", field(&Config::val_every)},
      {"val_samples", field(&Config::val_samples)},
      {"checkpoint_every", field(&Config::checkpoint_every)},
  };
  return fields;
}

void set_key(Config& c, const std::string& key, const json& value, const std::string& source) {
  auto it = schema().find(key);
  DD_CHECK(it != schema().end(), source, ": unknown config key '", key, "'");
  it->second.read(c, value, source + ": '" + key + "'");
}

}  // namespace

Config config_from_json(const std::string& text, const std::string& source) {
  json j;
  try {
    j = json::parse(text);
  } catch (const json::exception& e) {
    throw_error(source, ": bad JSON: ", e.what());
  }
  DD_CHECK(j.is_object(), source, ": a config must be a JSON object");
  Config c;
  for (auto it = j.begin(); it != j.end(); ++it) set_key(c, it.key(), it.value(), source);
  try {
    validate(c);
  } catch (const Error& e) {  // a value out of its range: say in which file
    throw_error(source, ": ", e.what());
  }
  return c;
}

Config load_config(const std::string& path) {
  return config_from_json(read_file(path), path);
}

void apply_overrides(Config& config, const std::vector<std::string>& overrides) {
  Config c = config;  // all or nothing: a refused override leaves `config` as it was
  for (const std::string& o : overrides) {
    const size_t eq = o.find('=');
    DD_CHECK(eq != std::string::npos && eq > 0, "--set ", o, ": expected key=value");
    const std::string key = o.substr(0, eq), text = o.substr(eq + 1);
    auto it = schema().find(key);
    DD_CHECK(it != schema().end(), "--set: unknown config key '", key, "'");
    // The value is JSON when it parses as JSON (numbers, true/false), else a plain string.
    json value;
    try {
      value = json::parse(text);
    } catch (const json::exception&) {
      value = text;
    }
    if (it->second.write(c).is_string()) value = text;  // strings are taken verbatim
    set_key(c, key, value, "--set");
  }
  validate(c);
  config = c;
}

std::string config_to_json(const Config& c) {
  json j = json::object();
  for (const auto& [key, f] : schema()) j[key] = f.write(c);
  return j.dump(2);
}

Config resume_config(const Config& stored, const Config& requested, const std::string& checkpoint) {
  // Keys that change neither the steps already taken nor how later ones are computed: the length
  // of the schedule and the cadence of logs, validation and checkpoints (and the loader threads:
  // each sample's augmentation is seeded by its epoch and index, not by the thread that loads it).
  static const std::vector<std::string> kMayChange = {
      "max_steps",   "epochs",           "log_every",   "val_every",
      "val_samples", "checkpoint_every", "num_workers", "out_dir"};
  const json s = json::parse(config_to_json(stored)), r = json::parse(config_to_json(requested));
  for (const auto& [key, value] : s.items()) {
    if (r.at(key) == value) continue;
    DD_CHECK(std::find(kMayChange.begin(), kMayChange.end(), key) != kMayChange.end(), checkpoint,
             ": a resumed run keeps the config it was trained with, but '", key, "' would change",
             " from ", value.dump(), " to ", r.at(key).dump(),
             " (a resume may change only max_steps, epochs, log_every, val_every, val_samples, "
             "checkpoint_every, num_workers and out_dir)");
  }
  // The cosine's rate depends on the run's length, so a longer or shorter run would put the steps
  // left on another curve than the one the steps taken followed.
  const bool length_changes = stored.max_steps != requested.max_steps ||
                              (stored.max_steps == 0 && stored.epochs != requested.epochs);
  DD_CHECK(stored.lr_schedule != "cosine" || !length_changes, checkpoint,
           ": the run's cosine learning-rate schedule spans its ", stored.max_steps, " max_steps (",
           stored.epochs, " epochs when 0); a resume with ", requested.max_steps, " (",
           requested.epochs, ") would change the rate of the steps left");
  // Without joint training and without freeze_after_steps, the depth prior hands over to the
  // multi-frame net at half the run: another length would move that switch past steps taken.
  DD_CHECK(stored.joint_training || stored.freeze_after_steps > 0 || !length_changes, checkpoint,
           ": without joint training the run switches from the depth prior to the multi-frame net "
           "at half its ",
           stored.max_steps, " max_steps (", stored.epochs, " epochs when 0); a resume with ",
           requested.max_steps, " (", requested.epochs,
           ") would move the switch (freeze_after_steps, set when a run starts, fixes it)");
  validate(requested);
  return requested;
}

void validate(const Config& c) {
  DD_CHECK(c.dataset == "synth" || c.dataset == "kitti" || c.dataset == "cityscapes",
           "config: 'dataset' must be synth, kitti or cityscapes, got '", c.dataset, "'");
  DD_CHECK(c.width >= 64 && c.width % 32 == 0 && c.height >= 64 && c.height % 32 == 0,
           "config: 'width' and 'height' must be multiples of 32 and at least 64, got ", c.width,
           "x", c.height);
  DD_CHECK(c.batch_size >= 1, "config: 'batch_size' must be >= 1, got ", c.batch_size);
  DD_CHECK(c.num_workers >= 0, "config: 'num_workers' must be >= 0, got ", c.num_workers);
  DD_CHECK(c.encoder_width >= 4 && c.encoder_width <= 256,
           "config: 'encoder_width' must be in [4, 256], got ", c.encoder_width);
  DD_CHECK(c.pose_width >= 4 && c.pose_width <= 256,
           "config: 'pose_width' must be in [4, 256], got ", c.pose_width);
  DD_CHECK(c.decoder_width >= 1 && c.decoder_width <= 64,
           "config: 'decoder_width' must be in [1, 64], got ", c.decoder_width);
  DD_CHECK(c.num_depth_bins >= 2, "config: 'num_depth_bins' must be >= 2, got ", c.num_depth_bins);
  DD_CHECK(c.min_depth > 0 && c.max_depth > c.min_depth,
           "config: need 0 < 'min_depth' < 'max_depth', got ", c.min_depth, " and ", c.max_depth);
  DD_CHECK(
      c.initial_depth == 0 || (c.initial_depth > c.min_depth && c.initial_depth < c.max_depth),
      "config: 'initial_depth' must be 0 (Monodepth2's initialisation) or inside ('min_depth', "
      "'max_depth'), got ",
      c.initial_depth);
  DD_CHECK(c.initial_forward_motion >= 0,
           "config: 'initial_forward_motion' must be 0 (off) or positive, got ",
           c.initial_forward_motion);
  DD_CHECK(c.depth_binning == "linear" || c.depth_binning == "inverse",
           "config: 'depth_binning' must be linear or inverse, got '", c.depth_binning, "'");
  DD_CHECK(c.min_depth_bin > 0 && c.max_depth_bin > c.min_depth_bin,
           "config: need 0 < 'min_depth_bin' < 'max_depth_bin', got ", c.min_depth_bin, " and ",
           c.max_depth_bin);
  DD_CHECK(c.photometric_scales == "full_resolution" || c.photometric_scales == "per_scale",
           "config: 'photometric_scales' must be full_resolution or per_scale, got '",
           c.photometric_scales, "'");
  DD_CHECK(c.bins_momentum >= 0 && c.bins_momentum < 1,
           "config: 'bins_momentum' must be in [0, 1), got ", c.bins_momentum);
  DD_CHECK(c.bins_min_factor > 0 && c.bins_min_factor <= 1,
           "config: 'bins_min_factor' must be in (0, 1], got ", c.bins_min_factor);
  DD_CHECK(c.bins_max_factor >= 1, "config: 'bins_max_factor' must be at least 1, got ",
           c.bins_max_factor);
  DD_CHECK(c.multi_reprojection == "all" || c.multi_reprojection == "reliable" ||
               c.multi_reprojection == "consistent",
           "config: 'multi_reprojection' must be all, reliable or consistent, got '",
           c.multi_reprojection, "'");
  DD_CHECK(c.multi_reprojection == "all" || c.manydepth_consistency,
           "config: 'multi_reprojection' ", c.multi_reprojection,
           " needs 'manydepth_consistency' (its term supervises the pixels left out)");
  // The reliable pixels are those of the full-resolution cost-volume check; per_scale's coarse
  // photometric losses have no pixels to match them with.
  DD_CHECK(c.multi_reprojection == "all" || c.photometric_scales == "full_resolution",
           "config: 'multi_reprojection' ", c.multi_reprojection,
           " needs 'photometric_scales' full_resolution (its reliable pixels are full-resolution "
           "ones), got per_scale");
  DD_CHECK(c.matching_mask == "method" || c.matching_mask == "manydepth",
           "config: 'matching_mask' must be method or manydepth, got '", c.matching_mask, "'");
  DD_CHECK(c.occluded_voxels == "nearest_visible" || c.occluded_voxels == "feature_max",
           "config: 'occluded_voxels' must be nearest_visible or feature_max, got '",
           c.occluded_voxels, "'");
  DD_CHECK(c.occlusion_radius >= 1, "config: 'occlusion_radius' must be >= 1, got ",
           c.occlusion_radius);
  DD_CHECK(c.lr > 0, "config: 'lr' must be > 0, got ", c.lr);
  DD_CHECK(c.epochs >= 1, "config: 'epochs' must be >= 1, got ", c.epochs);
  DD_CHECK(c.max_steps >= 0, "config: 'max_steps' must be >= 0, got ", c.max_steps);
  DD_CHECK(c.lr_step_epochs >= 1, "config: 'lr_step_epochs' must be >= 1, got ", c.lr_step_epochs);
  DD_CHECK(c.lr_step_steps >= 0, "config: 'lr_step_steps' must be >= 0, got ", c.lr_step_steps);
  DD_CHECK(c.lr_schedule == "step" || c.lr_schedule == "cosine",
           "config: 'lr_schedule' must be step or cosine, got '", c.lr_schedule, "'");
  // A step count the cosine would ignore is more likely a config written for the other schedule.
  DD_CHECK(c.lr_schedule != "cosine" || c.lr_step_steps == 0, "config: 'lr_step_steps' is ",
           c.lr_step_steps,
           ", but the cosine schedule spans the whole run and takes no step: set it to 0");
  DD_CHECK(c.ema_decay >= 0 && c.ema_decay < 1, "config: 'ema_decay' must be in [0, 1), got ",
           c.ema_decay);
  DD_CHECK(c.lr_warmup_steps >= 0, "config: 'lr_warmup_steps' must be >= 0, got ",
           c.lr_warmup_steps);
  DD_CHECK(c.lr_gamma > 0 && c.lr_gamma <= 1, "config: 'lr_gamma' must be in (0, 1], got ",
           c.lr_gamma);
  DD_CHECK(c.freeze_after_steps >= 0, "config: 'freeze_after_steps' must be >= 0, got ",
           c.freeze_after_steps);
  DD_CHECK(c.ssim_weight >= 0 && c.ssim_weight <= 1,
           "config: 'ssim_weight' must be in [0, 1], got ", c.ssim_weight);
  DD_CHECK(c.smoothness_weight >= 0, "config: 'smoothness_weight' must be >= 0, got ",
           c.smoothness_weight);
  DD_CHECK(c.threads >= 1, "config: 'threads' must be >= 1, got ", c.threads);
  DD_CHECK(c.conv_precision == "fp32" || c.conv_precision == "bf16",
           "config: 'conv_precision' must be fp32 or bf16, got '", c.conv_precision, "'");
  DD_CHECK(c.val_samples >= 1, "config: 'val_samples' must be >= 1, got ", c.val_samples);
  DD_CHECK(c.log_every >= 1 && c.val_every >= 1 && c.checkpoint_every >= 1,
           "config: 'log_every', 'val_every' and 'checkpoint_every' must be >= 1");
  DD_CHECK(!c.out_dir.empty(), "config: 'out_dir' must name a folder, got an empty string");
}

}  // namespace dd::dynamicdepth
