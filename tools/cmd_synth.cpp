// ddepth synth: renders the synthetic street (dynamicdepth/synth) with a progress bar.
#include <cstdio>
#include <memory>

#include "core/progress.h"
#include "dynamicdepth/synth/synth.h"
#include "tools/commands.h"

namespace dd::tools {

Command add_synth(CLI::App& app) {
  auto opt = std::make_shared<synth::SynthOptions>();
  auto size =
      std::make_shared<std::string>(std::to_string(opt->width) + "x" + std::to_string(opt->height));
  auto quiet = std::make_shared<bool>(false);
  app.add_option("--out", opt->out_dir, "output folder")->capture_default_str();
  app.add_option("--sequences", opt->sequences, "number of sequences")
      ->capture_default_str()
      ->check(at_least(1));
  app.add_option("--frames", opt->frames, "frames per sequence")
      ->capture_default_str()
      ->check(at_least(1));
  app.add_option("--size", *size, "image size WxH")->capture_default_str();
  app.add_option("--seed", opt->seed, "random seed (same seed, same bytes)")
      ->capture_default_str()
      // A uint64, which CLI11 would take -1 into as 2^64 - 1.
      ->check(CLI::Validator(
          [](std::string& v) {
            return v.find('-') == std::string::npos ? std::string() : "must be >= 0, got " + v;
          },
          "NONNEGATIVE"));
  app.add_option("--supersample", opt->supersample, "n x n colour samples per edge pixel")
      ->capture_default_str()
      ->check(at_least(1));
  app.add_flag("--quiet", *quiet, "no progress bar");
  return [opt, size, quiet]() {
    int w = 0, h = 0;
    char rest = 0;  // anything after WxH ("416x128junk") is refused
    if (std::sscanf(size->c_str(), "%dx%d%c", &w, &h, &rest) != 2 || w <= 0 || h <= 0) {
      std::fprintf(stderr, "ddepth synth: --size must be WxH, e.g. 416x128, got %s\n",
                   size->c_str());
      return 2;
    }
    opt->width = w;
    opt->height = h;
    std::unique_ptr<ProgressBar> bar;
    if (!*quiet)
      bar = std::make_unique<ProgressBar>("synth", int64_t(opt->sequences) * opt->frames, "frame");
    const synth::RenderSummary s = synth::render_dataset(*opt, [&](int64_t done, int64_t) {
      if (bar) bar->update(done);
    });
    if (bar) bar->finish();
    std::printf("rendered %lld frames in %.1f s (%.1f frames/s) into %s\n",
                static_cast<long long>(s.frames), s.seconds, s.frames_per_second,
                opt->out_dir.c_str());
    return 0;
  };
}

}  // namespace dd::tools
