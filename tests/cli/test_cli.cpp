// The ddepth program end to end: each case runs the real binary (DD_DDEPTH) on a tiny rendered
// street (5 sequences x 5 frames at 128x64: 3 train, 1 val, 1 test, about half a second) and
// checks what it writes and what it says, including how it refuses bad input.
#include <catch2/catch.hpp>

#include <sys/wait.h>  // WIFEXITED, WEXITSTATUS of pclose

#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>
#include <string>
#include <utility>
#include <vector>

#include "data/data_test_util.h"

#ifndef DD_DDEPTH
#error "DD_DDEPTH must name the ddepth binary"
#endif

namespace {

namespace fs = std::filesystem;
using dd_test::TempDir;

struct Run {
  int status = -1;     // the program's exit code
  std::string output;  // stdout and stderr together
};

// Runs `ddepth ARGS` in `cwd`, its output captured.
Run ddepth(const std::string& args, const fs::path& cwd) {
  const std::string command = "cd '" + cwd.string() + "' && '" DD_DDEPTH "' " + args + " 2>&1";
  Run r;
  FILE* pipe = popen(command.c_str(), "r");
  REQUIRE(pipe != nullptr);
  std::array<char, 4096> buf{};
  size_t n = 0;
  while ((n = fread(buf.data(), 1, buf.size(), pipe)) > 0) r.output.append(buf.data(), n);
  const int raw = pclose(pipe);
  r.status = WIFEXITED(raw) ? WEXITSTATUS(raw) : -1;
  return r;
}

// A tiny street and a config that trains on it in about a second: 64x64, the narrowest nets,
// batch 2, validation and a checkpoint every 2 steps.
struct TinyRun {
  TempDir dir;
  fs::path data, config;

  TinyRun() {
    data = dir.path() / "synth";
    const Run r =
        ddepth("synth --out synth --sequences 5 --frames 5 --size 128x64 --quiet", dir.path());
    REQUIRE(r.status == 0);
    config = dir.path() / "tiny.json";
    dd_test::write_text(config, R"({"dataset": "synth", "data_path": ")" + data.string() +
                                    R"(", "width": 64, "height": 64, "batch_size": 2,
 "encoder_width": 8, "decoder_width": 4, "pose_width": 8, "max_steps": 4, "val_every": 2,
 "val_samples": 2, "checkpoint_every": 2, "log_every": 1, "min_depth": 0.01,
 "initial_depth": 0.2, "min_depth_bin": 0.01, "max_depth_bin": 2.0, "seed": 0})");
  }

  // Trains into `out` (relative to the run's folder) with extra arguments.
  Run train(const std::string& out, const std::string& extra = "") const {
    return ddepth("train --quiet --config tiny.json --set out_dir=" + out + " " + extra,
                  dir.path());
  }
};

std::vector<nlohmann::json> read_jsonl(const fs::path& p) {
  std::vector<nlohmann::json> lines;
  std::ifstream in(p);
  for (std::string line; std::getline(in, line);) lines.push_back(nlohmann::json::parse(line));
  return lines;
}

int count_files(const fs::path& dir, const std::string& suffix) {
  int n = 0;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string name = e.path().filename().string();
    n += name.size() >= suffix.size() &&
         name.compare(name.size() - suffix.size(), suffix.size(), suffix) == 0;
  }
  return n;
}

bool says(const Run& r, const std::string& text) {
  return r.output.find(text) != std::string::npos;
}

}  // namespace

// --version names the kernels' instruction set for the flags this test was compiled with (the
// project's: the same -march as ddepth) and whether bf16 can run.
TEST_CASE("ddepth --version names the kernels' instruction set and the bf16 status", "[cli]") {
  TempDir dir;
  const Run r = ddepth("--version", dir.path());
  INFO(r.output);
  CHECK(r.status == 0);
#if defined(__AVX512F__)
  CHECK(says(r, "kernels: AVX-512\n"));
#elif defined(__AVX2__) && defined(__FMA__)
  CHECK(says(r, "kernels: AVX2 + FMA\n"));
#else
  CHECK(says(r, "kernels: generic vectors\n"));
#endif
#ifdef __AVX512BF16__
  CHECK(says(r, "bf16 convolutions available"));
#else
  CHECK(says(r, "conv precision bf16: needs a CPU with AVX512-BF16"));
#endif
}

TEST_CASE("ddepth synth renders the sequences, frames and splits asked for", "[cli]") {
  TinyRun t;
  // 5 sequences: one tenth (at least one) each for test and val, the rest train.
  const auto manifest = nlohmann::json::parse(std::ifstream(t.data / "manifest.json"));
  CHECK(manifest["split"]["train"].size() == 3);
  CHECK(manifest["split"]["val"].size() == 1);
  CHECK(manifest["split"]["test"].size() == 1);
  CHECK(count_files(t.data / "seq_004" / "rgb", ".png") == 5);
  const cv::Mat rgb =
      cv::imread((t.data / "seq_004/rgb/000000.png").string(), cv::IMREAD_UNCHANGED);
  CHECK(rgb.cols == 128);
  CHECK(rgb.rows == 64);
  CHECK(rgb.type() == CV_8UC3);
  const cv::Mat depth =
      cv::imread((t.data / "seq_004/depth/000000.png").string(), cv::IMREAD_UNCHANGED);
  CHECK(depth.type() == CV_16UC1);  // metres x 256
  // Bad options are refused before anything is rendered (a negative seed would wrap to 2^64 - 1,
  // a size with more after WxH used to be read as WxH).
  for (const auto& [args, said] : std::vector<std::pair<std::string, std::string>>{
           {"--seed -1", "--seed: must be >= 0, got -1"},
           {"--size 128x64junk", "--size must be WxH, e.g. 416x128, got 128x64junk"},
           {"--frames 0", "--frames: must be >= 1, got 0"}}) {
    const Run bad = ddepth("synth --out never " + args + " --quiet", t.dir.path());
    INFO(args << ": " << bad.output);
    CHECK(bad.status != 0);
    CHECK(says(bad, said));
    CHECK_FALSE(fs::exists(t.dir.path() / "never"));
  }
}

