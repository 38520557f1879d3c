// The training config: defaults, overrides, and refusal of unknown keys and bad values.
#include <catch2/catch.hpp>

#include "core/error.h"
#include "dynamicdepth/config.h"

using namespace dd;
using namespace dd::dynamicdepth;

TEST_CASE("configs/default.json holds exactly the built-in defaults", "[config]") {
  const Config from_file = load_config(std::string(DD_SOURCE_DIR) + "/configs/default.json");
  CHECK(config_to_json(from_file) == config_to_json(Config{}));
}

TEST_CASE("configs/demo_portable.json is the demo's config but for its length", "[config]") {
  // The demo's default without AVX-512 (tools/cmd_demo.cpp): 1800 steps instead of 2600, the
  // learning-rate step at the same place (0.77 of the run); every other key the same.
  const std::string dir = std::string(DD_SOURCE_DIR) + "/configs/";
  Config demo = load_config(dir + "demo.json");
  const Config portable = load_config(dir + "demo_portable.json");
  CHECK(demo.max_steps == 2600);
  CHECK(demo.lr_step_steps == 2000);
  CHECK(portable.max_steps == 1800);
  CHECK(portable.lr_step_steps == 1400);
  demo.max_steps = portable.max_steps;
  demo.lr_step_steps = portable.lr_step_steps;
  CHECK(config_to_json(demo) == config_to_json(portable));
}

TEST_CASE("a config file overrides a subset, --set overrides one key", "[config]") {
  Config c = config_from_json(R"({"batch_size": 2, "domd": false, "lr": 2e-4})", "my.json");
  CHECK(c.batch_size == 2);
  CHECK(!c.domd);
  CHECK(c.lr == 2e-4);
  CHECK(c.num_depth_bins == 96);  // untouched default
  apply_overrides(c, {"width=192", "out_dir=runs/a", "loss_switching=false"});
  CHECK(c.width == 192);
  CHECK(c.out_dir == "runs/a");
  CHECK(!c.loss_switching);
}

TEST_CASE("unknown keys and bad values are refused with the key named", "[config]") {
  CHECK_THROWS_WITH(config_from_json(R"({"batch_szie": 2})", "my.json"),
                    Catch::Contains("my.json: unknown config key 'batch_szie'"));
  CHECK_THROWS_WITH(config_from_json(R"({"batch_size": "four"})", "my.json"),
                    Catch::Contains("my.json: 'batch_size' must be an integer, got \"four\""));
  CHECK_THROWS_WITH(config_from_json(R"({"domd": 1})", "my.json"),
                    Catch::Contains("'domd' must be true or false"));
  // A value out of its range names the file as well as the key.
  CHECK_THROWS_WITH(
      config_from_json(R"({"width": 100})", "my.json"),
      Catch::Contains("my.json: config: 'width' and 'height' must be multiples of 32"));
  CHECK_THROWS_WITH(config_from_json("{oops", "my.json"), Catch::Contains("my.json: bad JSON"));
  CHECK_THROWS_WITH(config_from_json(R"({"encoder_width": 2})", "my.json"),
                    Catch::Contains("'encoder_width' must be in [4, 256], got 2"));
  CHECK_THROWS_WITH(config_from_json(R"({"decoder_width": 0})", "my.json"),
                    Catch::Contains("'decoder_width' must be in [1, 64], got 0"));
  CHECK_THROWS_WITH(config_from_json(R"({"pose_width": 512})", "my.json"),
                    Catch::Contains("'pose_width' must be in [4, 256], got 512"));
  Config c;
  CHECK_THROWS_WITH(apply_overrides(c, {"nope=1"}), Catch::Contains("unknown config key 'nope'"));
  CHECK_THROWS_WITH(apply_overrides(c, {"lr"}), Catch::Contains("expected key=value"));
  CHECK_THROWS_WITH(apply_overrides(c, {"occluded_voxels=max"}),
                    Catch::Contains("'occluded_voxels' must be nearest_visible or feature_max"));
  CHECK_THROWS_WITH(apply_overrides(c, {"conv_precision=fp16"}),
                    Catch::Contains("'conv_precision' must be fp32 or bf16, got 'fp16'"));
  // Each refusal above left c as it was (else the next check would meet the last bad value).
  CHECK(c.occluded_voxels == "nearest_visible");
  CHECK(c.conv_precision == "fp32");
  CHECK_THROWS_WITH(apply_overrides(c, {"matching_mask=paper"}),
                    Catch::Contains("'matching_mask' must be method or manydepth, got 'paper'"));
  CHECK_THROWS_WITH(apply_overrides(c, {"multi_reprojection=some"}),
                    Catch::Contains("'multi_reprojection' must be all, reliable or consistent"));
  CHECK_THROWS_WITH(
      apply_overrides(c, {"multi_reprojection=reliable", "manydepth_consistency=false"}),
      Catch::Contains("needs 'manydepth_consistency'"));
  // per_scale's coarse losses have no pixels for the full-resolution reliable mask (this
  // combination used to fail at the first training step with a shape error instead).
  CHECK_THROWS_WITH(
      apply_overrides(c, {"multi_reprojection=consistent", "photometric_scales=per_scale"}),
      Catch::Contains("'multi_reprojection' consistent needs 'photometric_scales' "
                      "full_resolution"));
  CHECK_THROWS_WITH(apply_overrides(c, {"out_dir="}),
                    Catch::Contains("'out_dir' must name a folder, got an empty string"));
  // Integers are read as what JSON holds: the largest uint64 is a seed, not -1 refused as
  // negative; an integer beyond int64 is refused for a signed key instead of wrapping to -1.
  apply_overrides(c, {"seed=18446744073709551615"});
  CHECK(c.seed == 18446744073709551615ull);
  CHECK_THROWS_WITH(apply_overrides(c, {"seed=-1"}), Catch::Contains("'seed' must be >= 0"));
  CHECK_THROWS_WITH(apply_overrides(c, {"ema_decay=1"}),
                    Catch::Contains("'ema_decay' must be in [0, 1), got 1"));
  CHECK_THROWS_WITH(apply_overrides(c, {"max_steps=18446744073709551615"}),
                    Catch::Contains("'max_steps' is too large, got 18446744073709551615"));
}

