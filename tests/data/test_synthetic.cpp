// The synthetic street through the data set interface: a tiny set rendered by dd_synth (the real
// producer of the format), and hand-written layouts for the error paths.
#include <catch2/catch.hpp>

#include <Eigen/LU>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>

#include "data_test_util.h"
#include "dynamicdepth/data/synthetic.h"
#include "dynamicdepth/synth/synth.h"
#include "synthetic_layout.h"

using namespace dd::data;
using dd_test::TempDir;
namespace fs = std::filesystem;

namespace {

// 3 sequences x 4 frames at 128x64: train seq_000, val seq_001, test seq_002 (the renderer's
// split).
const TempDir& rendered() {
  static TempDir dir;
  static bool done = false;
  if (!done) {
    dd::synth::SynthOptions o;
    o.out_dir = dir.str();
    o.sequences = 3;
    o.frames = 4;
    o.width = 128;
    o.height = 64;
    o.supersample = 1;
    o.scene.pedestrians_min = 2;  // something dynamic in every sequence
    o.scene.moving_vehicles_min = 3;
    dd::synth::render_dataset(o);
    done = true;
  }
  return dir;
}

std::string png(const std::string& seq, const std::string& sub, int k) {
  char name[32];
  std::snprintf(name, sizeof name, "%06d.png", k);
  return (rendered().path() / seq / sub / name).string();
}

Eigen::Matrix4d pose_line(const std::string& path, int k) {
  std::ifstream f(path);
  std::string line;
  for (int i = 0; i <= k; ++i) std::getline(f, line);
  std::istringstream s(line);
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 4; ++j) s >> T(i, j);
  }
  return T;
}

}  // namespace

