// The training loop end to end on a tiny rendered street: losses are finite, a resumed run ends
// with exactly the weights of one that never stopped (also with a step-based lr schedule and
// with a weight average), a NaN stops the step by name, per-scale photometric losses; and two
// steps on Cityscapes' layout.
#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "data/data_test_util.h"
#include "dynamicdepth/checkpoint.h"
#include "dynamicdepth/data/loader.h"
#include "dynamicdepth/evaluate.h"
#include "dynamicdepth/trainer.h"
#include "nn/optim.h"
#include "nn/safetensors.h"
#include "nn/weight_average.h"
#include "street_util.h"

using namespace dd;
using namespace dd::dynamicdepth;
namespace fs = std::filesystem;

namespace {

// 3 sequences (train, val, test) of 6 frames at 96x64, rendered once per test process into a
// folder of its own (removed at exit): ctest -j runs the cases of this file as parallel
// processes, and a shared folder let one process re-render it while another was reading it.
const std::string& tiny_street() {
  static const dd_test::TempDir root;
  static const std::string dir = [] {
    const std::string d = (root.path() / "street").string();
    dd_test::render_street(d, 3, 6, 96, 64, 5);
    return d;
  }();
  return dir;
}

Config tiny_config(const std::string& out_dir) {
  Config c;
  c.data_path = tiny_street();
  c.width = 96;
  c.height = 64;
  c.batch_size = 1;
  c.num_workers = 1;
  c.num_depth_bins = 8;
  c.max_steps = 4;
  c.log_every = 1;
  c.val_every = 1000;
  c.val_samples = 2;
  c.checkpoint_every = 1000;
  c.seed = 3;
  c.out_dir = out_dir;
  return c;
}

// The first batch (c.batch_size samples, augmented as in training) of epoch 0 of c's train split.
data::Batch first_training_batch(const Config& c) {
  data::LoaderOptions lo;
  lo.batch_size = c.batch_size;
  lo.workers = 0;
  data::DataLoader loader(open_dataset(c, "train", true), lo);
  loader.start_epoch(0);
  data::Batch batch;
  REQUIRE(loader.next(batch));
  return batch;
}

// The logged terms of one joint training step of a fresh model (fixed seeds) on `batch`.
std::map<std::string, float> step_terms(const Config& m, const data::Batch& batch) {
  Generator init(1), noise(2);
  DynamicDepthModel model(m, init);
  const StepResult r = model.training_step(batch, Phase::Joint, noise);
  std::map<std::string, float> out;
  for (const auto& [name, t] : r.terms) out[name] = t.item();
  return out;
}

// The "lr" of every line of a run's log.jsonl, in order.
std::vector<double> logged_lrs(const std::string& out_dir) {
  std::vector<double> lrs;
  std::ifstream log(out_dir + "/log.jsonl");
  for (std::string line; std::getline(log, line);) {
    const auto j = nlohmann::json::parse(line);
    if (j.contains("lr")) lrs.push_back(j["lr"].get<double>());
  }
  return lrs;
}

// How many values differ between two models' state dicts of the same names and shapes.
int64_t differing_values(const nn::StateDict& wa, const nn::StateDict& wb) {
  int64_t differing = 0;
  for (const auto& [name, t] : wa) {
    const auto va = t.to_vector(), vb = wb.at(name).to_vector();
    for (size_t i = 0; i < va.size(); ++i) differing += va[i] != vb[i];
  }
  return differing;
}

// The weights at the end of c's run when it stops after 2 steps in `dir` and resumes from there.
nn::StateDict weights_resumed_at_step_2(Config c, const std::string& dir) {
  c.out_dir = dir;
  Trainer(c, TrainOptions{"", 2, true, {}}).run();
  Trainer second(c, TrainOptions{dir + "/checkpoint.safetensors", 0, true, {}});
  second.run();
  return second.model().state_dict();
}

}  // namespace