TEST_CASE("ddepth train logs every step and each validation and writes checkpoint and curves",
          "[cli]") {
  TinyRun t;
  const Run r = t.train("run");
  INFO(r.output);
  REQUIRE(r.status == 0);
  CHECK(says(r, "done after 4 steps"));
  const fs::path run = t.dir.path() / "run";
  for (const char* f : {"checkpoint.safetensors", "config.json", "log.jsonl", "loss_curves.png",
                        "val_curves.png", "val_pose_curves.png"})
    CHECK(fs::exists(run / f));
  // log_every 1 and val_every 2 over 4 steps: loss lines for steps 1-4, validation at 2 and 4.
  std::vector<int64_t> loss_steps, val_steps;
  for (const auto& j : read_jsonl(run / "log.jsonl")) {
    (j.contains("val") ? val_steps : loss_steps).push_back(j["step"].get<int64_t>());
    if (j.contains("val")) {
      // The synthetic split has the renderer's poses: the pose net is scored beside the depth,
      // its rotation error an angle in degrees.
      REQUIRE(j.contains("val_pose"));
      const double rotation = j["val_pose"]["rotation_deg"].get<double>();
      CHECK(rotation >= 0);
      CHECK(rotation <= 180);
    }
    if (!j.contains("loss")) continue;
    CHECK(std::isfinite(j["loss"]["total"].get<double>()));
    // Where the step's time went: every part is there, and a step cannot run without a forward
    // and a backward pass.
    const auto& ms = j["ms_per_step"];
    for (const char* part : {"data", "forward", "backward", "checks", "optimizer"})
      CHECK(ms[part].get<double>() >= 0.0);
    CHECK(ms["forward"].get<double>() > 0.0);
    CHECK(ms["backward"].get<double>() > 0.0);
  }
  CHECK(loss_steps == std::vector<int64_t>{1, 2, 3, 4});
  CHECK(val_steps == std::vector<int64_t>{2, 4});
}

TEST_CASE("ddepth train resumes in the checkpoint's folder and keeps the log whole", "[cli]") {
  TinyRun t;
  REQUIRE(t.train("run").status == 0);
  // A copy of the run resumed: it goes on in the copy's folder, the original stays as it was.
  fs::copy(t.dir.path() / "run", t.dir.path() / "copy", fs::copy_options::recursive);
  const auto original = read_jsonl(t.dir.path() / "run/log.jsonl");
  const Run r =
      ddepth("train --quiet --resume copy/checkpoint.safetensors --set max_steps=6", t.dir.path());
  INFO(r.output);
  REQUIRE(r.status == 0);
  CHECK(says(r, "done after 2 steps"));
  CHECK(read_jsonl(t.dir.path() / "run/log.jsonl") == original);
  std::vector<int64_t> loss_steps;
  for (const auto& j : read_jsonl(t.dir.path() / "copy/log.jsonl"))
    if (j.contains("loss")) loss_steps.push_back(j["step"].get<int64_t>());
  CHECK(loss_steps == std::vector<int64_t>{1, 2, 3, 4, 5, 6});

  // Into a new folder with --set out_dir: the log starts with the run's own lines up to step 6.
  const Run moved = ddepth(
      "train --quiet --resume copy/checkpoint.safetensors --set max_steps=7 --set out_dir=moved",
      t.dir.path());
  INFO(moved.output);
  REQUIRE(moved.status == 0);
  loss_steps.clear();
  for (const auto& j : read_jsonl(t.dir.path() / "moved/log.jsonl"))
    if (j.contains("loss")) loss_steps.push_back(j["step"].get<int64_t>());
  CHECK(loss_steps == std::vector<int64_t>{1, 2, 3, 4, 5, 6, 7});
}

TEST_CASE("ddepth train never writes over a run", "[cli]") {
  TinyRun t;
  REQUIRE(t.train("run").status == 0);
  const std::string before = dd_test::read_all(t.dir.path() / "run/log.jsonl");
  // A fresh run into the same folder is refused, naming the folder and the way to continue it.
  const Run again = t.train("run");
  CHECK(again.status == 1);
  CHECK(says(again, "run: already holds a run"));
  CHECK(says(again, "--resume run/checkpoint.safetensors"));
  // So is a resume into a folder that holds another run.
  REQUIRE(t.train("other").status == 0);
  const Run onto = ddepth(
      "train --quiet --resume run/checkpoint.safetensors --set max_steps=6 --set out_dir=other",
      t.dir.path());
  CHECK(onto.status == 1);
  CHECK(says(onto, "other: already holds a run"));
  CHECK(dd_test::read_all(t.dir.path() / "run/log.jsonl") == before);
  // A folder with only the log of a run that died before its first checkpoint.
  dd_test::write_text(t.dir.path() / "dead/log.jsonl", "{}\n");
  const Run dead = t.train("dead");
  CHECK(dead.status == 1);
  CHECK(says(dead, "dead: already holds the log.jsonl of a run that stopped before its first"));
  // A resume that would end before the checkpoint's step names both steps.
  const Run back =
      ddepth("train --quiet --resume run/checkpoint.safetensors --set max_steps=3", t.dir.path());
  CHECK(back.status == 1);
  CHECK(says(back, "the run is at step 4 but this config ends it at step 3"));
}