TEST_CASE("a resume may not change the length of a cosine schedule", "[config]") {
  Config stored;
  stored.max_steps = 1800;
  apply_overrides(stored, {"lr_schedule=cosine"});
  Config longer = stored;
  apply_overrides(longer, {"max_steps=4000"});
  // Step 1000 of 1800 runs at 1e-5 + 9e-5 * (1 + cos(pi * 1000 / 1800)) / 2 = 4.7e-5, of 4000 at
  // 8.7e-5: the steps left would follow another curve than the run's.
  CHECK_THROWS_WITH(resume_config(stored, longer, "run/checkpoint.safetensors"),
                    Catch::Contains("run/checkpoint.safetensors: the run's cosine learning-rate "
                                    "schedule spans its 1800 max_steps") &&
                        Catch::Contains("a resume with 4000 (20) would change the rate"));
  Config cadence = stored;
  apply_overrides(cadence, {"val_every=100"});
  CHECK(resume_config(stored, cadence, "ck").val_every == 100);
  CHECK_THROWS_WITH(apply_overrides(stored, {"lr_schedule=linear"}),
                    Catch::Contains("'lr_schedule' must be step or cosine, got 'linear'"));
}

TEST_CASE("a resume may not move the switch of a run without joint training", "[config]") {
  Config stored;
  stored.max_steps = 1000;
  apply_overrides(stored, {"joint_training=false"});
  Config longer = stored;
  apply_overrides(longer, {"max_steps=2000"});
  // The switch is at step 500 of 1000 but 1000 of 2000: a checkpoint at step 600, already
  // training the multi-frame net alone, would train the depth prior again for 400 steps.
  CHECK_THROWS_WITH(resume_config(stored, longer, "run/checkpoint.safetensors"),
                    Catch::Contains("run/checkpoint.safetensors: without joint training the run "
                                    "switches from the depth prior to the multi-frame net at "
                                    "half its 1000 max_steps") &&
                        Catch::Contains("a resume with 2000 (20) would move the switch"));
  // With the switch fixed by freeze_after_steps the length may change.
  Config fixed = stored;
  apply_overrides(fixed, {"freeze_after_steps=500"});
  Config fixed_longer = fixed;
  apply_overrides(fixed_longer, {"max_steps=2000"});
  CHECK(resume_config(fixed, fixed_longer, "ck").max_steps == 2000);
  // And a joint run's may (the test below).
}

TEST_CASE("a resume may lengthen the schedule but not change the training", "[config]") {
  Config stored;
  stored.max_steps = 1800;
  Config longer = stored;
  apply_overrides(longer, {"max_steps=4000", "val_every=100", "checkpoint_every=50"});
  const Config c = resume_config(stored, longer, "run/checkpoint.safetensors");
  CHECK(c.max_steps == 4000);
  CHECK(c.val_every == 100);
  CHECK(config_to_json(resume_config(stored, stored, "ck")) == config_to_json(stored));

  Config other = stored;
  apply_overrides(other, {"lr=3e-4"});
  CHECK_THROWS_WITH(resume_config(stored, other, "run/checkpoint.safetensors"),
                    Catch::Contains("run/checkpoint.safetensors: a resumed run keeps the config") &&
                        Catch::Contains("'lr' would change from 0.0001 to 0.0003"));
  // Where the outputs go changes no step: a run may move (the trainer refuses a folder that
  // holds another run). The data may not.
  Config moved = stored;
  apply_overrides(moved, {"out_dir=elsewhere"});
  CHECK(resume_config(stored, moved, "ck").out_dir == "elsewhere");
  Config data = stored;
  apply_overrides(data, {"data_path=elsewhere"});
  CHECK_THROWS_WITH(resume_config(stored, data, "ck"), Catch::Contains("'data_path'"));
}
