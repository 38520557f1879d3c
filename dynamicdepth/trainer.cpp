#include "dynamicdepth/trainer.h"

#include <omp.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>

#include "core/autograd.h"
#include "core/file_io.h"
#include "core/format.h"
#include "core/kernels/simd.h"
#include "core/profile.h"
#include "core/progress.h"
#include "dynamicdepth/data/cityscapes.h"
#include "dynamicdepth/data/kitti.h"
#include "dynamicdepth/data/loader.h"
#include "dynamicdepth/data/synthetic.h"
#include "dynamicdepth/evaluate.h"
#include "dynamicdepth/visualize.h"
#include "nn/safetensors.h"

namespace dd::dynamicdepth {
namespace {

std::atomic<bool> g_interrupted{false};
// The first Ctrl-C stops the run after its step, with a checkpoint; the handler then gives way
// to the default one, so that a second Ctrl-C ends the program at once (checkpoints are written
// to a temporary file and renamed, so one cut short leaves the last one whole).
extern "C" void on_sigint(int) {
  g_interrupted = true;
  static const char kSaid[] =
      "\n[train] Ctrl-C: stopping after this step with a checkpoint; Ctrl-C again quits now\n";
  [[maybe_unused]] const ssize_t n = write(STDERR_FILENO, kSaid, sizeof kSaid - 1);
  std::signal(SIGINT, SIG_DFL);
}

// Installs the Ctrl-C handler for the lifetime of a run and restores the previous one after.
class InterruptScope {
 public:
  InterruptScope() {
    g_interrupted = false;
    previous_ = std::signal(SIGINT, on_sigint);
  }
  ~InterruptScope() { std::signal(SIGINT, previous_); }

 private:
  void (*previous_)(int);
};

namespace fs = std::filesystem;

// Whether `dir` already holds a run: its checkpoint or its log.
bool holds_a_run(const std::string& dir) {
  return fs::exists(fs::path(dir) / "checkpoint.safetensors") ||
         fs::exists(fs::path(dir) / "log.jsonl");
}

bool same_folder(const fs::path& a, const fs::path& b) {
  return fs::weakly_canonical(fs::absolute(a)) == fs::weakly_canonical(fs::absolute(b));
}

// The log of a resumed run, as if it had never stopped: the lines of the checkpoint's own run up
// to `step` (a run that went on past its last checkpoint logged steps that will now be taken
// again), written to out_dir/log.jsonl, so that a resume into another folder has whole curves too.
void continue_log(const std::string& checkpoint, const std::string& out_dir, int64_t step) {
  const fs::path source = fs::path(checkpoint_folder(checkpoint)) / "log.jsonl";
  if (!fs::exists(source)) return;
  std::istringstream in(read_file(source.string()));
  std::string kept;
  for (std::string line; std::getline(in, line);) {
    const nlohmann::json j = nlohmann::json::parse(line, nullptr, false);
    if (!j.is_discarded() && j.contains("step") && j["step"].is_number() &&
        j["step"].get<int64_t>() > step)
      continue;
    kept += line + "\n";
  }
  make_folder(out_dir);
  write_file_atomic(out_dir + "/log.jsonl", kept);
}

// Where a training step's time goes, averaged over the steps since the last log line: waiting
// for the batch, the forward pass with the losses, the backward pass, the finite checks of the
// loss terms and gradients, and Adam with the bins update. Written to log.jsonl as ms_per_step.
class StepTimes {
 public:
  enum Part { Data, Forward, Backward, Checks, Optimizer, kParts };
  void start() { last_ = std::chrono::steady_clock::now(); }
  void lap(Part part) {
    const auto now = std::chrono::steady_clock::now();
    ms_[part] += std::chrono::duration<double, std::milli>(now - last_).count();
    last_ = now;
  }
  void step_done() { ++steps_; }
  nlohmann::json take() {
    static const char* const names[kParts] = {"data", "forward", "backward", "checks", "optimizer"};
    nlohmann::json j = nlohmann::json::object();
    for (int p = 0; p < kParts; ++p) {
      j[names[p]] = steps_ > 0 ? ms_[p] / double(steps_) : 0.0;
      ms_[p] = 0;
    }
    steps_ = 0;
    return j;
  }