TEST_CASE("ddepth train refuses a bad config with the file or the key named", "[cli]") {
  TinyRun t;
  dd_test::write_text(t.dir.path() / "broken.json", R"({"width": 64,})");
  const Run json = ddepth("train --quiet --config broken.json", t.dir.path());
  CHECK(json.status == 1);
  CHECK(says(json, "broken.json: bad JSON"));
  const Run missing = ddepth("train --quiet --config nowhere.json", t.dir.path());
  CHECK(missing.status == 1);
  CHECK(says(missing, "nowhere.json: cannot open"));
  const Run unknown = t.train("x", "--set no_such_key=1");
  CHECK(unknown.status == 1);
  CHECK(says(unknown, "'no_such_key'"));
  const Run bad = t.train("x", "--set width=65");
  CHECK(bad.status == 1);
  CHECK(says(bad, "'width'"));
  CHECK_FALSE(fs::exists(t.dir.path() / "x"));  // refused before anything was written
}

TEST_CASE("ddepth eval writes the final, prior and baseline rows as JSON and tables", "[cli]") {
  TinyRun t;
  REQUIRE(t.train("run").status == 0);
  const Run r =
      ddepth("eval --checkpoint run/checkpoint.safetensors --breakdown --out ev", t.dir.path());
  INFO(r.output);
  REQUIRE(r.status == 0);
  // The test split is one sequence of 5 frames: 4 targets (t-1 and t).
  CHECK(says(r, "4 samples"));
  const auto m = nlohmann::json::parse(std::ifstream(t.dir.path() / "ev/metrics.json"));
  for (const char* row : {"final", "prior", "baseline"}) {
    INFO(row);
    const double abs_rel = m[row]["abs_rel"].get<double>();
    CHECK(std::isfinite(abs_rel));
    CHECK(abs_rel > 0);  // nothing trained for 4 steps is exact
  }
  CHECK(fs::exists(t.dir.path() / "ev/tables.md"));
  CHECK(fs::exists(t.dir.path() / "ev/breakdown.json"));
  CHECK(dd_test::read_all(t.dir.path() / "ev/tables.md").find("constant baseline") !=
        std::string::npos);
  // metrics.json says what produced it; the dynamic objects are the renderer's classes.
  CHECK(m["dynamic_masks"] == "semantic classes");
  CHECK(m["split"] == "test");
  CHECK(m["frames"] == t.data.string() + " split test");
  CHECK(m["protocol"] == "synth (auto)");
  CHECK(m["max_samples"] == 1000000);
  CHECK(m["config"]["width"] == 64);
  // The pose net against the renderer's poses: every one of the 4 samples has one.
  CHECK(m["pose"]["pairs"] == 4);
  // The camera of the tiny set drives on: each true T_{t->t-1} moves it (not the identity of the
  // target's own slot).
  CHECK(m["pose"]["pairs_moving"] == 4);
  CHECK(std::isfinite(m["pose"]["rotation_deg_mean"].get<double>()));
  CHECK(says(r, "The pose net's T_{t->t-1} against the ground truth"));
  // Pictures next to the numbers: --panels' default 4, one per sample of the 4.
  CHECK(count_files(t.dir.path() / "ev/panels", ".png") == 4);
  CHECK(fs::exists(t.dir.path() / "ev/panels/test_3.png"));
  // No sample would print an all-zero table that reads as a perfect score: refused.
  const Run none = ddepth("eval --checkpoint run/checkpoint.safetensors --max-samples 0 --out ev0",
                          t.dir.path());
  CHECK(none.status != 0);
  CHECK(says(none, "--max-samples: must be >= 1, got 0"));
  CHECK_FALSE(fs::exists(t.dir.path() / "ev0"));
  // A protocol that does not exist is refused, not read as "none".
  const Run bad = ddepth("eval --checkpoint run/checkpoint.safetensors --protocol garg --out ev2",
                         t.dir.path());
  CHECK(bad.status != 0);
  CHECK(says(bad, "--protocol: garg not in {auto,kitti,cityscapes,none}"));
  CHECK_FALSE(fs::exists(t.dir.path() / "ev2"));
}

TEST_CASE("ddepth eval names the masks its dynamic-object rows are over", "[cli]") {
  TinyRun t;
  REQUIRE(t.train("run").status == 0);
  // Masks that mark every pixel dynamic (13, the Cityscapes train id of "car", a segmenter's
  // output) at the path the loader looks for: mask_dir plus the image's path under the root.
  const fs::path masks = t.dir.path() / "all_dynamic";
  for (const auto& seq : fs::directory_iterator(t.data)) {
    if (!fs::is_directory(seq.path() / "rgb")) continue;
    for (const auto& f : fs::directory_iterator(seq.path() / "rgb")) {
      const cv::Mat rgb = cv::imread(f.path().string());
      const fs::path out = masks / seq.path().filename() / "rgb" / f.path().filename();
      fs::create_directories(out.parent_path());
      REQUIRE(cv::imwrite(out.string(), cv::Mat(rgb.size(), CV_8UC1, cv::Scalar(13))));
    }
  }
  const Run r = ddepth(
      "eval --checkpoint run/checkpoint.safetensors --set mask_dir=" + masks.string() + " --out ev",
      t.dir.path());
  INFO(r.output);
  REQUIRE(r.status == 0);
  CHECK(says(r, "Dynamic objects are the masks of mask_dir " + masks.string()));
  CHECK(says(r, "--set mask_dir= evaluates on the semantic classes"));
  const auto m = nlohmann::json::parse(std::ifstream(t.dir.path() / "ev/metrics.json"));
  CHECK(m["dynamic_masks"] == "mask_dir " + masks.string());
  // Every pixel is dynamic, and Table 2 reuses each image's median ratio, so it repeats Table 1.
  CHECK(m["final"]["images_dynamic"] == 4);
  CHECK(m["final"]["abs_rel_dynamic"].get<double>() ==
        Approx(m["final"]["abs_rel"].get<double>()).epsilon(1e-12));
}

