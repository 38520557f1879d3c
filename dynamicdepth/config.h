// The training configuration: every option of METHOD.md section 7 and every Table 3 switch.
//
// A config is JSON. Defaults live in configs/default.json (and in Config's initialisers, which a
// test keeps equal to that file); a user file overrides any subset; `--set key=value` on the
// command line overrides single keys. Unknown keys and values of the wrong type or out of range are
// refused with the key named, before any work starts.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace dd::dynamicdepth {

struct Config {
  // ---- data ----
  std::string dataset = "synth";  // synth | kitti | cityscapes
  std::string data_path = "data/synth";
  std::string split = "train";
  std::string val_split = "val";
  // KITTI: an Eigen-style split list; Cityscapes: a frame list. "{split}" in it is replaced by
  // the split's name (splits/eigen_zhou/{split}_files.txt: a list per split).
  std::string split_file = "";
  std::string mask_dir = "";  // KITTI / Cityscapes: dynamic-object masks (PNG per frame)
  // KITTI ground truth: "" projects the velodyne scans; else a 16-bit PNG path template with
  // {root} {date} {drive} {cam} {frame}, as data::KittiOptions::png_depth_template.
  std::string gt_depth = "";
  int64_t width = 416, height = 128;  // training resolution, multiples of 32
  int64_t batch_size = 4;
  int64_t num_workers = 2;  // loader threads

  // ---- model ----
  // Channel widths (METHOD.md section 3 is 64 and 16: ResNet18 and Monodepth2's decoder). A
  // narrower net trains faster on a CPU; a checkpoint keeps the widths it was trained with.
  int64_t encoder_width = 64;  // ResNet18 stem; the stages have w, w, 2w, 4w, 8w channels
  int64_t decoder_width = 16;  // depth decoder at full resolution; w, 2w, .., 16w by level
  // The pose net's ResNet18, apart from the depth nets': it costs more than both depth encoders
  // and matters more to how training starts (docs/METHOD_NOTES.md, session 6).
  int64_t pose_width = 64;
  int64_t num_depth_bins = 96;
  double min_depth = 0.1, max_depth = 100.0;  // disparity-to-depth range
  // The cost-volume bounds a run from random weights starts with (then adapted; a run with
  // init_from or --resume starts from the bounds saved with the weights).
  double min_depth_bin = 0.1, max_depth_bin = 20.0;
  // Spacing of the hypotheses: "linear" in depth (METHOD.md) or "inverse" (even in disparity,
  // ManyDepth's depth_binning option; finer near the camera).
  std::string depth_binning = "linear";
  // Each bound moves as m * old + (1 - m) * new after every step (METHOD.md section 3: 0.99).
  double bins_momentum = 0.99;
  // The bounds' targets: min_factor * the batch's mean minimum of D^pr and max_factor * its mean
  // maximum (METHOD.md section 3: 0.9 and 1.1, ManyDepth's). A prior that puts the near pixels
  // too far keeps their true depth below the nearest hypothesis (docs/METHOD_NOTES.md).
  double bins_min_factor = 0.9, bins_max_factor = 1.1;
  // Depth that the disparity heads output before training (their bias is set to match); 0 keeps
  // Monodepth2's initialisation, whose sigmoid 0.5 starts every pixel at about 2 * min_depth.
  double initial_depth = 0.0;
  // Forward motion per frame that the pose net outputs before training (the depth's units; its
  // translation-z bias is set to match); 0 keeps the initialisation, translations near 0.
  double initial_forward_motion = 0.0;
  // Start every ResNet block of the three encoders as its shortcut (bn2's scale 0:
  // nn::ResNet18Encoder::zero_init_residual); pretrained weights, when given, replace it.
  bool zero_init_residual = false;
  std::string pretrained = "";  // optional safetensors of an ImageNet ResNet18
  std::string init_from = "";   // optional checkpoint whose model weights start the training

