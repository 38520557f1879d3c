// ddepth train: a JSON config (defaults: configs/default.json), --set key=value overrides,
// --resume a checkpoint.
#include <cstdio>
#include <memory>

#include "core/error.h"
#include "dynamicdepth/checkpoint.h"
#include "dynamicdepth/trainer.h"
#include "tools/commands.h"

namespace dd::tools {

Command add_train(CLI::App& app) {
  struct Args {
    std::string config, resume;
    std::vector<std::string> set;
    bool quiet = false, profile = false;
  };
  auto a = std::make_shared<Args>();
  app.add_option("--config", a->config, "JSON config (keys of configs/default.json)");
  app.add_option("--set", a->set, "override one key: --set batch_size=2 --set domd=false");
  app.add_option("--resume", a->resume,
                 "continue from a checkpoint with its stored config, in the checkpoint's folder; "
                 "--set may lengthen the schedule (max_steps, epochs), change the log/val/"
                 "checkpoint cadence or move the run to a new out_dir");
  app.add_flag("--quiet", a->quiet, "no progress bar");
  app.add_flag("--profile", a->profile,
               "time every op of the training steps (the first left out) and write "
               "out_dir/profile.md: ms a step, share, GFLOP/s");
  app.footer(
      "Defaults of every key: configs/default.json. Outputs go to out_dir: log.jsonl, "
      "checkpoint.safetensors, loss_curves.png, val_curves.png.");
  return [a]() {
    DD_CHECK(a->resume.empty() || a->config.empty(),
             "train: --resume continues with the checkpoint's stored config; give --set for the "
             "keys a resume may change (e.g. --set max_steps=4000) instead of --config");
    // A resume starts from the stored config; --set may then lengthen the schedule (resume_config
    // refuses any other change, naming the key).
    dynamicdepth::Config config = !a->resume.empty()  ? dynamicdepth::checkpoint_config(a->resume)
                                  : a->config.empty() ? dynamicdepth::Config{}
                                                      : dynamicdepth::load_config(a->config);
    // A resume goes on in the checkpoint's folder (not the stored out_dir, which may be another
    // copy of the run) unless --set out_dir names a new one.
    if (!a->resume.empty()) config.out_dir = dynamicdepth::checkpoint_folder(a->resume);
    dynamicdepth::apply_overrides(config, a->set);
    dynamicdepth::TrainOptions options;
    options.resume = a->resume;
    options.quiet = a->quiet;
    options.profile = a->profile;
    dynamicdepth::Trainer trainer(config, options);
    const dynamicdepth::TrainSummary s = trainer.run();
    std::printf("%s after %lld steps in %.1f s (%.2f samples/s); checkpoint %s\n",
                s.interrupted ? "interrupted" : "done", static_cast<long long>(s.steps), s.seconds,
                s.samples_per_second, s.checkpoint.c_str());
    if (!s.profile.empty()) std::printf("profile of the steps: %s\n", s.profile.c_str());
    if (!s.interrupted) return 0;
    std::printf("continue it with: ddepth train --resume %s\n", s.checkpoint.c_str());
    return 130;  // the shell's status for a program stopped by SIGINT
  };
}

}  // namespace dd::tools
