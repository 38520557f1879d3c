// ddepth demo: the main job, from nothing but the repository.
//   1. renders the default synthetic street into data/synth (unless it is there);
//   2. trains DynamicDepth on it (configs/demo.json, or configs/demo_portable.json without AVX-512;
//      a rerun resumes an interrupted training);
//   3. evaluates D_t, D^pr and the constant baseline on the synthetic test split;
//   4. fits the seven real KITTI frames (copied into data/kitti_tiny with their licence before
//      anything else, so that a missing folder fails at once) without their depth, starting from
//      the synthetic weights, and scores the result against the LiDAR;
//   5. writes outputs/demo/: metrics.json, tables.md, the curves and the panels, and judges the
//      results against the targets (dynamicdepth/demo_targets.h).
#include <omp.h>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <nlohmann/json.hpp>

#include "core/file_io.h"
#include "core/kernels/simd.h"
#include "core/progress.h"
#include "dynamicdepth/breakdown.h"
#include "dynamicdepth/demo_targets.h"
#include "dynamicdepth/eval_panels.h"
#include "dynamicdepth/evaluate.h"
#include "dynamicdepth/report.h"
#include "dynamicdepth/synth/synth.h"
#include "dynamicdepth/trainer.h"
#include "dynamicdepth/visualize.h"
#include "tools/commands.h"