 private:
  std::chrono::steady_clock::time_point last_;
  double ms_[kParts] = {};
  int64_t steps_ = 0;
};

}  // namespace

void check_finite(const std::string& what, float value, int64_t step) {
  DD_CHECK(std::isfinite(value), "training step ", step, ": ", what, " is ",
           std::isnan(value) ? "NaN" : "Inf",
           "; the step was not applied and no checkpoint was written");
}

std::string split_list(const Config& c, const std::string& split) {
  static const std::string placeholder = "{split}";
  std::string list = c.split_file;
  for (size_t at = list.find(placeholder); at != std::string::npos;
       at = list.find(placeholder, at + split.size())) {
    list.replace(at, placeholder.size(), split);
  }
  return list;
}

bool kitti_split_ignored(const Config& c) {
  return c.dataset == "kitti" && c.split_file.find("{split}") == std::string::npos;
}

std::shared_ptr<data::Dataset> open_dataset(const Config& c, const std::string& split,
                                            bool training) {
  data::DatasetOptions base;
  base.width = c.width;
  base.height = c.height;
  base.offsets = training ? std::vector<int>{-1, 0, 1} : std::vector<int>{-1, 0};
  base.load_depth = !training;
  base.poses_if_present = !training;  // the evaluation scores the pose net where it can
  if (training) {
    base.augment = data::AugmentOptions::training();
    if (!c.color_jitter) base.augment.colour_prob = 0;
    if (!c.flip) base.augment.flip_prob = 0;
    if (!c.cv_augmentation) base.augment.static_camera_prob = base.augment.zero_pose_prob = 0;
  }
  if (!c.mask_dir.empty()) base.masks.dir = c.mask_dir;
  if (c.dataset == "synth") {
    data::SyntheticOptions o;
    static_cast<data::DatasetOptions&>(o) = base;
    o.root = c.data_path;
    o.split = split;
    o.moving_masks = !training;  // only the evaluation's breakdown reads them
    return std::make_shared<data::SyntheticDataset>(o);
  }
  if (c.dataset == "kitti") {
    data::KittiOptions o;
    static_cast<data::DatasetOptions&>(o) = base;
    o.root = c.data_path;
    o.split_file = split_list(c, split);
    if (!c.gt_depth.empty()) {
      o.depth_source = data::KittiDepthSource::Png;
      o.png_depth_template = c.gt_depth;
    }
    return std::make_shared<data::KittiRawDataset>(o);
  }
  data::CityscapesOptions o;
  static_cast<data::DatasetOptions&>(o) = base;
  o.root = c.data_path;
  o.split = split;
  o.file_list = split_list(c, split);
  return std::make_shared<data::CityscapesDataset>(o);
}

Trainer::Trainer(const Config& config, const TrainOptions& options)
    : config_(config), options_(options), gen_(config.seed) {
  if (!options_.resume.empty())
    config_ = resume_config(checkpoint_config(options_.resume), config, options_.resume);
  dynamicdepth::validate(config_);
  // Never write over a run: a fresh one needs a folder without one, a resume may go on in its
  // checkpoint's own folder or move to a folder without one.
  const bool resumes_in_place =
      !options_.resume.empty() && same_folder(checkpoint_folder(options_.resume), config_.out_dir);
  if (resumes_in_place) {
    // In place means from the folder's own checkpoint: resuming there from another file (a copy
    // of an earlier step) would cut the log back to that step and write over the later state.
    const fs::path own = fs::path(config_.out_dir) / "checkpoint.safetensors";
    DD_CHECK(!fs::exists(own) || fs::equivalent(own, options_.resume), options_.resume,
             ": resuming it in its folder would write over the run's own checkpoint ", own.string(),
             " and cut its log back; resume it into another folder with --set "
             "out_dir=DIR, or resume ",
             own.string());
  }
  if (!resumes_in_place && holds_a_run(config_.out_dir)) {
    const fs::path ck = fs::path(config_.out_dir) / "checkpoint.safetensors";
    DD_CHECK(!fs::exists(ck), config_.out_dir, ": already holds a run; continue it with --resume ",
             ck.string(), " or choose another out_dir");
    DD_CHECK(false, config_.out_dir,
             ": already holds the log.jsonl of a run that stopped before its first checkpoint; "
             "remove it or choose another out_dir");
  }
  omp_set_num_threads(static_cast<int>(config_.threads));
  conv_precision_ = parse_conv_precision(config_.conv_precision);
  require_conv_precision(conv_precision_);  // refuses bf16 on a CPU without it, before any work
  Generator init(config_.seed);
  model_ = std::make_shared<DynamicDepthModel>(config_, init);
  nn::AdamOptions adam;
  adam.lr = config_.lr;
  adam_ = std::make_unique<nn::Adam>(model_->named_parameters(), adam);
  // StepLR counts epochs (METHOD.md's 15) or, for short runs, optimiser steps.
  scheduler_ = std::make_unique<nn::StepLR>(
      *adam_, config_.lr_step_steps > 0 ? config_.lr_step_steps : config_.lr_step_epochs,
      config_.lr_gamma);
  train_set_ = open_dataset(config_, config_.split, true);
  val_set_ = open_dataset(config_, config_.val_split, false);
  if (kitti_split_ignored(config_) && !options_.quiet) {
    std::printf(
        "[train] KITTI: validation reads the training frames (%s); a list per split is "
        "split_file with {split}, e.g. splits/eigen_zhou/{split}_files.txt\n",
        config_.split_file.empty() ? ("every frame under " + config_.data_path).c_str()
                                   : ("split_file " + config_.split_file).c_str());
  }
  DD_CHECK(train_set_->size() >= config_.batch_size, "train: the ", config_.split, " split of ",
           config_.data_path, " has ", train_set_->size(), " samples, fewer than a batch of ",
           config_.batch_size);
  const int64_t per_epoch = train_set_->size() / config_.batch_size;
  total_steps_ = config_.max_steps > 0 ? config_.max_steps : config_.epochs * per_epoch;
  if (!config_.init_from.empty() && options_.resume.empty()) {
    // The adaptive bins come with the weights (METHOD.md section 3): the depth scale of a
    // self-supervised model is the weights' own, on whatever data it goes on training, so
    // min_depth_bin / max_depth_bin start only a run from random weights.
    load_model_weights(config_.init_from, *model_);
  }
  if (!config_.pretrained.empty() && options_.resume.empty() && config_.init_from.empty()) {
    const nn::StateDict imagenet = nn::load_safetensors(config_.pretrained);
    model_->prior->encoder->load_pretrained(imagenet, config_.pretrained);
    model_->pose->encoder->load_pretrained(imagenet, config_.pretrained);
    model_->matching->encoder->load_pretrained_backbone(imagenet, config_.pretrained);
  }
  // From the weights the run starts with (init_from's or the pretrained ones included).
  if (config_.ema_decay > 0)
    average_ = std::make_unique<nn::WeightAverage>(*model_, config_.ema_decay);
  if (!options_.resume.empty()) {
    LoadedCheckpoint ck = load_checkpoint(options_.resume, *model_, *adam_, gen_, average_.get());
    position_ = ck.position;
    // Stopping at the step the checkpoint holds is a finished run (nothing to do); an end before
    // it cannot be honoured without the weights of that step, which are gone.
    DD_CHECK(position_.step <= total_steps_, options_.resume, ": the run is at step ",
             position_.step, " but this config ends it at step ", total_steps_,
             " ('max_steps', or 'epochs' when max_steps is 0): a resume can only end at or after "
             "the step it starts from");
    if (steps_by_epoch()) scheduler_->set_epoch(position_.epoch);
    if (position_.frozen) model_->freeze_prior_and_pose(true);
    continue_log(options_.resume, config_.out_dir, position_.step);
  }
}

Phase Trainer::phase_for(int64_t step) const {
  if (!config_.joint_training) {
    const int64_t first = config_.freeze_after_steps > 0 ? config_.freeze_after_steps
                                                         : std::max<int64_t>(1, total_steps_ / 2);
    return step < first ? Phase::PriorOnly : Phase::MultiFrame;
  }
  if (config_.freeze_after_steps > 0 && step >= config_.freeze_after_steps) {
    return Phase::MultiFrame;
  }
  return Phase::Joint;
}

void Trainer::apply_phase(Phase phase) {
  const bool frozen = phase == Phase::MultiFrame;
  if (frozen != model_->prior_and_pose_frozen()) model_->freeze_prior_and_pose(frozen);
  position_.frozen = frozen;
}

double Trainer::validate(int64_t step) {
  std::optional<nn::AveragedWeightsScope> averaged;  // the average in the model until the end
  if (average_) averaged.emplace(*model_, *average_);
  const ModelEvaluation e = evaluate_model(*model_, *val_set_, eval_protocol(config_.dataset),
                                           config_.val_samples, config_.batch_size);
  nlohmann::json j = {{"step", step},
                      {"val",
                       {{"abs_rel", e.final_depth.all.abs_rel},
                        {"abs_rel_dynamic", e.final_depth.dynamic.abs_rel},
                        {"rmse", e.final_depth.all.rmse},
                        {"a1", e.final_depth.all.a1},
                        {"prior_abs_rel", e.prior.all.abs_rel},
                        {"prior_abs_rel_dynamic", e.prior.dynamic.abs_rel}}}};
  // The pose net against the split's poses where it has them (pose_metrics.h; beside "val", whose
  // keys are the curves' depth metrics).
  if (e.pose.pairs > 0) {
    j["val_pose"] = {{"rotation_deg", e.pose.rotation_deg_mean},
                     {"translation_angle_deg", e.pose.translation_angle_deg_mean},
                     {"azimuth_bias_deg", e.pose.azimuth_bias_deg},
                     {"scale_std_rel", e.pose.scale_std_rel}};
  }
  append_file(config_.out_dir + "/log.jsonl", j.dump() + "\n");
  if (options_.on_validation) options_.on_validation(step, e.final_depth.all.abs_rel);
  return e.final_depth.all.abs_rel;
}

void Trainer::write_curves() const {
  std::ifstream in(config_.out_dir + "/log.jsonl");
  std::map<std::string, CurveSeries> loss, val, pose;
  const auto add_point = [](std::map<std::string, CurveSeries>& curves, const std::string& key,
                            double step, double value) {
    CurveSeries& series = curves[key];
    series.name = key;
    series.x.push_back(step);
    series.y.push_back(value);
  };
  for (std::string line; std::getline(in, line);) {
    const nlohmann::json j = nlohmann::json::parse(line, nullptr, false);
    if (j.is_discarded() || !j.contains("step")) continue;
    const double step = j["step"].get<double>();
    // The pose net's two errors (degrees, from tens at the start to tenths: a log axis); the
    // signed bias and the scale's spread stay in the log.
    if (j.contains("val_pose") && j["val_pose"].is_object()) {
      for (auto it = j["val_pose"].begin(); it != j["val_pose"].end(); ++it) {
        if (it.key() != "rotation_deg" && it.key() != "translation_angle_deg") continue;
        add_point(pose, it.key(), step, it.value().get<double>());
      }
    }
    const bool is_val = j.contains("val");
    const nlohmann::json& values = is_val ? j["val"] : j["loss"];
    if (!values.is_object()) continue;
    for (auto it = values.begin(); it != values.end(); ++it)
      add_point(is_val ? val : loss, it.key(), step, it.value().get<double>());
  }
  auto values_of = [](const std::map<std::string, CurveSeries>& m) {
    std::vector<CurveSeries> v;
    for (const auto& [k, s] : m) v.push_back(s);
    return v;
  };
  if (!loss.empty()) {
    CurveOptions o;
    o.title = "training loss terms";
    o.log_y = true;
    write_curves_png(config_.out_dir + "/loss_curves.png", values_of(loss), o);
  }
  if (!val.empty()) {
    // RMSE (metres) on its own plot: on the axis of the ratios (Abs Rel, delta) it flattens them.
    std::vector<CurveSeries> ratios, rmse;
    for (const auto& [k, s] : val)
      (k.find("rmse") != std::string::npos ? rmse : ratios).push_back(s);
    CurveOptions o;
    o.title = "validation: Abs Rel and delta < 1.25";
    if (!ratios.empty()) write_curves_png(config_.out_dir + "/val_curves.png", ratios, o);
    o.title = "validation: RMSE (m)";
    if (!rmse.empty()) write_curves_png(config_.out_dir + "/val_rmse_curves.png", rmse, o);
  }
  if (!pose.empty()) {
    CurveOptions o;
    o.title = "validation: the pose net's errors against the true poses (degrees)";
    o.log_y = true;
    write_curves_png(config_.out_dir + "/val_pose_curves.png", values_of(pose), o);
  }
}

TrainSummary Trainer::run() {
  make_folder(config_.out_dir);
  const std::string checkpoint = config_.out_dir + "/checkpoint.safetensors";
  write_file_atomic(config_.out_dir + "/config.json", config_to_json(config_) + "\n");
  InterruptScope interrupt;
  data::LoaderOptions lo;
  lo.batch_size = config_.batch_size;
  lo.workers = static_cast<int>(config_.num_workers);
  lo.seed = config_.seed;
  data::DataLoader loader(train_set_, lo);

  TrainSummary summary;
  summary.checkpoint = checkpoint;
  const auto start = std::chrono::steady_clock::now();
  std::unique_ptr<ProgressBar> bar;
  if (!options_.quiet) bar = std::make_unique<ProgressBar>("train", total_steps_, "step");
  model_->train();
  int64_t steps_this_run = 0;
  StepTimes times;
  profile::reset();
  double profiled_seconds = 0;  // wall time of the profiled steps, data wait included
  int64_t profiled_steps = 0;
  // Off again however the loop ends: the end of the data, a NaN that throws, Ctrl-C.
  struct ProfileOff {
    ~ProfileOff() { profile::set_enabled(false); }
  } profile_off;
  auto save = [&] {
    save_checkpoint(checkpoint, *model_, *adam_, config_, position_, gen_, average_.get());
  };

  while (position_.step < total_steps_) {
    loader.start_epoch(position_.epoch);
    data::Batch batch;
    for (int64_t k = 0; k < position_.batch; ++k) loader.next(batch);  // resume mid-epoch
    bool epoch_done = true;
    while (position_.step < total_steps_) {
      const bool profiling = options_.profile && steps_this_run >= 1;
      profile::set_enabled(profiling);
      const auto step_start = std::chrono::steady_clock::now();
      times.start();
      if (!loader.next(batch)) break;
      times.lap(StepTimes::Data);
      const Phase phase = phase_for(position_.step);
      apply_phase(phase);
      // Step k (from 0) runs at the cosine's rate of step k, or at base_lr * gamma^(k /
      // lr_step_steps), as torch's StepLR stepped once per iteration.
      const int64_t warmup = config_.lr_warmup_steps;
      if (config_.lr_schedule == "cosine") {
        adam_->set_lr(nn::cosine_annealing_lr(config_.lr, config_.lr * config_.lr_gamma,
                                              position_.step, total_steps_));
      } else if (config_.lr_step_steps > 0) {
        scheduler_->set_epoch(position_.step);
      } else if (warmup > 0 && position_.step <= warmup) {
        // The per-epoch schedule keeps the last step's rate: start the ramp's factor from the
        // scheduled rate, and go back to it at the step after the ramp.
        scheduler_->set_epoch(scheduler_->epoch());
      }
      if (position_.step < warmup)
        adam_->set_lr(adam_->lr() * double(position_.step + 1) / double(warmup));
      adam_->zero_grad();
      StepResult r;
      {
        // Only the step itself: validation and evaluation stay float32.
        const ConvPrecisionGuard precision(conv_precision_);
        r = model_->training_step(batch, phase, gen_);
        times.lap(StepTimes::Forward);
        // The terms, those of the coarse scales, then the totals: the message names the first
        // non-finite one in that order, the most particular term that is wrong.
        const auto check_term = [&](const std::string& name, const Tensor& t) {
          check_finite("loss term '" + name + "'", t.item(), position_.step);
        };
        const auto is_total = [](const std::string& name) {
          return name.size() >= 5 && name.compare(name.size() - 5, 5, "total") == 0;
        };
        for (const auto& [name, t] : r.terms)
          if (!is_total(name)) check_term(name, t);
        for (const auto& [name, t] : r.coarse_terms) check_term(name, t);
        for (const auto& [name, t] : r.terms)
          if (is_total(name)) check_term(name, t);
        times.lap(StepTimes::Checks);
        r.total.backward();
        times.lap(StepTimes::Backward);
      }
      {
        std::vector<std::string> names;
        std::vector<Tensor> grads;
        for (const auto& [name, p] : model_->named_parameters()) {
          if (!p.grad().defined()) continue;
          names.push_back(name);
          grads.push_back(p.grad());
        }
        const NonFinite bad = first_non_finite(grads);
        if (bad.tensor >= 0)
          check_finite("the gradient of '" + names[bad.tensor] + "'", bad.value, position_.step);
      }
      times.lap(StepTimes::Checks);
      adam_->step();
      model_->matching->encoder->update_bins(r.depth_prior, config_.min_depth,
                                             config_.bins_momentum, config_.bins_min_factor,
                                             config_.bins_max_factor);
      if (average_) average_->update(*model_);
      times.lap(StepTimes::Optimizer);
      times.step_done();
      if (profiling) {
        profile::set_enabled(false);
        profiled_seconds +=
            std::chrono::duration<double>(std::chrono::steady_clock::now() - step_start).count();
        profiled_steps++;
      }
      position_.step++;
      position_.batch++;
      steps_this_run++;

      if (position_.step % config_.log_every == 0 || position_.step == total_steps_) {
        nlohmann::json terms = nlohmann::json::object();
        for (const auto& [name, t] : r.terms) terms[name] = t.item();
        const double secs =
            std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
        const nlohmann::json j = {
            {"step", position_.step},
            {"epoch", position_.epoch},
            {"lr", adam_->lr()},
            {"min_depth_bin", model_->matching->encoder->min_depth_bin.item()},
            {"max_depth_bin", model_->matching->encoder->max_depth_bin.item()},
            {"samples_per_s", double(steps_this_run * config_.batch_size) / secs},
            {"ms_per_step", times.take()},
            {"loss", terms}};
        append_file(config_.out_dir + "/log.jsonl", j.dump() + "\n");
      }
      if (bar) {
        // Samples/s, the total and each net's photometric term (every term is in log.jsonl).
        const double secs =
            std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
        std::string suffix = format_fixed(double(steps_this_run * config_.batch_size) / secs, 1) +
                             " samples/s  loss " + format_fixed(r.total.item(), 4);
        for (const auto& [name, t] : r.terms)
          if (name.find("reprojection") != std::string::npos)
            suffix += " " + name.substr(0, name.find('/')) + " " + format_fixed(t.item(), 4);
        bar->update(position_.step, suffix);
      }
      if (position_.step % config_.val_every == 0) validate(position_.step);
      if (position_.step % config_.checkpoint_every == 0) save();
      if (g_interrupted) {
        save();
        summary.interrupted = true;
        epoch_done = false;
        break;
      }
      if (options_.stop_after_steps > 0 && steps_this_run >= options_.stop_after_steps) {
        epoch_done = false;
        break;
      }
    }
    if (!epoch_done) break;
    if (position_.step >= total_steps_ && position_.batch < loader.batches_per_epoch()) break;
    position_.epoch++;
    position_.batch = 0;
    if (steps_by_epoch()) scheduler_->step();
  }
  profile::set_enabled(false);  // a step left at the end of the data had it on
  if (bar) bar->finish();
  save();
  if (options_.profile && profiled_steps > 0) {
    summary.profile = config_.out_dir + "/profile.md";
    const std::string text =
        "# Where a training step's time goes\n\n" + std::to_string(profiled_steps) +
        " steps (steps " + std::to_string(position_.step - profiled_steps + 1) + "-" +
        std::to_string(position_.step) + "), " +
        format_fixed(profiled_seconds * 1e3 / profiled_steps, 1) + " ms a step of wall time, " +
        std::to_string(config_.threads) + " threads, " + simd::instruction_set() +
        " kernels, convolutions in " + config_.conv_precision +
        ". Times are exclusive (an op called inside another is charged to itself); "
        "'(backward)' is the op's backward closure and the ops it calls.\n\n" +
        profile::markdown_table(profile::rows(), profiled_seconds, profiled_steps) +
        "\n## The convolutions by shape\n\nEach kernel call timed whole: 'forward', 'dx' (the "
        "input's gradient) and 'dW' (the weight's and the bias's); the shape is N, input "
        "channels, H x W > output channels, kernel, stride.\n\n" +
        profile::detail_markdown_table(profile::detail_rows(), profiled_seconds, profiled_steps,
                                       100);
    write_file_atomic(summary.profile, text);
  }
  write_curves();
  summary.steps = steps_this_run;
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  summary.samples_per_second =
      summary.seconds > 0 ? double(steps_this_run * config_.batch_size) / summary.seconds : 0;
  return summary;
}

}  // namespace dd::dynamicdepth