TEST_CASE("synthetic: the renderer's manifest, split and files", "[synthetic]") {
  SyntheticOptions o;
  o.root = rendered().str();
  o.width = 128;
  o.height = 64;
  o.load_depth = true;
  o.load_poses = true;
  SyntheticDataset train(o);
  REQUIRE(train.sequences() == std::vector<std::string>{"seq_000"});
  REQUIRE(train.size() == 2);  // frames 1 and 2 of 4 have both neighbours
  o.split = "test";
  CHECK(SyntheticDataset(o).sequences() == std::vector<std::string>{"seq_002"});
  o.split = "all";
  CHECK(SyntheticDataset(o).size() == 6);

  dd::Generator rng(0);
  const Sample s = train.get(0, rng);  // target frame 1 of seq_000
  CHECK(s.sequence == "seq_000");
  CHECK(s.frame == 1);
  // Images as rendered (same size: no resize).
  const cv::Mat rgb = cv::imread(png("seq_000", "rgb", 2));
  for (auto [v, u] : {std::pair{0, 0}, {40, 77}, {63, 127}}) {
    CHECK(s.frames.at({2, 0, v, u}) == Approx(rgb.at<cv::Vec3b>(v, u)[2] / 255.0).margin(1e-6));
  }
  // Intrinsics from seq_000/intrinsics.json (KITTI-like: fx = 0.58, fy = 1.92).
  const nlohmann::json in =
      nlohmann::json::parse(dd_test::read_all(rendered().path() / "seq_000/intrinsics.json"));
  CHECK(s.intrinsics.fx == Approx(in["fx"].get<double>()));
  CHECK(s.intrinsics.fy == Approx(in["fy"].get<double>()));
  CHECK(s.K[0].at({0, 0}) == Approx(0.58 * 128));
  // Depth in metres = PNG / 256, 0 in the sky.
  const cv::Mat depth = cv::imread(png("seq_000", "depth", 1), cv::IMREAD_UNCHANGED);
  REQUIRE(s.depth_gt.shape() == dd::Shape{1, 64, 128});
  int sky = 0;
  for (int v = 0; v < 64; ++v) {
    for (int u = 0; u < 128; ++u) {
      REQUIRE(s.depth_gt.at({0, v, u}) == float(depth.at<uint16_t>(v, u) / 256.0));
      sky += depth.at<uint16_t>(v, u) == 0;
    }
  }
  CHECK(sky > 0);
  // S = the semantic map's dynamic classes (Cityscapes label ids 24..33).
  REQUIRE(s.has_masks);
  for (int f = 0; f < 3; ++f) {
    const cv::Mat sem = cv::imread(png("seq_000", "semantic", f), cv::IMREAD_UNCHANGED);
    int64_t expect = 0, got = 0;
    for (int v = 0; v < 64; ++v) {
      for (int u = 0; u < 128; ++u) {
        const int id = sem.at<uint8_t>(v, u);
        const bool dyn = id >= 24 && id <= 33;
        expect += dyn;
        got += s.masks.at({f, 0, v, u}) == 1.f;
        REQUIRE(s.masks.at({f, 0, v, u}) == (dyn ? 1.f : 0.f));
      }
    }
    CHECK(got == expect);
  }
  // True V and O of target 1: prev masks in slot 0, next masks in slot 2, the target's empty.
  REQUIRE(s.has_true_occlusion);
  for (auto [slot, side] : {std::pair{0, "prev"}, {2, "next"}}) {
    const cv::Mat V =
        cv::imread(png("seq_000", std::string("masks/V_") + side, 1), cv::IMREAD_UNCHANGED);
    const cv::Mat O =
        cv::imread(png("seq_000", std::string("masks/O_") + side, 1), cv::IMREAD_UNCHANGED);
    for (int v = 0; v < 64; ++v) {
      for (int u = 0; u < 128; ++u) {
        REQUIRE(s.true_V.at({slot, 0, v, u}) == (V.at<uint8_t>(v, u) ? 1.f : 0.f));
        REQUIRE(s.true_O.at({slot, 0, v, u}) == (O.at<uint8_t>(v, u) ? 1.f : 0.f));
      }
    }
  }
  for (float x : s.true_V.select(0, 1).to_vector()) REQUIRE(x == 0.f);
  // Moving: the instance map's pixels whose instance tracks.json marks "moving", a subset of S.
  REQUIRE(s.has_moving);
  const nlohmann::json tracks =
      nlohmann::json::parse(dd_test::read_all(rendered().path() / "seq_000/tracks.json"));
  std::set<int> moving_ids;
  for (const auto& obj : tracks["objects"])
    if (obj["moving"].get<bool>()) moving_ids.insert(obj["instance"].get<int>());
  int64_t moving = 0;
  for (int f = 0; f < 3; ++f) {
    const cv::Mat inst = cv::imread(png("seq_000", "instance", f), cv::IMREAD_UNCHANGED);
    REQUIRE(inst.type() == CV_16UC1);
    for (int v = 0; v < 64; ++v) {
      for (int u = 0; u < 128; ++u) {
        const bool m = moving_ids.count(inst.at<uint16_t>(v, u)) > 0;
        REQUIRE(s.moving.at({f, 0, v, u}) == (m ? 1.f : 0.f));
        if (m) REQUIRE(s.masks.at({f, 0, v, u}) == 1.f);
        moving += m;
      }
    }
  }
  CHECK(moving > 0);  // three moving vehicles and two pedestrians at least (rendered())
  // Poses: T_{t -> f} = C_f^-1 C_t from poses.txt.
  REQUIRE(s.has_poses);
  const std::string poses = (rendered().path() / "seq_000/poses.txt").string();
  const Eigen::Matrix4d C0 = pose_line(poses, 0), C1 = pose_line(poses, 1);
  const Eigen::Matrix4d T = C0.inverse() * C1;
  for (int i = 0; i < 4; ++i) {
    for (int j = 0; j < 4; ++j) CHECK(s.gt_poses.at({0, i, j}) == Approx(T(i, j)).margin(1e-5));
  }
  // The camera drives forward at 5-15 m/s and 10 Hz: the target's points are 0.5-1.5 m further
  // away from the previous camera.
  CHECK(s.gt_poses.at({0, 2, 3}) > 0.45);
  CHECK(s.gt_poses.at({0, 2, 3}) < 1.55);
}

TEST_CASE("synthetic: resized to another training size, masks from their own folder",
          "[synthetic]") {
  SyntheticOptions o;
  o.root = rendered().str();
  o.width = 64;
  o.height = 32;
  o.true_occlusion = false;
  o.semantic_masks = false;
  SyntheticDataset ds(o);
  dd::Generator rng(0);
  const Sample s = ds.get(1, rng);
  CHECK(s.frames.shape() == dd::Shape{3, 3, 32, 64});
  CHECK_FALSE(s.has_masks);
  CHECK_FALSE(s.has_true_occlusion);
  CHECK_FALSE(s.has_depth);
  for (float x : s.masks.to_vector()) REQUIRE(x == 0.f);  // no mask source: zeros
  CHECK(s.K[0].at({0, 0}) == Approx(0.58 * 64));
}