TEST_CASE("a resumed run ends with the weights of an uninterrupted one", "[trainer]") {
  const std::string a = (fs::temp_directory_path() / "dd_train_a").string();
  const std::string b = (fs::temp_directory_path() / "dd_train_b").string();
  fs::remove_all(a);
  fs::remove_all(b);
  Trainer straight(tiny_config(a), TrainOptions{"", 0, true, {}});
  const TrainSummary sa = straight.run();
  CHECK(sa.steps == 4);

  TrainOptions stop_early{"", 2, true, {}};
  Trainer first(tiny_config(b), stop_early);
  CHECK(first.run().steps == 2);
  Trainer second(tiny_config(b), TrainOptions{b + "/checkpoint.safetensors", 0, true, {}});
  CHECK(second.run().steps == 2);

  const nn::StateDict wa = straight.model().state_dict(), wb = second.model().state_dict();
  REQUIRE(wa.size() == wb.size());
  CHECK(differing_values(wa, wb) == 0);  // bit for bit, bins and BatchNorm statistics included
  CHECK(fs::exists(a + "/log.jsonl"));
  CHECK(fs::exists(a + "/loss_curves.png"));
}

TEST_CASE("init_from starts from the depth bins saved with the weights, not the config's",
          "[trainer]") {
  const dd_test::TempDir first_dir, second_dir;
  Config c = tiny_config(first_dir.path().string());
  c.max_steps = 2;
  Trainer first(c, TrainOptions{"", 0, true, {}});
  first.run();
  const float trained_min = first.model().matching->encoder->min_depth_bin.item();
  const float trained_max = first.model().matching->encoder->max_depth_bin.item();
  // Two updates at momentum 0.99 have moved the bounds off the config's 0.1 and 20.
  REQUIRE(trained_max < 19.9f);
  REQUIRE(trained_min != 0.1f);

  Config d = tiny_config(second_dir.path().string());
  d.init_from = (first_dir.path() / "checkpoint.safetensors").string();
  Trainer second(d, TrainOptions{"", 0, true, {}});
  CHECK(second.model().matching->encoder->min_depth_bin.item() == trained_min);
  CHECK(second.model().matching->encoder->max_depth_bin.item() == trained_max);
}

TEST_CASE("a narrower model trains and its checkpoint rebuilds the same widths", "[trainer]") {
  const dd_test::TempDir dir;
  Config c = tiny_config(dir.path().string());
  c.encoder_width = 8;
  c.decoder_width = 4;
  c.pose_width = 16;
  c.max_steps = 2;
  Trainer trainer(c, TrainOptions{"", 0, true, {}});
  CHECK(trainer.run().steps == 2);
  const std::string ck = (dir.path() / "checkpoint.safetensors").string();
  const Config stored = checkpoint_config(ck);
  CHECK(stored.encoder_width == 8);
  CHECK(stored.decoder_width == 4);
  CHECK(stored.pose_width == 16);
  Generator gen(1);
  DynamicDepthModel rebuilt(stored, gen);
  load_model_weights(ck, rebuilt);
  // ResNet18's stem at width 8: 8 filters; the reduce conv takes 8 features + 8 bins.
  CHECK(rebuilt.prior->encoder->conv1->weight.shape() == Shape{8, 3, 7, 7});
  CHECK(rebuilt.matching->encoder->reduce_conv->weight.shape() == Shape{8, 8 + 8, 3, 3});
  CHECK(rebuilt.pose->encoder->conv1->weight.shape() == Shape{16, 6, 7, 7});
  CHECK(rebuilt.pose->pose->net[1]->weight.shape() == Shape{64, 64, 3, 3});  // 4 x pose_width
  // A model of the default widths refuses these weights, naming a tensor and both shapes.
  DynamicDepthModel wide(tiny_config(dir.path().string()), gen);
  CHECK_THROWS_WITH(load_model_weights(ck, wide),
                    Catch::Contains(ck) && Catch::Contains("but the module expects"));
}