  // ---- Table 3 switches ----
  bool domd = true;                   // dynamic object motion disentanglement (Eq. 1-2)
  bool cycle_consistency = true;      // L_c: D_t supervises D^pr (Eq. 5-6)
  bool manydepth_consistency = true;  // ManyDepth's opposite term: D_t pulled to detached D^pr
  // With manydepth_consistency: that term also on the dynamic pixels S_t, whose cost volume DOMD
  // builds from D^pr itself. Both measured in docs/METHOD_NOTES.md, and off.
  bool consistency_on_dynamic = false;
  // Where D_t's photometric loss applies, with manydepth_consistency (whose term covers the rest):
  //   all        every pixel (default);
  //   reliable   only where the cost volume is reliable and the sample not augmented: ManyDepth's
  //              and the authors' compute_losses, where the two masks are complements;
  //   consistent only where the cost volume is reliable, but everywhere on augmented samples.
  std::string multi_reprojection = "all";
  // How the cost volume's reliability is judged: method (METHOD.md: confidence = every sample
  // inside the margin; the consistency mask of scale s against that scale's D^pr) or manydepth
  // (ManyDepth's code: also no confidence within 2 pixels of the 1/4-scale map's edge, and every
  // scale's mask against the finest D^pr).
  std::string matching_mask = "method";
  bool occlusion_aware_cv = true;  // missing/occluded voxels in the cost volume (Eq. 3-4)
  std::string occluded_voxels = "nearest_visible";  // nearest_visible (paper) | feature_max
  int64_t occlusion_radius = 3;
  bool loss_switching = true;  // Eq. S1
  bool loss_masking = true;    // M_a, Eq. 9
  // A target pixel whose sample in t' falls off the image counts as not visible in t' (not in
  // METHOD.md: border padding fetches the edge pixel there; measured in METHOD_NOTES).
  bool off_image_masking = false;
  bool joint_training = true;  // off: train the depth prior, freeze it, then the multi-frame net

  // ---- optimisation ----
  double lr = 1e-4;
  int64_t epochs = 20;
  int64_t max_steps = 0;  // 0 = epochs decide
  // "step": METHOD.md's StepLR, lr * lr_gamma^(epoch / lr_step_epochs), or by optimiser steps
  // when lr_step_steps > 0. "cosine" (not in METHOD.md; measured in METHOD_NOTES): half a cosine
  // over the run's steps from lr down to lr * lr_gamma (nn::cosine_annealing_lr).
  std::string lr_schedule = "step";
  int64_t lr_step_epochs = 15;
  int64_t lr_step_steps = 0;  // > 0: StepLR counts optimiser steps instead of epochs
  double lr_gamma = 0.1;
  // > 0: the first N steps ramp the learning rate linearly, step k (from 0) at (k + 1) / N of
  // the scheduled rate (not in METHOD.md; measured in METHOD_NOTES, off by default).
  int64_t lr_warmup_steps = 0;
  // > 0: keep an exponential moving average of the weights (nn/weight_average.h) with this
  // decay; validation, evaluation, inference and init_from read the average (not in METHOD.md;
  // measured in METHOD_NOTES). 0: off.
  double ema_decay = 0.0;
  int64_t freeze_after_steps = 0;  // freeze the depth prior and pose nets after N steps (0 = never)
  double ssim_weight = 0.85;
  // Where each scale's photometric loss is computed: "full_resolution" (Monodepth2: the disparity
  // upsampled to the input) or "per_scale" (Monodepth v1, the authors' v1_multiscale: the images
  // and K of that scale, so coarse scales see large motions as small ones). Measured at 192x64
  // from scratch: per_scale turns the pose net's translation about 90 degrees sideways within
  // 200 steps and the depth never recovers (docs/METHOD_NOTES.md, session 22).
  std::string photometric_scales = "full_resolution";
  double smoothness_weight = 1e-3;
  uint64_t seed = 0;
  int64_t threads = 2;
  // The convolutions' products in the training steps: "fp32", or "bf16" (both operands rounded to
  // bfloat16, float32 sums, on the passes where that is faster; needs AVX512-BF16; the demo's
  // step about 12 % shorter at the same accuracy, docs/BENCHMARKS.md section 6). Validation and
  // `ddepth eval` compute in float32; `ddepth infer --conv-precision` chooses for itself.
  std::string conv_precision = "fp32";

  // ---- augmentation ----
  bool color_jitter = true;
  bool flip = true;
  bool cv_augmentation = true;  // ManyDepth's static-camera and zero-pose augmentations

  // ---- output ----
  std::string out_dir = "outputs/train";
  int64_t log_every = 10;
  int64_t val_every = 500;
  int64_t val_samples = 64;  // validation uses at most this many samples of the val split
  int64_t checkpoint_every = 500;
};

// Parses a JSON object over the defaults; `source` names it in errors.
Config config_from_json(const std::string& json_text, const std::string& source);
// Reads a file (errors name the file).
Config load_config(const std::string& path);
// Applies "key=value" overrides (value parsed as the key's type); if one is refused, none is.
void apply_overrides(Config& config, const std::vector<std::string>& overrides);
// The full config as pretty JSON (what a checkpoint stores).
std::string config_to_json(const Config& config);
// The config a resumed run continues with: `requested`, when it differs from the checkpoint's
// `stored` config only in the length of the schedule or the cadence of its outputs (max_steps,
// epochs, log_every, val_every, val_samples, checkpoint_every, num_workers); anything else would
// make the resumed run differ from one that never stopped, so it is refused naming the key and
// `checkpoint`.
Config resume_config(const Config& stored, const Config& requested, const std::string& checkpoint);
// Checks cross-field constraints (sizes multiple of 32, ranges); throws naming the key.
void validate(const Config& config);

}  // namespace dd::dynamicdepth