TEST_CASE("synthetic: moving masks from instance maps and tracks.json", "[synthetic]") {
  // write_synthetic's car box (columns [4 + k, 12 + k), rows [4, 10)) as instance 7 of each frame.
  TempDir tmp;
  dd_test::write_synthetic(tmp.path(), 1, 3, 32, 16);
  const fs::path seq = tmp.path() / "seq_000";
  for (int k = 0; k < 3; ++k) {
    cv::Mat inst(16, 32, CV_16UC1, cv::Scalar(0));
    inst(cv::Rect(4 + k, 4, 8, 6)).setTo(7);
    dd_test::write_png(seq / "instance" / dd_test::synth_frame(k), inst);
  }
  SyntheticOptions o;
  o.root = tmp.str();
  o.width = 32;
  o.height = 16;
  o.split = "all";
  auto moving_pixels = [&](bool flip) {
    o.augment.enabled = flip;  // a flip and nothing else
    o.augment.flip_prob = 1;
    o.augment.colour_prob = o.augment.static_camera_prob = o.augment.zero_pose_prob = 0;
    dd::Generator rng(0);
    const Sample s = SyntheticDataset(o).get(0, rng);  // target frame 1
    REQUIRE(s.has_moving);
    int64_t n = 0;
    for (float x : s.moving.to_vector()) n += x == 1.f;
    // The target's box starts at column 5, or at 31 - 12 = 19 after the flip.
    CHECK(s.moving.at({1, 0, 4, flip ? 19 : 5}) == float(n > 0));
    return n;
  };
  auto write_tracks = [&](const std::string& object) {
    dd_test::write_text(seq / "tracks.json", "{\"objects\": [" + object + "]}");
  };
  write_tracks("{\"instance\": 7, \"moving\": true}");
  CHECK(moving_pixels(false) == 3 * 48);  // the 8x6 box in each of the three frames
  CHECK(moving_pixels(true) == 3 * 48);
  write_tracks("{\"instance\": 7, \"moving\": false}");  // a parked car: in S, not moving
  CHECK(moving_pixels(false) == 0);
  // Without tracks.json (or with moving_masks off) there is no moving mask at all.
  fs::remove(seq / "tracks.json");
  {
    dd::Generator rng(0);
    CHECK_FALSE(SyntheticDataset(o).get(0, rng).has_moving);
  }
  // Broken tracks and instance maps are refused at open, naming the file.
  write_tracks("{\"instance\": 7}");
  CHECK_THROWS_WITH(SyntheticDataset(o),
                    Catch::Contains("tracks " + (seq / "tracks.json").string()) &&
                        Catch::Contains("boolean \"moving\""));
  dd_test::write_text(seq / "tracks.json", "{\"objects\": [");
  CHECK_THROWS_WITH(
      SyntheticDataset(o),
      Catch::Contains("tracks " + (seq / "tracks.json").string() + ": not valid JSON"));
  write_tracks("{\"instance\": 7, \"moving\": true}");
  dd_test::write_png(seq / "instance" / dd_test::synth_frame(2), cv::Mat(16, 31, CV_16UC1));
  CHECK_THROWS_WITH(SyntheticDataset(o), "synthetic: instance map " +
                                             (seq / "instance/000002.png").string() +
                                             ": is 31x16 with 1 channels, expected 32x16 with 1");
  o.moving_masks = false;
  CHECK(SyntheticDataset(o).size() == 1);
}