TEST_CASE("a resume that would end before the checkpoint's step is refused", "[trainer]") {
  const dd_test::TempDir dir;
  Config c = tiny_config(dir.path().string());
  c.max_steps = 2;
  Trainer(c, TrainOptions{"", 0, true, {}}).run();
  const std::string ck = (dir.path() / "checkpoint.safetensors").string();
  // Ending at step 2 again is a finished run: no step, no error.
  CHECK(Trainer(c, TrainOptions{ck, 0, true, {}}).run().steps == 0);
  c.max_steps = 1;
  CHECK_THROWS_WITH(
      Trainer(c, TrainOptions{ck, 0, true, {}}),
      Catch::Contains(ck + ": the run is at step 2 but this config ends it at step 1"));
}

TEST_CASE("a resume in place from a copy of an earlier checkpoint is refused untouched",
          "[trainer]") {
  const dd_test::TempDir dir, elsewhere;
  Config c = tiny_config(dir.path().string());
  c.max_steps = 1;
  Trainer(c, TrainOptions{"", 0, true, {}}).run();
  const fs::path own = dir.path() / "checkpoint.safetensors";
  const fs::path copy = dir.path() / "step1.safetensors";
  fs::copy_file(own, copy);
  c.max_steps = 2;
  Trainer(c, TrainOptions{own.string(), 0, true, {}}).run();  // the run goes on to step 2
  const std::string log = dd_test::read_all(dir.path() / "log.jsonl");
  const std::string at_step_2 = dd_test::read_all(own);
  CHECK_THROWS_WITH(Trainer(c, TrainOptions{copy.string(), 0, true, {}}),
                    Catch::Contains(copy.string() +
                                    ": resuming it in its folder would write over "
                                    "the run's own checkpoint " +
                                    own.string()));
  CHECK(dd_test::read_all(dir.path() / "log.jsonl") == log);
  CHECK(dd_test::read_all(own) == at_step_2);
  // Into another folder it resumes.
  c.out_dir = elsewhere.path().string();
  CHECK(Trainer(c, TrainOptions{copy.string(), 0, true, {}}).run().steps == 1);
}

TEST_CASE("a resume with ema_decay from a checkpoint without an average is refused untouched",
          "[trainer]") {
  const dd_test::TempDir dir;
  Config c = tiny_config(dir.path().string());
  c.max_steps = 2;
  Trainer(c, TrainOptions{"", 0, true, {}}).run();
  const std::string ck = (dir.path() / "checkpoint.safetensors").string();
  // What the trainer does on --resume with ema_decay set, and what the model held before: the
  // refusal comes before the model, Adam or the generator are changed.
  Generator init(7), gen(11);
  DynamicDepthModel model(c, init);
  nn::Adam adam(model.named_parameters(), nn::AdamOptions{});
  nn::WeightAverage average(model, 0.9);
  const nn::StateDict before = model.state_dict();
  std::vector<std::vector<float>> values_before;
  for (const auto& [name, t] : before) values_before.push_back(t.to_vector());
  const auto draw_before = Generator(11).engine()();
  CHECK_THROWS_WITH(load_checkpoint(ck, model, adam, gen, &average),
                    Catch::Contains(ck + ": the run keeps a weight average (ema_decay) but the "
                                         "checkpoint holds none"));
  size_t i = 0, changed = 0;
  for (const auto& [name, t] : model.state_dict()) changed += t.to_vector() != values_before[i++];
  CHECK(changed == 0);
  CHECK(gen.engine()() == draw_before);
  // The trainer refuses sooner, since a resume keeps the stored config: load_checkpoint's own
  // check is for a checkpoint whose config has ema_decay but whose tensors lack the average.
  c.ema_decay = 0.9;
  c.max_steps = 4;
  CHECK_THROWS_WITH(Trainer(c, TrainOptions{ck, 0, true, {}}),
                    Catch::Contains(ck + ": a resumed run keeps the config it was trained with, "
                                         "but 'ema_decay' would change from 0.0 to 0.9"));
}