TEST_CASE("ddepth infer writes depth, 16-bit depth, a point cloud and a panel per target frame",
          "[cli]") {
  TinyRun t;
  REQUIRE(t.train("run").status == 0);
  const Run r =
      ddepth("infer --checkpoint run/checkpoint.safetensors --folder synth/seq_004/rgb --out inf",
             t.dir.path());
  INFO(r.output);
  REQUIRE(r.status == 0);
  // 5 frames give 4 targets; without masks DOMD is skipped, said once.
  const fs::path inf = t.dir.path() / "inf";
  CHECK(count_files(inf, "_panel.png") == 4);
  CHECK(count_files(inf, "_depth.png") == 4);
  CHECK(count_files(inf, "_depth16.png") == 4);
  CHECK(count_files(inf, ".ply") == 4);
  size_t said = 0, at = 0;
  while ((at = r.output.find("DOMD is skipped", at)) != std::string::npos) ++said, ++at;
  CHECK(said == 1);
  const cv::Mat d16 = cv::imread((inf / "000001_depth16.png").string(), cv::IMREAD_UNCHANGED);
  CHECK(d16.type() == CV_16UC1);
  // One vertex per pixel of the network's 64x64 depth map.
  const std::string ply = dd_test::read_all(inf / "000001.ply");
  CHECK(ply.rfind("ply\n", 0) == 0);
  CHECK(ply.find("element vertex 4096\n") != std::string::npos);

  // Frames numbered without leading zeros, one with an upper-case extension: in the order of
  // their numbers (f9, f10, f11), so the first target is f10, paired with f9; a plain string
  // order (f10, f11, f9) would make f11 and f9 the targets.
  const fs::path numbered = t.dir.path() / "numbered";
  fs::create_directories(numbered);
  fs::copy_file(t.dir.path() / "synth/seq_004/rgb/000000.png", numbered / "f9.png");
  fs::copy_file(t.dir.path() / "synth/seq_004/rgb/000001.png", numbered / "f10.png");
  fs::copy_file(t.dir.path() / "synth/seq_004/rgb/000002.png", numbered / "f11.PNG");
  const Run n = ddepth("infer --checkpoint run/checkpoint.safetensors --folder numbered --out num",
                       t.dir.path());
  INFO(n.output);
  REQUIRE(n.status == 0);
  CHECK(fs::exists(t.dir.path() / "num/f10_panel.png"));
  CHECK(fs::exists(t.dir.path() / "num/f11_panel.png"));
  CHECK_FALSE(fs::exists(t.dir.path() / "num/f9_panel.png"));
  // Two frames of one name would write the same outputs: refused, both named.
  fs::copy_file(t.dir.path() / "synth/seq_004/rgb/000003.png", numbered / "f9.jpg");
  const Run twice = ddepth(
      "infer --checkpoint run/checkpoint.safetensors --folder numbered --out num2", t.dir.path());
  CHECK(twice.status != 0);
  CHECK(says(twice, "numbered: two frames named f9"));
}

// bf16 applies to the layers where it pays (conv2d_bf16_pays): with encoder width 32 at 64x64 the
// first stage's 3x3 convolutions (32 channels over 16x16 = 256 columns) are such layers, so the
// depth must change, but only as far as 8-bit products move it: the point clouds' depths (float
// in the PLY; the 16-bit PNG's steps would hide it) differ at almost every pixel, by 3e-5 of the
// depth on average for this barely trained net when the test was written (`-s` shows the value);
// 1e-3 leaves margin.
// A build without the bf16 kernels refuses the option with the reason (tests/bf16_build.h).
TEST_CASE("ddepth infer --conv-precision bf16 gives nearly float32's depth", "[cli]") {
  TinyRun t;
  REQUIRE(t.train("run", "--set encoder_width=32").status == 0);
  const Run bad = ddepth(
      "infer --checkpoint run/checkpoint.safetensors --folder synth/seq_004/rgb "
      "--conv-precision fp16",
      t.dir.path());
  CHECK(bad.status != 0);
  CHECK(says(bad, "expected \"fp32\" or \"bf16\", got \"fp16\""));
#ifndef __AVX512BF16__
  WARN("this build has no bf16 kernels: checking that bf16 is refused instead");
  const Run refused = ddepth(
      "infer --checkpoint run/checkpoint.safetensors --folder synth/seq_004/rgb --max-frames 1 "
      "--conv-precision bf16 --out bf16",
      t.dir.path());
  CHECK(refused.status != 0);
  CHECK(says(refused, "conv precision bf16: needs a CPU with AVX512-BF16"));
  return;
#endif
  for (const char* p : {"fp32", "bf16"}) {
    const Run r = ddepth(std::string("infer --checkpoint run/checkpoint.safetensors --folder "
                                     "synth/seq_004/rgb --max-frames 2 --conv-precision ") +
                             p + " --out " + p,
                         t.dir.path());
    INFO(r.output);
    REQUIRE(r.status == 0);
    CHECK(says(r, std::string(p) + " convolutions"));
  }
  // z of every vertex: binary PLY records of x, y, z (float) and r, g, b (uchar).
  auto depths = [&](const char* run) {
    const std::string ply = dd_test::read_all(t.dir.path() / run / "000001.ply");
    const std::string end = "end_header\n";
    const size_t body = ply.find(end) + end.size(), record = 3 * sizeof(float) + 3;
    std::vector<float> z((ply.size() - body) / record);
    for (size_t i = 0; i < z.size(); ++i)
      std::memcpy(&z[i], ply.data() + body + i * record + 2 * sizeof(float), sizeof(float));
    return z;
  };
  const std::vector<float> a = depths("fp32"), b = depths("bf16");
  REQUIRE(a.size() == 4096);
  REQUIRE(b.size() == a.size());
  double rel = 0;
  size_t differ = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    rel += std::fabs(a[i] - b[i]) / a[i];
    differ += a[i] != b[i];
  }
  CHECK(differ > a.size() / 2);
  CHECK(rel / double(a.size()) < 1e-3);
}

