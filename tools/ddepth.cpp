// ddepth: the command line of the project.
//   ddepth synth   render the synthetic street data set
//   ddepth train   train DynamicDepth from a JSON config
//   ddepth eval    the seven metrics on a test split (Tables 1 and 2)
//   ddepth infer   depth for an image pair, a folder of frames or a video
//   ddepth --version   the kernels' instruction set (AVX-512, AVX2 + FMA or generic) and bf16
// `ddepth <command> --help` lists each command's options with their defaults.
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <map>
#include <string>

#include "core/error.h"
#include "core/kernels/simd.h"
#include "core/ops.h"
#include "tools/commands.h"

namespace {

// OpenMP threads that wait for work by spinning steal the core from whatever else runs (the data
// loader's workers, another process): measured here under load, a training step ran 3x slower
// with GOMP's default active waiting than with passive. libgomp reads OMP_WAIT_POLICY when it is
// loaded, before main, so the program re-executes itself once with the variable set (unless the
// user chose a policy).
void ensure_passive_wait_policy(char** argv) {
  if (std::getenv("OMP_WAIT_POLICY") != nullptr) return;
  setenv("OMP_WAIT_POLICY", "passive", 1);
  execv("/proc/self/exe", argv);
  // execv failed (no /proc): carry on with the default policy.
}

// What --version says: the kernels' instruction set and whether bf16 convolutions can run, the
// two things that decide which of docs/BENCHMARKS.md's figures apply to this build.
std::string build_description() {
  std::string bf16 = "bf16 convolutions available";
  try {
    dd::require_conv_precision(dd::ConvPrecision::bf16);
  } catch (const dd::Error& e) {
    bf16 = e.what();
  }
#if defined(__clang__)
  const char* compiler = "clang " __clang_version__;
#else
  const char* compiler = "GCC " __VERSION__;
#endif
  return std::string("ddepth, DynamicDepth on a CPU engine of its own\nkernels: ") +
         dd::simd::instruction_set() + "\n" + bf16 + "\ncompiler: " + compiler;
}

}  // namespace

int main(int argc, char** argv) {
  ensure_passive_wait_policy(argv);
  // Line by line even into a file or a pipe, so that a log shows each stage as it starts, in
  // order with the progress lines on stderr.
  std::setvbuf(stdout, nullptr, _IOLBF, 0);
  CLI::App app{"ddepth: DynamicDepth (ECCV 2022) on a CPU engine of its own"};
  app.require_subcommand(1);
  app.set_version_flag("--version", build_description());
  std::map<CLI::App*, dd::tools::Command> commands;
  auto add = [&](const char* name, const char* help, dd::tools::Command (*make)(CLI::App&)) {
    CLI::App* sub = app.add_subcommand(name, help);
    commands[sub] = make(*sub);
  };
  add("synth", "render the synthetic street data set", dd::tools::add_synth);
  add("train", "train DynamicDepth", dd::tools::add_train);
  add("eval", "evaluate a checkpoint on a test split", dd::tools::add_eval);
  add("infer", "depth for an image pair, a folder or a video", dd::tools::add_infer);
  add("demo", "the main job: render, train, evaluate, fit KITTI", dd::tools::add_demo);
  CLI11_PARSE(app, argc, argv);
  try {
    for (auto& [sub, run] : commands) {
      if (sub->parsed()) return run();
    }
  } catch (const dd::Error& e) {
    std::fprintf(stderr, "ddepth: %s\n", e.what());
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "ddepth: unexpected error: %s\n", e.what());
    return 1;
  }
  return 2;
}