namespace dd::tools {
namespace {

namespace fs = std::filesystem;
using namespace dd::dynamicdepth;

// The first of DIR.previous, DIR.previous-2, DIR.previous-3, ... that does not exist.
std::string free_previous_name(const std::string& dir) {
  std::string name = dir + ".previous";
  for (int n = 2; fs::exists(name); ++n) name = dir + ".previous-" + std::to_string(n);
  return name;
}

// Trains `config` into config.out_dir, resuming the checkpoint of an earlier run of the same
// config (which may have finished: then nothing is trained) unless `start_over` says that run
// started from weights that have since been retrained.
TrainSummary train_or_resume(const Config& config, const char* what, bool start_over = false) {
  const std::string ck = config.out_dir + "/checkpoint.safetensors";
  TrainOptions options;
  const bool same_config =
      fs::exists(ck) && config_to_json(checkpoint_config(ck)) == config_to_json(config);
  if (same_config && !start_over) {
    options.resume = ck;
  } else if (fs::exists(config.out_dir)) {
    // A run of another config, of older starting weights, or one that died before its first
    // checkpoint: kept under a name of its own rather than written over.
    const std::string previous = free_previous_name(config.out_dir);
    fs::rename(config.out_dir, previous);
    std::printf("[demo] %s: the earlier run in %s %s; moved to %s\n", what, config.out_dir.c_str(),
                same_config ? "started from weights trained again since" : "had another config",
                previous.c_str());
  }
  std::printf("[demo] %s: %s\n", what, options.resume.empty() ? "training" : "resuming");
  Trainer trainer(config, options);
  const TrainSummary s = trainer.run();
  std::printf("[demo] %s: %lld steps in %.0f s (%.2f samples/s)\n", what,
              static_cast<long long>(s.steps), s.seconds, s.samples_per_second);
  if (s.interrupted) {
    std::printf(
        "[demo] interrupted; the checkpoint %s is saved, and running the demo again "
        "resumes from it\n",
        s.checkpoint.c_str());
  }
  return s;
}

// The training config the demo uses unless --config names one: as many steps as fit the job's 30
// minutes with this build's kernels. Without AVX-512 a training step takes about 1.5 times as long
// (docs/BENCHMARKS.md section 8), and the 2600 steps of configs/demo.json would take about 33
// minutes on a fresh machine of this kind; configs/demo_portable.json is the same config with
// 1800 steps (about 24 minutes there). README "How long it takes".
std::string default_demo_config() {
  return simd::has_avx512() ? "configs/demo.json" : "configs/demo_portable.json";
}

struct DemoArgs {
  std::string out = "outputs/demo", data = "data/synth", config = default_demo_config();
  std::string kitti = "../shared/data/kitti_tiny", kitti_copy = "data/kitti_tiny";
  bool kitti_given = false;  // --kitti on the command line: its folder must exist
  int64_t kitti_steps = 60;
  double started_at = -1;  // --started-at: when the whole job began, seconds since the epoch
};

double seconds_since_epoch() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

// The file in the copy of the KITTI frames that says where they were copied from, so that a
// --kitti naming other frames replaces the copy instead of being ignored.
constexpr const char* kCopiedFrom = "COPIED_FROM";

std::string absolute_path(const std::string& p) {
  return fs::absolute(p).lexically_normal().string();
}

// Copies the KITTI frames into a.kitti_copy unless it holds a copy of the same folder.
void copy_kitti_frames(const DemoArgs& a) {
  const fs::path marker = fs::path(a.kitti_copy) / kCopiedFrom;
  if (fs::exists(a.kitti_copy) && !a.kitti_given) return;  // the copy serves without its source
  DD_CHECK(fs::is_directory(a.kitti), a.kitti, " (", absolute_path(a.kitti),
           "): the KITTI frames to fit are missing; the demo reads them from beside the "
           "repository (run it from the repository's root) or from --kitti DIR");
  if (fs::exists(a.kitti_copy)) {
    if (fs::exists(marker) && read_file(marker.string()) == absolute_path(a.kitti) + "\n") return;
    std::printf("[demo] %s holds other KITTI frames than --kitti %s: copying them again\n",
                a.kitti_copy.c_str(), a.kitti.c_str());
    fs::remove_all(a.kitti_copy);
  }
  // data/ exists only once the demo rendered into it; with --data elsewhere it may not.
  fs::create_directories(fs::path(a.kitti_copy).parent_path());
  fs::copy(a.kitti, a.kitti_copy, fs::copy_options::recursive);
  write_file_atomic(marker.string(), absolute_path(a.kitti) + "\n");
}

// The KITTI fit's config, from the synthetic training's: the seven frames copied (with their
// licence) into kitti_copy unless they are there, opened once to find how many can be targets.
Config kitti_fit_config(const DemoArgs& a, const Config& config, const std::string& checkpoint) {
  copy_kitti_frames(a);
  Config kc = config;
  kc.dataset = "kitti";
  kc.data_path = a.kitti_copy;
  kc.gt_depth = "{root}/{date}/{drive}/proj_depth/velodyne/image_0{cam}/{frame}.png";
  kc.init_from = checkpoint;
  kc.out_dir = a.out + "/kitti_fit";
  kc.max_steps = a.kitti_steps;
  kc.lr_step_steps = 0;  // a short fit from trained weights: the config's learning rate
  // Batches of 2, or 1 when fewer frames than that can be targets (a 3-frame set has one).
  const int64_t fit_samples = open_dataset(kc, kc.split, true)->size();
  DD_CHECK(fit_samples >= 1, a.kitti_copy, ": no frame with both neighbours to fit");
  kc.batch_size = std::min<int64_t>(2, fit_samples);
  kc.val_every = kc.max_steps;
  kc.val_split = "all";
  kc.val_samples = 8;
  kc.checkpoint_every = kc.max_steps;
  validate(kc);  // now, not after the synthetic training
  return kc;
}

}  // namespace

Command add_demo(CLI::App& app) {
  auto a = std::make_shared<DemoArgs>();
  app.add_option("--out", a->out, "output folder")->capture_default_str();
  app.add_option("--data", a->data, "synthetic data set (rendered when missing)")
      ->capture_default_str();
  app.add_option("--config", a->config,
                 "training config (the default is the one whose length fits 30 minutes with "
                 "this build's kernels: configs/demo.json with AVX-512, configs/demo_portable.json "
                 "without)")
      ->capture_default_str();
  CLI::Option* kitti =
      app.add_option("--kitti", a->kitti, "the KITTI frames to fit (kitti_tiny layout)")
          ->capture_default_str();
  app.add_option("--kitti-steps", a->kitti_steps, "fitting steps on the KITTI frames")
      ->capture_default_str()
      ->check(at_least(1));
  app.add_option("--started-at", a->started_at,
                 "when the whole job began, in seconds since the epoch (tools/run.sh demo passes "
                 "the moment before it installs and builds), so that the 30-minute target counts "
                 "them; without it that target is not judged");
  return [a, kitti]() {
    a->kitti_given = kitti->count() > 0;
    const auto start = std::chrono::steady_clock::now();
    if (a->started_at >= 0) {
      const double now = seconds_since_epoch();
      DD_CHECK(a->started_at <= now + 1, "--started-at ", a->started_at, " is later than now (",
               now, "): it is the job's start in seconds since the epoch");
    }
    // 0. What the demo needs from outside, checked before twenty minutes of rendering and training
    //    rather than after them: the training config and the KITTI frames to fit (copied now).
    Config config = load_config(a->config);
    std::printf("[demo] training config %s: %lld steps (%s kernels)\n", a->config.c_str(),
                static_cast<long long>(config.max_steps), simd::instruction_set());
    // ./data/synth and data/synth are one data set, not two configs.
    fs::path data_path = fs::path(a->data).lexically_normal();
    if (!data_path.has_filename()) data_path = data_path.parent_path();  // data/synth/
    config.data_path = data_path.string();
    config.out_dir = a->out + "/train";
    const std::string checkpoint = config.out_dir + "/checkpoint.safetensors";
    const Config kc = kitti_fit_config(*a, config, checkpoint);
    make_folder(a->out + "/panels");

    // 1. The synthetic street.
    std::vector<std::string> reused;  // what an earlier run made and this one kept
    if (fs::exists(a->data + "/manifest.json")) {
      reused.push_back("synthetic data " + a->data);
    } else {
      synth::SynthOptions so;
      so.out_dir = a->data;
      std::printf("[demo] rendering the synthetic street into %s\n", a->data.c_str());
      ProgressBar bar("synth", int64_t(so.sequences) * so.frames, "frame");
      const synth::RenderSummary r =
          synth::render_dataset(so, [&](int64_t done, int64_t) { bar.update(done); });
      bar.finish();
      std::printf("[demo] %lld frames at %.1f frames/s\n", static_cast<long long>(r.frames),
                  r.frames_per_second);
    }

    // 2. Training on it.
    const TrainSummary synth_run = train_or_resume(config, "synthetic training");
    if (synth_run.interrupted) return 130;  // the shell's status for a program stopped by SIGINT
    if (synth_run.steps == 0) reused.push_back("the finished training in " + config.out_dir);

    // 3. The synthetic test split.
    Generator gen(0);
    DynamicDepthModel model(config, gen);
    load_model_weights(checkpoint, model);
    const EvalOptions synth_eval;  // every pixel with depth, capped at 80 m
    const auto test_set = open_dataset(config, "test", false);
    std::printf("[demo] evaluating on the synthetic test split (%lld samples)\n",
                static_cast<long long>(test_set->size()));
    // Panels, and where the error is (breakdown.h: depth ranges, static / moving / still).
    const auto synth_panels = panel_writer(a->out + "/panels", "synth", 4, synth_eval);
    ModelBreakdown breakdown(synth_eval);
    const ModelEvaluation se =
        evaluate_model(model, *test_set, synth_eval, test_set->size(), config.batch_size, true,
                       [&](const data::Batch& batch, const Prediction& p) {
                         synth_panels(batch, p);
                         breakdown.add_batch(batch, p.depth, p.depth_prior);
                       });
    const auto synth_rows = standard_rows(se.final_depth, se.prior, se.baseline);

    // 4. The real KITTI frames (copied in step 0), fitted without their depth.
    // A fit of the same config is of the synthetic weights only if those were not trained
    // again since: after training here, fit afresh.
    const TrainSummary kitti_run =
        train_or_resume(kc, "KITTI fitting (no depth used)", synth_run.steps > 0);
    if (kitti_run.interrupted) return 130;
    if (kitti_run.steps == 0) reused.push_back("the finished KITTI fit in " + kc.out_dir);
    DynamicDepthModel kmodel(kc, gen);
    load_model_weights(kc.out_dir + "/checkpoint.safetensors", kmodel);
    const auto kitti_set = open_dataset(kc, "all", false);
    const EvalOptions kitti_eval = EvalOptions::kitti_eigen();
    const ModelEvaluation ke =
        evaluate_model(kmodel, *kitti_set, kitti_eval, kitti_set->size(), 2, false,
                       panel_writer(a->out + "/panels", "kitti", 2, kitti_eval));
    const auto kitti_rows = standard_rows(ke.final_depth, ke.prior, ke.baseline);

    // 5. Results.
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    nlohmann::ordered_json j = nlohmann::ordered_json::parse(report_json(synth_rows));
    j["kitti_abs_rel"] = ke.final_depth.all.abs_rel;
    j["kitti_prior_abs_rel"] = ke.prior.all.abs_rel;
    j["kitti_baseline_abs_rel"] = ke.baseline.all.abs_rel;
    j["kitti"] = nlohmann::ordered_json::parse(report_json(kitti_rows));
    j["breakdown"] = nlohmann::ordered_json::parse(breakdown.json());
    j["pose"] = nlohmann::ordered_json::parse(pose_json(se.pose));
    j["kitti_pose"] = nlohmann::ordered_json::parse(pose_json(ke.pose));
    j["seconds"] = seconds;  // of this call: a rerun that reuses its earlier work is quick
    j["reused"] = reused;
    j["config"] = nlohmann::ordered_json::parse(config_to_json(config));
    DemoTiming timing;
    timing.seconds = seconds;
    if (a->started_at >= 0) {
      timing.seconds = seconds_since_epoch() - a->started_at;
      timing.from_job_start = true;
      j["seconds_job"] = timing.seconds;  // install and build included
    }
    timing.reused = reused;
    timing.threads = omp_get_max_threads();
    const auto targets = demo_targets(se.final_depth, se.prior, se.baseline, timing);
    j["targets"] = nlohmann::ordered_json::parse(targets_json(targets));
    write_file_atomic(a->out + "/metrics.json", j.dump(2) + "\n");
    // The pose net against the renderer's poses and KITTI's GPS/IMU (oxts).
    const std::string synth_pose_title = "The pose net's T_{t->t-1} against the renderer's poses";
    const std::string kitti_pose_title = "The pose net's T_{t->t-1} against the GPS/IMU (oxts)";
    const std::string tables =
        "## Synthetic street, test split\n\n" + format_report(synth_rows, TableFormat::Markdown) +
        "\n" + breakdown.tables(TableFormat::Markdown) + "\n" +
        format_pose_table(se.pose, synth_pose_title, true) +
        "\n## KITTI drive 0023, 7 frames fitted without depth (Garg crop)\n\n" +
        format_report(kitti_rows, TableFormat::Markdown) + "\n" +
        format_pose_table(ke.pose, kitti_pose_title, true) +
        "\n## Against the targets (synthetic test split)\n\n" +
        format_targets(targets, TableFormat::Markdown);
    write_file_atomic(a->out + "/tables.md", tables);
    for (const char* curve :
         {"loss_curves.png", "val_curves.png", "val_rmse_curves.png", "val_pose_curves.png"}) {
      const fs::path from = fs::path(config.out_dir) / curve;
      if (fs::exists(from))
        fs::copy_file(from, fs::path(a->out) / curve, fs::copy_options::overwrite_existing);
    }
    std::printf("\nSynthetic street, test split:\n%s\n%s\n%s",
                format_report(synth_rows, TableFormat::Text).c_str(),
                breakdown.tables(TableFormat::Text).c_str(),
                format_pose_table(se.pose, synth_pose_title, false).c_str());
    std::printf("\nKITTI (7 real frames, fitted without depth, scored against LiDAR):\n%s\n%s",
                format_report(kitti_rows, TableFormat::Text).c_str(),
                format_pose_table(ke.pose, kitti_pose_title, false).c_str());
    std::printf("\nAgainst the targets (synthetic test split):\n%s",
                format_targets(targets, TableFormat::Text).c_str());
    std::printf(
        "\n[demo] done in %.0f s. Results: %s/metrics.json, %s/tables.md, %s/panels/, "
        "%s/loss_curves.png\n",
        seconds, a->out.c_str(), a->out.c_str(), a->out.c_str(), a->out.c_str());
    return 0;
  };
}

}  // namespace dd::tools