TEST_CASE("lr_step_steps decays the learning rate by optimiser steps, also across a resume",
          "[trainer]") {
  const std::string a = (fs::temp_directory_path() / "dd_train_lr_a").string();
  const std::string b = (fs::temp_directory_path() / "dd_train_lr_b").string();
  fs::remove_all(a);
  fs::remove_all(b);
  Config c = tiny_config(a);
  c.lr = 1e-4;
  c.lr_step_steps = 3;
  c.lr_gamma = 0.5;
  Trainer straight(c, TrainOptions{"", 0, true, {}});
  straight.run();
  // Steps 0, 1, 2 run at 1e-4 and step 3 at 0.5e-4; the log line of step k + 1 shows step k's lr.
  const std::vector<double> lrs = logged_lrs(a);
  REQUIRE(lrs.size() == 4);
  CHECK(lrs[0] == Approx(1e-4));
  CHECK(lrs[2] == Approx(1e-4));
  CHECK(lrs[3] == Approx(0.5e-4));

  CHECK(differing_values(straight.model().state_dict(), weights_resumed_at_step_2(c, b)) == 0);
}

TEST_CASE("lr_schedule cosine anneals by optimiser steps, also across a resume", "[trainer]") {
  const std::string a = (fs::temp_directory_path() / "dd_train_cosine_a").string();
  const std::string b = (fs::temp_directory_path() / "dd_train_cosine_b").string();
  fs::remove_all(a);
  fs::remove_all(b);
  Config c = tiny_config(a);
  c.lr = 1e-4;
  c.lr_schedule = "cosine";
  c.lr_gamma = 0.1;
  Trainer straight(c, TrainOptions{"", 0, true, {}});
  straight.run();
  // Four steps from 1e-4 towards 1e-5: step k at 1e-5 + 9e-5 * (1 + cos(pi k / 4)) / 2, i.e.
  // 1e-4, 1e-5 + 4.5e-5 * (1 + 1 / sqrt(2)) = 8.68e-5, 5.5e-5, 2.32e-5; the log line of step
  // k + 1 shows step k's lr.
  const std::vector<double> lrs = logged_lrs(a);
  REQUIRE(lrs.size() == 4);
  CHECK(lrs[0] == Approx(1e-4));
  CHECK(lrs[1] == Approx(1e-5 + 4.5e-5 * (1 + 1 / std::sqrt(2.0))));
  CHECK(lrs[2] == Approx(5.5e-5));
  CHECK(lrs[3] == Approx(1e-5 + 4.5e-5 * (1 - 1 / std::sqrt(2.0))));

  CHECK(differing_values(straight.model().state_dict(), weights_resumed_at_step_2(c, b)) == 0);

  c.lr_step_steps = 3;
  CHECK_THROWS_WITH(validate(c), Catch::Contains("'lr_step_steps' is 3, but the cosine schedule"));
}

TEST_CASE("trainer ramps the learning rate over lr_warmup_steps, then follows the schedule",
          "[trainer]") {
  const std::string a = (fs::temp_directory_path() / "dd_train_warmup").string();
  fs::remove_all(a);
  Config c = tiny_config(a);
  c.lr = 1e-4;
  c.lr_warmup_steps = 2;
  c.lr_step_steps = 3;
  c.lr_gamma = 0.5;
  Trainer(c, TrainOptions{"", 0, true, {}}).run();
  // Steps 0 and 1 at 1/2 and 2/2 of 1e-4, step 2 at 1e-4, step 3 at the StepLR's 0.5e-4; the log
  // line of step k + 1 shows step k's lr.
  const std::vector<double> lrs = logged_lrs(a);
  REQUIRE(lrs.size() == 4);
  CHECK(lrs[0] == Approx(0.5e-4));
  CHECK(lrs[1] == Approx(1e-4));
  CHECK(lrs[2] == Approx(1e-4));
  CHECK(lrs[3] == Approx(0.5e-4));
}

