// ddepth eval: the seven metrics of D_t, D^pr and the constant baseline on a split, printed in
// the layout of the paper's Tables 1 and 2 and written as JSON and markdown.
#include <cstdio>
#include <filesystem>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "core/error.h"
#include "core/file_io.h"
#include "dynamicdepth/breakdown.h"
#include "dynamicdepth/checkpoint.h"
#include "dynamicdepth/eval_panels.h"
#include "dynamicdepth/evaluate.h"
#include "dynamicdepth/report.h"
#include "dynamicdepth/trainer.h"
#include "tools/commands.h"

namespace dd::tools {
namespace {

// Which pixels the dynamic-object rows (Table 2) are over. A run trained with mask_dir keeps it
// in its checkpoint's config, so its evaluation uses those masks too unless told otherwise; say
// so, since a run trained on the moving instances alone would otherwise be compared, unnoticed,
// over other pixels than a run on the semantic classes.
std::string dynamic_masks_source(const dynamicdepth::Config& c) {
  if (!c.mask_dir.empty()) return "mask_dir " + c.mask_dir;
  return c.dataset == "synth" ? "semantic classes" : "none";
}

}  // namespace

Command add_eval(CLI::App& app) {
  struct Args {
    std::string checkpoint, out = "outputs/eval", split = "test", protocol = "auto",
                            weights = "final";
    std::vector<std::string> set;
    int64_t max_samples = 1000000;
    int panels = 4;
    bool breakdown = false, by_column = false;
  };
  auto a = std::make_shared<Args>();
  app.add_option("--checkpoint", a->checkpoint, "a training checkpoint (its config is used)")
      ->required();
  app.add_option("--set", a->set, "override a config key (dataset, data_path, ...)");
  app.add_option("--split", a->split, "the split to evaluate")->capture_default_str();
  app.add_option("--weights", a->weights,
                 "final (the weight average when the run kept one, ema_decay) or live (the "
                 "trained weights themselves)")
      ->capture_default_str()
      ->check(CLI::IsMember({"final", "live"}));
  app.add_option("--protocol", a->protocol,
                 "crop and depth cap: auto (by data set), kitti (Garg crop), cityscapes, none")
      ->capture_default_str()
      ->check(CLI::IsMember({"auto", "kitti", "cityscapes", "none"}));
  app.add_option("--max-samples", a->max_samples, "evaluate at most this many samples")
      ->capture_default_str()
      ->check(at_least(1));
  app.add_flag("--breakdown", a->breakdown,
               "also Abs Rel by true-depth range, by band of image columns (left 30 %, middle, "
               "right 30 %) and static / dynamic pixels, the dynamic ones split into "
               "moving and still on synthetic data (breakdown.json)");
  app.add_flag("--by-column", a->by_column,
               "with --breakdown: the same rows within each band of columns (left 30 %, middle "
               "40 %, right 30 %), each image still median-scaled over all its pixels");
  app.add_option("--panels", a->panels,
                 "pictures of the first N samples in OUT/panels (I_{t-1}, I^d_{t-1}, D^pr, D_t "
                 "and the error map)")
      ->capture_default_str()
      ->check(at_least(0));
  app.add_option("--out", a->out, "folder for metrics.json, tables.md and panels/")
      ->capture_default_str();
  return [a]() {
    DD_CHECK(!a->by_column || a->breakdown, "eval: --by-column needs --breakdown");
    dynamicdepth::Config config = dynamicdepth::checkpoint_config(a->checkpoint);
    dynamicdepth::apply_overrides(config, a->set);
    Generator gen(config.seed);
    dynamicdepth::DynamicDepthModel model(config, gen);
    const bool averaged =
        dynamicdepth::load_model_weights(a->checkpoint, model,
                                         a->weights == "live" ? dynamicdepth::WeightChoice::Live
                                                              : dynamicdepth::WeightChoice::Final);
    if (averaged)
      std::printf(
          "eval: the run's weight average (ema_decay %g; --weights live for the trained "
          "weights)\n",
          config.ema_decay);
    const auto dataset = dynamicdepth::open_dataset(config, a->split, false);
    // What the split read, in words: the synthetic split, the frame list, or every frame.
    std::string frames = config.dataset == "synth" ? config.data_path + " split " + a->split
                                                   : dynamicdepth::split_list(config, a->split);
    if (frames.empty()) frames = "every frame under " + config.data_path;
    if (dynamicdepth::kitti_split_ignored(config)) {
      std::printf(
          "eval: KITTI has no split folders and split_file has no {split}, so --split %s "
          "selects nothing: evaluating %s\n",
          a->split.c_str(), frames.c_str());
    }
    const dynamicdepth::EvalOptions eo =
        dynamicdepth::eval_protocol(a->protocol == "auto" ? config.dataset : a->protocol);
    // Optional: where the error is (breakdown.h), from the same predictions as the tables.
    dynamicdepth::ModelBreakdown breakdown(eo);
    std::vector<dynamicdepth::ModelBreakdown> bands =
        a->by_column ? dynamicdepth::column_band_breakdowns(eo)
                     : std::vector<dynamicdepth::ModelBreakdown>{};
    make_folder(a->out);
    if (a->panels > 0) make_folder(a->out + "/panels");
    const auto panels = dynamicdepth::panel_writer(a->out + "/panels", a->split, a->panels, eo);
    const auto on_batch = [&](const data::Batch& batch, const dynamicdepth::Prediction& p) {
      panels(batch, p);
      if (!a->breakdown) return;
      breakdown.add_batch(batch, p.depth, p.depth_prior);
      for (auto& band : bands) band.add_batch(batch, p.depth, p.depth_prior);
    };
    const dynamicdepth::ModelEvaluation e = dynamicdepth::evaluate_model(
        model, *dataset, eo, a->max_samples, config.batch_size, true, on_batch);
    // An all-zero table would read as a perfect score.
    DD_CHECK(e.final_depth.images > 0, "eval: none of the ", e.samples, " samples of ", frames,
             " has a valid ground-truth pixel; nothing to score");
    const auto rows = dynamicdepth::standard_rows(e.final_depth, e.prior, e.baseline);
    std::string text = dynamicdepth::format_report(rows, dynamicdepth::TableFormat::Text);
    std::string markdown = dynamicdepth::format_report(rows, dynamicdepth::TableFormat::Markdown);
    if (e.pose.pairs > 0) {
      const std::string title = "The pose net's T_{t->t-1} against the ground truth";
      text += "\n" + dynamicdepth::format_pose_table(e.pose, title, false);
      markdown += "\n" + dynamicdepth::format_pose_table(e.pose, title, true);
    }
    if (a->breakdown) {
      std::vector<dynamicdepth::NamedBreakdown> sets = breakdown.sets();
      text += "\n" + breakdown.tables(dynamicdepth::TableFormat::Text);
      markdown += "\n" + breakdown.tables(dynamicdepth::TableFormat::Markdown);
      for (const auto& band : bands) {
        text += "\n" + band.tables(dynamicdepth::TableFormat::Text);
        markdown += "\n" + band.tables(dynamicdepth::TableFormat::Markdown);
        for (auto& set : band.sets()) sets.push_back(std::move(set));
      }
      write_file_atomic(a->out + "/breakdown.json", dynamicdepth::breakdown_json(sets));
    }
    const std::string masks = dynamic_masks_source(config);
    if (!config.mask_dir.empty()) {
      const std::string line =
          "Dynamic objects are the masks of " + masks +
          (config.dataset == "synth" ? " (--set mask_dir= evaluates on the semantic classes)"
                                     : "") +
          "\n";
      text += "\n" + line;
      markdown += "\n" + line;
    }
    std::printf("%s", text.c_str());
    // The rows (report.h's layout), and what produced them.
    nlohmann::ordered_json j = nlohmann::ordered_json::parse(dynamicdepth::report_json(rows));
    if (e.pose.pairs > 0)
      j["pose"] = nlohmann::ordered_json::parse(dynamicdepth::pose_json(e.pose));
    j["dynamic_masks"] = masks;
    j["checkpoint"] = a->checkpoint;
    j["weights"] = averaged ? "weight average" : "trained";
    j["split"] = a->split;
    j["frames"] = frames;
    j["protocol"] = a->protocol == "auto" ? config.dataset + " (auto)" : a->protocol;
    j["max_samples"] = a->max_samples;
    j["config"] = nlohmann::ordered_json::parse(dynamicdepth::config_to_json(config));
    write_file_atomic(a->out + "/metrics.json", j.dump(2) + "\n");
    write_file_atomic(a->out + "/tables.md", markdown);
    std::printf("%lld samples in %.1f s; results in %s/metrics.json, tables.md and panels/\n",
                static_cast<long long>(e.samples), e.seconds, a->out.c_str());
    return 0;
  };
}

}  // namespace dd::tools