TEST_CASE("ddepth infer reads a video file frame by frame", "[cli]") {
  TinyRun t;
  REQUIRE(t.train("run").status == 0);
  // The test sequence as a Motion-JPEG AVI, written by OpenCV's own encoder.
  const fs::path video = t.dir.path() / "seq.avi";
  {
    cv::VideoWriter writer(video.string(), cv::CAP_OPENCV_MJPEG,
                           cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 10, cv::Size(128, 64));
    REQUIRE(writer.isOpened());
    for (int k = 0; k < 5; ++k) {
      char name[64];
      std::snprintf(name, sizeof name, "synth/seq_004/rgb/%06d.png", k);
      writer.write(cv::imread((t.dir.path() / name).string()));
    }
  }
  const Run r = ddepth("infer --checkpoint run/checkpoint.safetensors --video seq.avi --out vid",
                       t.dir.path());
  INFO(r.output);
  REQUIRE(r.status == 0);
  CHECK(says(r, "4 frames at 64x64"));
  CHECK(count_files(t.dir.path() / "vid", "_panel.png") == 4);
  CHECK(fs::exists(t.dir.path() / "vid/frame_000001_panel.png"));
}

TEST_CASE("ddepth infer refuses missing, truncated and corrupt inputs with the file named",
          "[cli]") {
  TinyRun t;
  REQUIRE(t.train("run").status == 0);
  const fs::path d = t.dir.path();
  const std::string ck = dd_test::read_all(d / "run/checkpoint.safetensors");
  dd_test::write_text(d / "cut.safetensors", ck.substr(0, ck.size() / 2));
  dd_test::write_text(d / "bad.png", "not a png");
  dd_test::write_text(d / "bad.avi", std::string(2000, 'x'));
  const std::string frame = "synth/seq_004/rgb/000000.png";

  const Run cut = ddepth("infer --checkpoint cut.safetensors --pair " + frame + " " + frame, d);
  CHECK(cut.status == 1);
  CHECK(says(cut, "cut.safetensors:"));
  const Run none =
      ddepth("infer --checkpoint nowhere.safetensors --pair " + frame + " " + frame, d);
  CHECK(none.status == 1);
  CHECK(says(none, "nowhere.safetensors"));
  const Run png =
      ddepth("infer --checkpoint run/checkpoint.safetensors --pair " + frame + " bad.png", d);
  CHECK(png.status == 1);
  CHECK(says(png, "bad.png: cannot decode"));
  // A missing frame is named as missing, not as undecodable.
  const Run gone =
      ddepth("infer --checkpoint run/checkpoint.safetensors --pair " + frame + " gone.png", d);
  CHECK(gone.status == 1);
  CHECK(says(gone, "image gone.png: missing file"));
  const Run avi = ddepth("infer --checkpoint run/checkpoint.safetensors --video bad.avi", d);
  CHECK(avi.status == 1);
  CHECK(says(avi, "bad.avi: OpenCV cannot open this video"));
  const Run folder = ddepth("infer --checkpoint run/checkpoint.safetensors --folder synth", d);
  CHECK(folder.status == 1);
  CHECK(says(folder, "synth: needs at least two frames, found 0"));

  // Options that would otherwise give a silently wrong or empty result.
  const std::string pair =
      "infer --checkpoint run/checkpoint.safetensors --pair " + frame + " " + frame + " --out inf ";
  const Run gt = ddepth(pair + "--gt no_gt_here", d);
  CHECK(gt.status == 1);
  CHECK(says(gt, "no_gt_here: --gt must be a folder"));
  // KITTI's 3x3 matrix in pixels (fx 721.5 for a 1242-pixel-wide image) is not normalised.
  dd_test::write_text(d / "pixels.json", "[[721.5, 0, 609.6], [0, 721.5, 172.9], [0, 0, 1]]");
  const Run pixels = ddepth(pair + "--intrinsics pixels.json", d);
  CHECK(pixels.status == 1);
  CHECK(says(pixels, "pixels.json: intrinsics must be normalised"));
  dd_test::write_text(d / "text.json", R"({"fx": "0.58", "cx": 0.5, "fy": 1.92, "cy": 0.5})");
  const Run text = ddepth(pair + "--intrinsics text.json", d);
  CHECK(text.status == 1);
  CHECK(says(text, "text.json: intrinsics: fx must be a number, got \"0.58\""));
  const Run frames = ddepth(pair + "--max-frames -1", d);
  CHECK(frames.status != 0);
  CHECK(says(frames, "--max-frames: must be >= 0, got -1"));
  dd_test::write_text(d / "a_file", "");
  const Run out = ddepth("infer --checkpoint run/checkpoint.safetensors --pair " + frame + " " +
                             frame + " --out a_file",
                         d);
  CHECK(out.status == 1);
  CHECK(says(out, "a_file: exists and is not a folder"));
  const Run ck_folder = ddepth("infer --checkpoint run --pair " + frame + " " + frame, d);
  CHECK(ck_folder.status == 1);
  CHECK(says(ck_folder, "run: is a folder, not a file"));
}