TEST_CASE("the warm-up also ramps the per-epoch schedule across the end of an epoch", "[trainer]") {
  const std::string a = (fs::temp_directory_path() / "dd_train_warmup_epochs").string();
  fs::remove_all(a);
  Config c = tiny_config(a);
  c.lr = 1e-4;
  c.lr_step_steps = 0;  // StepLR by epochs: halve after every epoch
  c.lr_step_epochs = 1;
  c.lr_gamma = 0.5;
  data::LoaderOptions lo;
  lo.batch_size = c.batch_size;
  lo.workers = 0;
  const int64_t per_epoch =
      data::DataLoader(open_dataset(c, "train", true), lo).batches_per_epoch();
  REQUIRE(per_epoch >= 2);
  // The ramp ends one step into the second epoch, and the run one step later.
  c.lr_warmup_steps = per_epoch + 1;
  c.max_steps = per_epoch + 2;
  Trainer(c, TrainOptions{"", 0, true, {}}).run();
  // Step k runs at 1e-4 * 0.5^epoch * min(1, (k + 1) / warm-up): the ramp's factor over the rate
  // of the step's epoch (4 training targets a step each: 1/5 .. 4/5 of 1e-4 in epoch 0, then
  // 5/5 and 1 of 0.5e-4). The log line of step k + 1 shows step k's lr and epoch.
  std::ifstream log(a + "/log.jsonl");
  int64_t k = 0;
  for (std::string line; std::getline(log, line);) {
    const auto j = nlohmann::json::parse(line);
    if (!j.contains("lr")) continue;
    const int64_t epoch = j["epoch"].get<int64_t>();
    CHECK(epoch == k / per_epoch);
    const double ramp = std::min(1.0, double(k + 1) / double(c.lr_warmup_steps));
    INFO("step " << k);
    CHECK(j["lr"].get<double>() == Approx(1e-4 * std::pow(0.5, double(epoch)) * ramp));
    ++k;
  }
  CHECK(k == c.max_steps);
}

TEST_CASE("the trainer runs on Cityscapes' published layout", "[trainer]") {
  // One snippet per split, frames 18..20 at Cityscapes' own 2048x1024 (the loader insists on it),
  // the camera file for frame 19 only, as Cityscapes ships them; no masks, so no DOMD.
  dd_test::TempDir root;
  for (const char* split : {"train", "val"}) {
    for (int k = 18; k <= 20; ++k) {
      char name[96];
      std::snprintf(name, sizeof name, "aachen_000000_%06d_leftImg8bit.png", k);
      dd_test::write_png(root.path() / "leftImg8bit_sequence" / split / "aachen" / name,
                         dd_test::pattern_bgr(2048, 1024, k));
    }
    dd_test::write_text(
        root.path() / "camera" / split / "aachen" / "aachen_000000_000019_camera.json",
        R"({"extrinsic": {"baseline": 0.209313}, )"
        R"("intrinsic": {"fx": 2262.52, "fy": 2265.30, "u0": 1096.98, "v0": 513.137}})");
  }
  // Validation (offsets -1, 0: targets 19 and 20) reads ground truth: a constant disparity of
  // 20 px (Cityscapes stores 256 d + 1).
  for (int k = 19; k <= 20; ++k) {
    char name[96];
    std::snprintf(name, sizeof name, "aachen_000000_%06d_disparity.png", k);
    dd_test::write_png(root.path() / "disparity/val/aachen" / name,
                       cv::Mat(1024, 2048, CV_16UC1, cv::Scalar(256 * 20 + 1)));
  }
  Config c = tiny_config((root.path() / "out").string());
  c.dataset = "cityscapes";
  c.data_path = root.str();
  c.width = 128;
  c.height = 64;
  c.max_steps = 2;
  c.val_every = 2;  // and validate once, on the val snippet
  c.val_samples = 1;
  Trainer trainer(c, TrainOptions{"", 0, true, {}});
  const TrainSummary s = trainer.run();
  CHECK(s.steps == 2);
  // Every logged term of both steps is finite (check_finite would have thrown otherwise) and the
  // photometric terms are those of real images: strictly between 0 and 1.
  std::ifstream log(c.out_dir + "/log.jsonl");
  int lines = 0, validations = 0;
  for (std::string line; std::getline(log, line);) {
    const auto j = nlohmann::json::parse(line);
    if (j.contains("val")) {
      // Against a constant true depth any median-scaled prediction is finite and below 10.
      const double abs_rel = j["val"]["abs_rel"].get<double>();
      CHECK(abs_rel >= 0);
      CHECK(abs_rel < 10);
      // Cityscapes has no poses: no pose row beside the depth's.
      CHECK_FALSE(j.contains("val_pose"));
      ++validations;
      continue;
    }
    ++lines;
    const double prior = j["loss"]["prior/reprojection"].get<double>();
    const double multi = j["loss"]["multi/reprojection"].get<double>();
    CHECK(prior > 0);
    CHECK(prior < 1);
    CHECK(multi > 0);
    CHECK(multi < 1);
  }
  CHECK(lines == 2);
  CHECK(validations == 1);
  CHECK(fs::exists(c.out_dir + "/checkpoint.safetensors"));
}