TEST_CASE("synthetic: bad layouts fail at open with the file named", "[synthetic][errors]") {
  TempDir tmp;
  dd_test::write_synthetic(tmp.path(), 2, 4, 32, 16);
  SyntheticOptions o;
  o.root = tmp.str();
  o.width = 32;
  o.height = 16;
  o.load_poses = true;
  o.load_depth = true;
  o.split = "all";
  CHECK(SyntheticDataset(o).size() == 4);
  const std::string manifest = (tmp.path() / "manifest.json").string();

  // A frame the manifest promises is missing.
  fs::remove(tmp.path() / "seq_001/rgb/000002.png");
  CHECK_THROWS_WITH(
      SyntheticDataset(o),
      "synthetic: image " + (tmp.path() / "seq_001/rgb/000002.png").string() + ": missing file");
  dd_test::write_png(tmp.path() / "seq_001/rgb/000002.png", cv::Mat(15, 32, CV_8UC3));
  CHECK_THROWS_WITH(SyntheticDataset(o),
                    "synthetic: image " + (tmp.path() / "seq_001/rgb/000002.png").string() +
                        ": is 32x15, expected 32x16 (width x height of " + manifest + ")");
  dd_test::write_png(tmp.path() / "seq_001/rgb/000002.png", cv::Mat(16, 32, CV_8UC3));
  fs::remove(tmp.path() / "seq_000/depth/000001.png");
  CHECK_THROWS_WITH(
      SyntheticDataset(o),
      "synthetic: depth " + (tmp.path() / "seq_000/depth/000001.png").string() + ": missing file");
  dd_test::write_png(tmp.path() / "seq_000/depth/000001.png", cv::Mat(16, 32, CV_8UC1));
  CHECK_THROWS_WITH(
      SyntheticDataset(o),
      Catch::Contains("000001.png: is not a 16-bit single-channel PNG (1 channels, 8 bits)"));
  dd_test::write_png(tmp.path() / "seq_000/depth/000001.png", cv::Mat(16, 32, CV_16UC1));
  fs::remove(tmp.path() / "seq_001/masks/O_next/000001.png");
  CHECK_THROWS_WITH(SyntheticDataset(o),
                    "synthetic: mask " + (tmp.path() / "seq_001/masks/O_next/000001.png").string() +
                        ": missing file");
  dd_test::write_png(tmp.path() / "seq_001/masks/O_next/000001.png", cv::Mat(16, 32, CV_8UC1));

  // poses.txt shorter than the sequence.
  dd_test::write_text(tmp.path() / "seq_000/poses.txt", "1 0 0 0 0 1 0 0 0 0 1 0\n");
  CHECK_THROWS_WITH(SyntheticDataset(o), "synthetic: poses " +
                                             (tmp.path() / "seq_000/poses.txt").string() +
                                             ": has 1 poses, the manifest says 4 frames");
  // poses_if_present reads a poses.txt that is there, so a broken one still fails.
  o.load_poses = false;
  o.poses_if_present = true;
  CHECK_THROWS_WITH(SyntheticDataset(o), Catch::Contains("has 1 poses, the manifest says 4"));
  o.load_poses = true;
  o.poses_if_present = false;
  fs::remove(tmp.path() / "seq_000/poses.txt");
  CHECK_THROWS_WITH(SyntheticDataset(o),
                    "synthetic: manifest " + manifest + " lists seq_000, but " +
                        (tmp.path() / "seq_000/poses.txt").string() + ": missing file");
  {
    // Without poses.txt, poses_if_present opens the set: seq_000's samples (frames 1 and 2 of
    // 4, split "all") have no poses, seq_001's have theirs.
    SyntheticOptions maybe = o;
    maybe.load_poses = false;
    maybe.poses_if_present = true;
    const SyntheticDataset ds(maybe);
    REQUIRE(ds.size() == 4);
    dd::Generator rng(0);
    CHECK_FALSE(ds.get(0, rng).has_poses);
    CHECK(ds.get(2, rng).has_poses);
  }
  // A sequence folder that is not there, a split that is not there, a broken manifest.
  fs::remove_all(tmp.path() / "seq_000");
  CHECK_THROWS_WITH(SyntheticDataset(o), "synthetic: manifest " + manifest +
                                             " lists seq_000, but its folder " +
                                             (tmp.path() / "seq_000").string() + " is missing");
  o.split = "holdout";
  CHECK_THROWS_WITH(SyntheticDataset(o), "synthetic: manifest " + manifest +
                                             ": no split \"holdout\" (has test, train, val)");
  // Wrong types inside a well-formed manifest: named, not a JSON library's type error.
  const std::string base =
      R"({"layout_version": 1, "width": 32, "height": 16, "sequences": [{"name": "seq_001", "frames": 4}], )";
  o.split = "train";
  dd_test::write_text(manifest, base + R"("split": {"train": [1]}})");
  CHECK_THROWS_WITH(SyntheticDataset(o), "synthetic: manifest " + manifest +
                                             ": split \"train\" must list sequence names, got 1");
  dd_test::write_text(manifest,
                      base + R"("split": {"train": ["seq_001"]}, "dynamic_label_ids": ["x"]})");
  CHECK_THROWS_WITH(SyntheticDataset(o),
                    "synthetic: manifest " + manifest +
                        ": \"dynamic_label_ids\" must be a list of integers, got [\"x\"]");
  dd_test::write_text(manifest, "{\"layout_version\": 2}");
  CHECK_THROWS_WITH(SyntheticDataset(o),
                    "synthetic: manifest " + manifest + ": layout_version must be 1, got 2");
  fs::remove(manifest);
  CHECK_THROWS_WITH(SyntheticDataset(o), "synthetic: manifest " + manifest + ": missing file");
}