TEST_CASE("ddepth infer says once which frames have no ground truth", "[cli]") {
  TinyRun t;
  REQUIRE(t.train("run").status == 0);
  // An empty --gt folder: the 4 panels have no error map, and the program says so once.
  fs::create_directories(t.dir.path() / "gt");
  const Run r = ddepth(
      "infer --checkpoint run/checkpoint.safetensors --folder synth/seq_004/rgb --gt gt --out inf",
      t.dir.path());
  INFO(r.output);
  REQUIRE(r.status == 0);
  CHECK(says(r, "4 of 4 frames have no ground truth in gt (the first: gt/000001.png)"));
}

TEST_CASE("ddepth train --profile writes where the steps' time went", "[cli]") {
  TinyRun t;
  const Run r = t.train("run", "--set max_steps=3 --set val_every=100 --profile");
  INFO(r.output);
  REQUIRE(r.status == 0);
  CHECK(says(r, "profile of the steps: run/profile.md"));
  const std::string md = dd_test::read_all(t.dir.path() / "run/profile.md");
  // The first of the 3 steps is left out.
  CHECK(md.find("2 steps (steps 2-3)") != std::string::npos);
  // Every step runs convolutions both ways (with their GFLOP/s) and one Adam update.
  CHECK(md.find("| conv2d | ") != std::string::npos);
  CHECK(md.find("| conv2d (backward) | ") != std::string::npos);
  CHECK(md.find("| adam | 1.0 | ") != std::string::npos);
  CHECK(md.find("| (outside every profiled op) |") != std::string::npos);
  // and the convolutions by shape: every net's first layer is a 7x7 convolution of stride 2.
  CHECK(md.find("## The convolutions by shape") != std::string::npos);
  CHECK(md.find(" k7 s2 | ") != std::string::npos);
  CHECK(md.find("| conv2d dW | ") != std::string::npos);
}

TEST_CASE("ddepth infer refuses frames and masks whose sizes do not match", "[cli]") {
  TinyRun t;
  REQUIRE(t.train("run").status == 0);
  const fs::path d = t.dir.path();
  const cv::Mat frame = cv::imread((d / "synth/seq_004/rgb/000000.png").string());
  REQUIRE(!frame.empty());
  cv::Mat half;
  cv::resize(frame, half, cv::Size(frame.cols / 2, frame.rows / 2));
  REQUIRE(cv::imwrite((d / "half.png").string(), half));
  // A pair of different sizes: the second frame is named with both sizes.
  const Run pair = ddepth(
      "infer --checkpoint run/checkpoint.safetensors --pair synth/seq_004/rgb/000000.png "
      "half.png",
      d);
  CHECK(pair.status == 1);
  CHECK(says(pair, "half.png: frame is " + std::to_string(half.cols) + "x" +
                       std::to_string(half.rows) + ", but synth/seq_004/rgb/000000.png is " +
                       std::to_string(frame.cols) + "x" + std::to_string(frame.rows)));
  CHECK(says(pair, "(--resize-each resizes each frame to the network's input"));
  // With --resize-each the pair is taken (as ManyDepth's test_simple.py takes its two crops),
  // and the resize is said.
  const Run resized = ddepth(
      "infer --checkpoint run/checkpoint.safetensors --pair synth/seq_004/rgb/000000.png "
      "half.png --resize-each --out resized",
      d);
  INFO(resized.output);
  CHECK(resized.status == 0);
  CHECK(says(resized, "each resized to 64x64 with one set of intrinsics (--resize-each)"));
  CHECK(fs::exists(d / "resized/half_panel.png"));
  // Masks at half the frames' size.
  fs::create_directories(d / "frames");
  fs::create_directories(d / "small_masks");
  for (const char* name : {"000000", "000001"}) {
    fs::copy_file(d / "synth/seq_004/rgb" / (std::string(name) + ".png"),
                  d / "frames" / (std::string(name) + ".png"));
    REQUIRE(cv::imwrite((d / "small_masks" / (std::string(name) + ".png")).string(),
                        cv::Mat(half.rows, half.cols, CV_8UC1, cv::Scalar(0))));
  }
  const Run mask = ddepth(
      "infer --checkpoint run/checkpoint.safetensors --folder frames --masks small_masks", d);
  CHECK(mask.status == 1);
  CHECK(says(mask, "small_masks/000000.png: mask is " + std::to_string(half.cols) + "x" +
                       std::to_string(half.rows)));
  // One mask missing: DOMD is skipped and the missing file is named.
  fs::remove(d / "small_masks/000001.png");
  REQUIRE(cv::imwrite((d / "small_masks/000000.png").string(),
                      cv::Mat(frame.rows, frame.cols, CV_8UC1, cv::Scalar(0))));
  const Run gap = ddepth(
      "infer --checkpoint run/checkpoint.safetensors --folder frames --masks small_masks", d);
  INFO(gap.output);
  CHECK(gap.status == 0);
  CHECK(says(gap, "no mask small_masks/000001.png: DOMD is skipped where a mask is missing"));
}