TEST_CASE("a NaN in the inputs stops the step with the term named", "[trainer]") {
  Config c = tiny_config("unused");
  data::Batch batch = first_training_batch(c);
  batch.frames.data()[5] = std::nanf("");
  Generator gen(1);
  DynamicDepthModel model(c, gen);
  StepResult r = model.training_step(batch, Phase::Joint, gen);
  bool found_nan = false;
  for (const auto& [name, t] : r.terms) {
    if (std::isnan(t.item())) {
      found_nan = true;
      CHECK_THROWS_WITH(check_finite("loss term '" + name + "'", t.item(), 7),
                        Catch::Contains("training step 7: loss term '" + name + "' is NaN"));
      break;
    }
  }
  CHECK(found_nan);
}

TEST_CASE("photometric_scales per_scale changes the coarse scales' loss and not scale 0's",
          "[trainer]") {
  // Scale 0 is computed the same way in both modes (full resolution, K of level 0), so the logged
  // scale-0 reprojection terms must agree to the bit; scales 1-3 differ (their images, depths and
  // K are those of their own level), so the per-net totals must not.
  Config c = tiny_config("unused");
  c.batch_size = 2;
  const data::Batch batch = first_training_batch(c);
  auto terms = [&](const std::string& mode) {
    Config m = c;
    m.photometric_scales = mode;
    return step_terms(m, batch);
  };
  const auto full = terms("full_resolution"), per = terms("per_scale");
  for (const auto& [name, v] : per) CHECK(std::isfinite(v));
  CHECK(per.at("prior/reprojection") == full.at("prior/reprojection"));
  CHECK(per.at("multi/reprojection") == full.at("multi/reprojection"));
  CHECK(per.at("prior/total") != full.at("prior/total"));
  CHECK(per.at("multi/total") != full.at("multi/total"));
}

TEST_CASE("the two consistency terms are logged apart and the coarse scales are checked",
          "[trainer]") {
  // multi/consistency is L_c (Eq. 6) plus ManyDepth's term at scale 0; each is logged under its
  // own name too, and each switch removes its own. Scales 1-3 are not logged but are checked
  // for NaN under names that say their scale: 3 nets' worth of reprojection, consistency (multi
  // only) and smoothness.
  Config c = tiny_config("unused");
  c.batch_size = 2;
  const data::Batch batch = first_training_batch(c);
  const auto both = step_terms(c, batch);
  CHECK(both.at("multi/consistency") ==
        Approx(both.at("multi/cycle") + both.at("multi/manydepth_consistency")).epsilon(1e-6));
  Config no_cycle = c;
  no_cycle.cycle_consistency = false;
  const auto only_manydepth = step_terms(no_cycle, batch);
  CHECK(only_manydepth.count("multi/cycle") == 0);
  CHECK(only_manydepth.at("multi/consistency") == only_manydepth.at("multi/manydepth_consistency"));

  Generator init(1), noise(2);
  DynamicDepthModel model(c, init);
  const StepResult r = model.training_step(batch, Phase::Joint, noise);
  std::vector<std::string> names;
  for (const auto& [name, t] : r.coarse_terms) {
    names.push_back(name);
    CHECK(std::isfinite(t.item()));
  }
  CHECK(names.size() == 3 * (3 + 2));  // scales 1-3: multi 3 terms, prior 2
  CHECK(std::find(names.begin(), names.end(), "multi/consistency (scale 3)") != names.end());
  CHECK(std::find(names.begin(), names.end(), "prior/reprojection (scale 1)") != names.end());
}

TEST_CASE("multi_reprojection reliable drops D_t's photometric loss on augmented samples",
          "[trainer]") {
  // Both samples of the batch get the zero-pose augmentation, so ManyDepth's reliable mask is 0
  // everywhere: with "reliable" D_t's photometric term has an empty denominator and is exactly 0
  // (ManyDepth trains such samples by the consistency term alone); with "all" it is the usual
  // positive photometric error, and "consistent" keeps augmented samples whole, so it equals
  // "all" to the bit. The depth prior's terms and the consistency term do not depend on the
  // option.
  Config c = tiny_config("unused");
  c.batch_size = 2;
  data::Batch batch = first_training_batch(c);
  batch.zero_pose = Tensor::ones({2});
  auto terms = [&](const std::string& pixels, bool switching) {
    Config m = c;
    m.multi_reprojection = pixels;
    m.loss_switching = switching;
    return step_terms(m, batch);
  };
  for (const bool switching : {true, false}) {
    const auto reliable = terms("reliable", switching), all = terms("all", switching),
               consistent = terms("consistent", switching);
    CHECK(reliable.at("multi/reprojection") == 0.f);
    CHECK(all.at("multi/reprojection") > 0.01f);
    CHECK(consistent.at("multi/reprojection") == all.at("multi/reprojection"));
    CHECK(reliable.at("multi/consistency") == all.at("multi/consistency"));
    CHECK(reliable.at("multi/consistency") > 0.f);
    CHECK(reliable.at("prior/reprojection") == all.at("prior/reprojection"));
    CHECK(reliable.at("prior/total") == all.at("prior/total"));
  }
}

TEST_CASE("off_image_masking changes the photometric terms only", "[trainer]") {
  // The mask enters the photometric minimum (prior) and Eq. S1 (multi-frame) and nothing else: the
  // smoothness and consistency terms of one step are the same to the bit with it on and off, the
  // photometric ones differ, and every term stays finite. (Which pixels it drops is checked in
  // test_losses.cpp.) An untrained net's poses move a pixel by well under one at depth 0.2, so
  // nothing would fall off the image; at depth 0.002 the same poses move the edges off it.
  Config c = tiny_config("unused");
  c.batch_size = 2;
  c.min_depth = 0.001;
  c.min_depth_bin = 0.001;
  c.initial_depth = 0.002;
  const data::Batch batch = first_training_batch(c);
  Config on = c;
  on.off_image_masking = true;
  const auto with = step_terms(on, batch), without = step_terms(c, batch);
  REQUIRE(with.size() == without.size());
  for (const auto& [name, value] : with) {
    INFO(name);
    CHECK(std::isfinite(value));
    if (name.find("reprojection") == std::string::npos && name.find("total") == std::string::npos)
      CHECK(value == without.at(name));
  }
  CHECK(with.at("multi/reprojection") > 0.f);
  CHECK(with.at("prior/reprojection") > 0.f);
  CHECK(with.at("prior/reprojection") != without.at("prior/reprojection"));
  CHECK(with.at("multi/reprojection") != without.at("multi/reprojection"));
}

TEST_CASE("consistency_on_dynamic adds the dynamic pixels to ManyDepth's term only", "[trainer]") {
  // S_t enters the mask of ManyDepth's consistency term and nothing else: every other term of one
  // step is the same to the bit with the key on and off, and that term (a mean over all pixels of
  // |D_t - D^pr| where unreliable) can only grow when pixels join the unreliable ones.
  Config c = tiny_config("unused");
  c.batch_size = 2;
  const data::Batch batch = first_training_batch(c);
  REQUIRE(sum(batch.masks).item() > 0.f);
  Config on = c;
  on.consistency_on_dynamic = true;
  const auto with = step_terms(on, batch), without = step_terms(c, batch);
  REQUIRE(with.size() == without.size());
  for (const auto& [name, value] : with) {
    INFO(name);
    CHECK(std::isfinite(value));
    const bool depends =
        name.find("consistency") != std::string::npos || name == "multi/total" || name == "total";
    if (!depends) CHECK(value == without.at(name));
  }
  CHECK(with.at("multi/manydepth_consistency") > without.at("multi/manydepth_consistency"));
}