TEST_CASE("ddepth train stopped by Ctrl-C saves a checkpoint and exits with status 130", "[cli]") {
  TinyRun t;
  // A run far longer than the test: SIGINT as soon as its first step is logged. A watchdog
  // kills it after 120 s, so a program that ignored SIGINT fails the test instead of hanging it.
  const std::string command =
      "'" DD_DDEPTH
      "' train --quiet --config tiny.json --set out_dir=run "
      "--set max_steps=100000 --set val_every=100000 > out.txt 2>&1 & pid=$!; "
      "(sleep 120; kill -KILL $pid) >/dev/null 2>&1 & watchdog=$!; "
      "n=0; while [ ! -s run/log.jsonl ] && [ $n -lt 1200 ]; do sleep 0.05; n=$((n+1)); done; "
      "kill -INT $pid; wait $pid; status=$?; kill $watchdog 2>/dev/null; echo status $status";
  // cd first, on its own: "cd D && p &" would put the cd in the background job as well.
  FILE* pipe = popen(("cd '" + t.dir.path().string() + "' || exit 1; " + command).c_str(), "r");
  REQUIRE(pipe != nullptr);
  std::array<char, 256> buf{};
  std::string said;
  for (size_t n; (n = fread(buf.data(), 1, buf.size(), pipe)) > 0;) said.append(buf.data(), n);
  pclose(pipe);
  const std::string out = dd_test::read_all(t.dir.path() / "out.txt");
  INFO(out);
  CHECK(said == "status 130\n");
  CHECK(out.find("interrupted after") != std::string::npos);
  CHECK(out.find("continue it with: ddepth train --resume run/checkpoint.safetensors") !=
        std::string::npos);
  CHECK(fs::exists(t.dir.path() / "run/checkpoint.safetensors"));
}

TEST_CASE("every ddepth subcommand's help shows its defaults", "[cli]") {
  TempDir dir;
  // One default of each, as CLI11 prints it (NAME TEXT=default); train's keys have theirs in the
  // config file its footer names.
  // The demo's default follows the build's kernels (tools/cmd_demo.cpp), which --version names.
  const bool avx512 = says(ddepth("--version", dir.path()), "kernels: AVX-512");
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"synth", "--sequences INT:POSITIVE=40"},
      {"eval", "--out TEXT=outputs/eval"},
      {"infer", "--out TEXT=outputs/infer"},
      {"demo",
       avx512 ? "--config TEXT=configs/demo.json" : "--config TEXT=configs/demo_portable.json"},
      {"train", "Defaults of every key: configs/default.json"}};
  for (const auto& [command, shown] : cases) {
    INFO(command);
    const Run r = ddepth(command + " --help", dir.path());
    CHECK(r.status == 0);
    CHECK(says(r, shown));
  }
}