TEST_CASE("split_file with {split} gives KITTI a frame list per split", "[trainer]") {
  // KITTI has no split folders: the name of a split reaches its frames only through "{split}".
  Config c;
  c.dataset = "kitti";
  c.split_file = "splits/eigen_zhou/{split}_files.txt";
  CHECK(split_list(c, "train") == "splits/eigen_zhou/train_files.txt");
  CHECK(split_list(c, "val") == "splits/eigen_zhou/val_files.txt");
  CHECK_FALSE(kitti_split_ignored(c));
  c.split_file = "{split}/{split}.txt";  // every occurrence
  CHECK(split_list(c, "test") == "test/test.txt");
  c.split_file = "splits/eigen/test_files.txt";  // one list for every split: said by train, eval
  CHECK(split_list(c, "val") == "splits/eigen/test_files.txt");
  CHECK(kitti_split_ignored(c));
  c.split_file = "";
  CHECK(kitti_split_ignored(c));
  c.dataset = "cityscapes";  // its splits are folders
  CHECK_FALSE(kitti_split_ignored(c));
}

TEST_CASE("with ema_decay the weight average resumes exactly and validation reads it",
          "[trainer]") {
  const dd_test::TempDir a, b;
  Config ca = tiny_config(a.path().string()), cb = tiny_config(b.path().string());
  ca.ema_decay = cb.ema_decay = 0.9;
  ca.val_every = cb.val_every = 4;
  double validated = -1;
  TrainOptions straight_options{"", 0, true, {}};
  straight_options.on_validation = [&](int64_t, double abs_rel) { validated = abs_rel; };
  Trainer straight(ca, straight_options);
  CHECK(straight.run().steps == 4);
  Trainer first(cb, TrainOptions{"", 2, true, {}});
  CHECK(first.run().steps == 2);
  const std::string ck_b = (b.path() / "checkpoint.safetensors").string();
  Trainer second(cb, TrainOptions{ck_b, 0, true, {}});
  CHECK(second.run().steps == 2);

  // The averages of the two runs, bit for bit (the update count included), and not the weights.
  const std::string ck_a = (a.path() / "checkpoint.safetensors").string();
  const nn::StateDict all_a = nn::load_safetensors(ck_a), all_b = nn::load_safetensors(ck_b);
  int64_t averaged = 0, differing = 0, away_from_live = 0;
  for (const auto& [name, t] : all_a) {
    if (name.rfind("ema.", 0) != 0) continue;
    averaged++;
    const auto va = t.to_vector(), vb = all_b.at(name).to_vector();
    for (size_t i = 0; i < va.size(); ++i) differing += va[i] != vb[i];
    if (name == "ema.num_updates") {
      CHECK(va[0] == 4.f);
      continue;
    }
    const auto live = all_a.at("model." + name.substr(4)).to_vector();
    for (size_t i = 0; i < va.size(); ++i) away_from_live += va[i] != live[i];
  }
  CHECK(averaged == int64_t(straight.model().state_dict().size()) + 1);
  CHECK(differing == 0);
  CHECK(away_from_live > 0);

  // Validation at step 4 scored the average: the same number from a model given the average.
  Generator gen(0);
  DynamicDepthModel final_model(ca, gen), live_model(ca, gen);
  CHECK(load_model_weights(ck_a, final_model));
  CHECK_FALSE(load_model_weights(ck_a, live_model, WeightChoice::Live));
  const auto val_set = open_dataset(ca, ca.val_split, false);
  const auto score = [&](DynamicDepthModel& m) {
    return evaluate_model(m, *val_set, eval_protocol(ca.dataset), ca.val_samples, ca.batch_size)
        .final_depth.all.abs_rel;
  };
  CHECK(validated == score(final_model));
  CHECK(validated != score(live_model));
  // The trained weights were given back after validation: the live model is the trainer's own.
  const nn::StateDict mine = straight.model().state_dict(), loaded = live_model.state_dict();
  int64_t not_given_back = 0;
  for (const auto& [name, t] : mine) not_given_back += t.to_vector() != loaded.at(name).to_vector();
  CHECK(not_given_back == 0);
}