TEST_CASE("ddepth demo runs the whole job on a tiny set and writes metrics.json", "[cli]") {
  TinyRun t;
  // From a folder without data/: the demo makes what it needs (the KITTI copy included). The
  // frames to fit are the three KITTI raw frames of the data tests, in kitti_tiny's layout.
  const auto demo = [&](const std::string& config, const std::string& more = "") {
    return ddepth("demo --data synth --config " + config +
                      " --kitti '" DD_TEST_DATA_DIR "/kitti_raw' --kitti-steps 1 --out out" + more,
                  t.dir.path());
  };
  // As tools/run.sh passes it: the job began (here: 5 s) before this program.
  const double started =
      std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count() -
      5;
  const Run r = demo("tiny.json", " --started-at " + std::to_string(started));
  INFO(r.output);
  REQUIRE(r.status == 0);
  const auto m = nlohmann::json::parse(std::ifstream(t.dir.path() / "out/metrics.json"));
  // The shape issue 5 asks for.
  for (const char* row : {"final", "prior", "baseline"}) {
    INFO(row);
    CHECK(std::isfinite(m[row]["abs_rel"].get<double>()));
    CHECK(std::isfinite(m[row]["abs_rel_dynamic"].get<double>()));
  }
  CHECK(std::isfinite(m["kitti_abs_rel"].get<double>()));
  // The pose net against the renderer's poses (each of the 4 test samples) and the KITTI
  // frames' oxts (frames 1 and 2 of 3 have a t-1).
  CHECK(m["pose"]["pairs"] == 4);
  CHECK(m["kitti_pose"]["pairs"] == 2);
  CHECK(says(r, "The pose net's T_{t->t-1} against the GPS/IMU (oxts)"));
  CHECK(m["seconds"].get<double>() > 0);
  CHECK(m["seconds_job"].get<double>() >= m["seconds"].get<double>() + 5);
  // The four targets, judged: accuracy, dynamic objects, baseline, time (demo_targets.h). The
  // time is not judged, since the data were rendered before (TinyRun) and reused.
  REQUIRE(m["targets"].size() == 4);
  CHECK(m["targets"][0]["target"] == "synthetic Abs Rel of D_t at most 0.150");
  CHECK(m["targets"][0]["met"].is_boolean());
  CHECK(m["targets"][3]["met"].is_null());
  CHECK(m["targets"][3]["measured"].get<std::string>().find("reused synthetic data synth") !=
        std::string::npos);
  CHECK(says(r, "Against the targets (synthetic test split):"));
  CHECK(says(r, "synthetic Abs Rel of D_t at most 0.150: "));
  CHECK(dd_test::read_all(t.dir.path() / "out/tables.md").find("## Against the targets") !=
        std::string::npos);
  CHECK(fs::exists(t.dir.path() / "data/kitti_tiny"));
  CHECK(fs::exists(t.dir.path() / "out/tables.md"));
  CHECK(fs::exists(t.dir.path() / "out/val_pose_curves.png"));  // copied from the training
  CHECK(count_files(t.dir.path() / "out/panels", ".png") > 0);
  // TinyRun rendered the data; the training and the fit ran now.
  REQUIRE(m["reused"].size() == 1);
  CHECK(m["reused"][0] == "synthetic data synth");
  // The fit trains and validates on the same frames, and says so.
  CHECK(says(r, "KITTI: validation reads the training frames"));
  // KITTI has no split folders: eval says that its split name selects nothing.
  const Run ke =
      ddepth("eval --checkpoint out/kitti_fit/checkpoint.safetensors --out ke", t.dir.path());
  INFO(ke.output);
  REQUIRE(ke.status == 0);
  CHECK(says(ke, "--split test selects nothing: evaluating every frame under data/kitti_tiny"));
  // The copied frames keep their oxts, so eval scores the pose net on KITTI as well.
  CHECK(says(ke, "The pose net's T_{t->t-1} against the ground truth"));
  CHECK(says(ke, "rotation error, degrees: mean / median (2 pairs)"));

  // Run again with the same config: everything is reused, and metrics.json says what.
  const Run same = demo("tiny.json");
  INFO(same.output);
  REQUIRE(same.status == 0);
  const auto m2 = nlohmann::json::parse(std::ifstream(t.dir.path() / "out/metrics.json"));
  CHECK(m2["reused"].size() == 3);  // the data, the training and the fit
  CHECK(m2["final"]["abs_rel"] == m["final"]["abs_rel"]);
  // A --kitti that names no folder is refused even though a copy exists (it used to be ignored).
  const Run gone =
      ddepth("demo --data synth --config tiny.json --kitti nowhere --out out", t.dir.path());
  CHECK(gone.status != 0);
  CHECK(says(gone, "the KITTI frames to fit are missing"));

  // Run again with another config: the earlier training is kept, one generation back.
  const std::string first = dd_test::read_all(t.dir.path() / "out/train/checkpoint.safetensors");
  dd_test::write_text(t.dir.path() / "tiny2.json",
                      dd_test::read_all(t.config).replace(
                          dd_test::read_all(t.config).find("\"seed\": 0"), 9, "\"seed\": 1"));
  const Run again = demo("tiny2.json");
  INFO(again.output);
  REQUIRE(again.status == 0);
  CHECK(says(again, "had another config; moved to out/train.previous"));
  CHECK(dd_test::read_all(t.dir.path() / "out/train.previous/checkpoint.safetensors") == first);

  // The synthetic training done again with the same config: the KITTI fit of the same config
  // started from the weights before, so it is done again too, and the earlier one kept beside
  // the generation before it.
  fs::remove_all(t.dir.path() / "out/train");
  const Run retrained = demo("tiny2.json");
  INFO(retrained.output);
  REQUIRE(retrained.status == 0);
  CHECK(says(retrained,
             "started from weights trained again since; moved to out/kitti_fit.previous-2"));
  CHECK(fs::exists(t.dir.path() / "out/kitti_fit.previous"));
  const auto m3 = nlohmann::json::parse(std::ifstream(t.dir.path() / "out/metrics.json"));
  CHECK(m3["reused"].size() == 1);  // the data only
}

TEST_CASE("ddepth demo checks its inputs before it renders or trains", "[cli]") {
  TinyRun t;
  // A KITTI folder that is not there: refused at once, naming it and the option, with nothing
  // rendered or trained (the synthetic set 'fresh' would be rendered first otherwise).
  const Run r =
      ddepth("demo --data fresh --config tiny.json --kitti nowhere --out out", t.dir.path());
  INFO(r.output);
  CHECK(r.status != 0);
  CHECK(says(r, "nowhere ("));
  CHECK(says(r, "the KITTI frames to fit are missing"));
  CHECK(says(r, "--kitti DIR"));
  CHECK_FALSE(fs::exists(t.dir.path() / "fresh"));
  CHECK_FALSE(fs::exists(t.dir.path() / "out/train"));
  // A config that is not there: the same, before the KITTI copy is made.
  const Run c = ddepth("demo --data fresh --config missing.json --kitti '" DD_TEST_DATA_DIR
                       "/kitti_raw' --out out",
                       t.dir.path());
  INFO(c.output);
  CHECK(c.status != 0);
  CHECK(says(c, "missing.json"));
  CHECK_FALSE(fs::exists(t.dir.path() / "fresh"));
  CHECK_FALSE(fs::exists(t.dir.path() / "data/kitti_tiny"));
  // With the config and the frames in place, an option that is wrong: refused before rendering,
  // with `message`.
  const auto refused = [&](const std::string& option, const std::string& message) {
    const Run run =
        ddepth("demo --data fresh --config tiny.json --kitti '" DD_TEST_DATA_DIR "/kitti_raw' " +
                   option + " --out out",
               t.dir.path());
    INFO(run.output);
    CHECK(run.status != 0);
    CHECK(says(run, message));
    CHECK_FALSE(fs::exists(t.dir.path() / "fresh"));
  };
  // No fitting steps: refused at once, not after the training with keys the user never set.
  refused("--kitti-steps 0", "--kitti-steps: must be >= 1, got 0");
  // A job start in the future (a mistyped --started-at) would make the time target meaningless.
  refused("--started-at 99999999999", "--started-at 1e+11 is later than now");
}
