// The synthetic street: determinism, and ground truth that agrees with the images it comes with.
#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <map>

#include "dynamicdepth/synth/synth.h"
#include "synth/synth_files.h"

using namespace synth_test;
using dd::synth::SynthOptions;

namespace {

// Relative paths of every file under dir.
std::vector<fs::path> files_under(const fs::path& dir) {
  std::vector<fs::path> out;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    if (e.is_regular_file()) out.push_back(fs::relative(e.path(), dir));
  }
  std::sort(out.begin(), out.end());
  return out;
}

}  // namespace

TEST_CASE("synth: the same seed gives the same bytes at any thread count, another seed not",
          "[synth]") {
  const fs::path a = fresh_dir("det_a"), b = fresh_dir("det_b"), c = fresh_dir("det_c");
  SynthOptions o = small(a, 2, 4);
  o.threads = 2;
  dd::synth::render_dataset(o);
  o.out_dir = b.string();
  o.threads = 1;
  dd::synth::render_dataset(o);
  const auto fa = files_under(a), fb = files_under(b);
  // 2 sequences x (4 frames x 4 images + 3 pairs x 4 masks + 3 text files) + the manifest.
  REQUIRE(fa.size() == size_t(2 * (16 + 12 + 3) + 1));
  REQUIRE(fa == fb);
  for (const fs::path& f : fa) {
    INFO(f.string());
    CHECK(read_bytes(a / f) == read_bytes(b / f));
  }
  // Another seed: another street. Mean absolute difference of the first frames, in 8-bit levels:
  // two unrelated street images differ by tens of levels.
  o.out_dir = c.string();
  o.seed = 2;
  o.sequences = 1;
  dd::synth::render_dataset(o);
  const cv::Mat ia = read_png(a / "seq_000/rgb/000000.png"),
                ic = read_png(c / "seq_000/rgb/000000.png");
  const double diff = cv::norm(ia, ic, cv::NORM_L1) / double(ia.total() * 3);
  CHECK(diff > 10.0);
  fs::remove_all(a), fs::remove_all(b), fs::remove_all(c);
}

TEST_CASE("synth: manifest, split and file formats", "[synth]") {
  const fs::path d = fresh_dir("manifest");
  SynthOptions o = small(d, 3, 2);
  o.write_masks = false;
  std::vector<int64_t> calls;
  const auto summary = dd::synth::render_dataset(o, [&](int64_t done, int64_t total) {
    CHECK(total == 6);
    calls.push_back(done);
  });
  CHECK(summary.frames == 6);
  CHECK(calls == std::vector<int64_t>{1, 2, 3, 4, 5, 6});  // once per frame, in order
  const auto m = read_json(d / "manifest.json");
  CHECK(m["layout_version"] == 1);
  CHECK(m["width"] == 208);
  CHECK(m["height"] == 64);
  // 3 sequences: one test (the last), one val, one train.
  CHECK(m["split"]["train"] == nlohmann::json::array({"seq_000"}));
  CHECK(m["split"]["val"] == nlohmann::json::array({"seq_001"}));
  CHECK(m["split"]["test"] == nlohmann::json::array({"seq_002"}));
  const cv::Mat rgb = read_png(d / "seq_000/rgb/000000.png");
  const cv::Mat depth = read_png(d / "seq_000/depth/000000.png");
  const cv::Mat sem = read_png(d / "seq_000/semantic/000000.png");
  const cv::Mat inst = read_png(d / "seq_000/instance/000000.png");
  CHECK(rgb.type() == CV_8UC3);
  CHECK(depth.type() == CV_16UC1);
  CHECK(sem.type() == CV_8UC1);
  CHECK(inst.type() == CV_16UC1);
  // Sky is exactly where the depth is invalid; depths are within the 250 m cap.
  int sky = 0, mismatched = 0;
  for (int v = 0; v < 64; ++v) {
    for (int u = 0; u < 208; ++u) {
      const bool is_sky = sem.at<uint8_t>(v, u) == dd::synth::kSky;
      sky += is_sky;
      mismatched += is_sky != (depth.at<uint16_t>(v, u) == 0);
      CHECK(depth.at<uint16_t>(v, u) <= 250 * 256);
    }
  }
  CHECK(sky > 0);
  CHECK(mismatched == 0);
  // The intrinsics are KITTI-like: fx = 0.58 W, fy = 1.92 H, principal point at the centre.
  const Eigen::Matrix3d K = read_K(d / "seq_000/intrinsics.json");
  CHECK(K(0, 0) == Approx(0.58 * 208));
  CHECK(K(1, 1) == Approx(1.92 * 64));
  CHECK(K(0, 2) == Approx(104));
  CHECK(K(1, 2) == Approx(32));
  fs::remove_all(d);
}

// Warp frame t+1 into t with t's true depth and the true relative pose: backproject each pixel of
// t, carry it to t+1 (by the camera motion, or by the camera and the object's true motion from
// tracks.json), project, sample t+1 bilinearly, and average |I_t - I_warped| over channels.
TEST_CASE("synth: true depth and poses explain the images", "[synth]") {
  const fs::path d = fresh_dir("consistency");
  SynthOptions o = small(d, 3, 6);
  o.width = 416;
  o.height = 128;
  o.write_masks = false;
  dd::synth::render_dataset(o);
  double err_static = 0, err_scaled = 0, err_cam = 0, err_true = 0;
  int64_t n_static = 0, n_scaled = 0, n_cam = 0, n_true = 0;
  for (int s = 0; s < o.sequences; ++s) {
    const fs::path sd = d / ("seq_00" + std::to_string(s));
    const Eigen::Matrix3d K = read_K(sd / "intrinsics.json"), Ki = K.inverse();
    const auto poses = read_poses(sd / "poses.txt");
    REQUIRE(poses.size() == size_t(o.frames));
    const auto tracks = read_json(sd / "tracks.json");
    std::map<int, const nlohmann::json*> by_id;
    for (const auto& ob : tracks["objects"]) by_id[ob["instance"].get<int>()] = &ob;
    for (int t = 0; t + 1 < o.frames; ++t) {
      const cv::Mat I0 = read_png(sd / "rgb" / frame_file(t)),
                    I1 = read_png(sd / "rgb" / frame_file(t + 1));
      const cv::Mat D0 = read_png(sd / "depth" / frame_file(t)),
                    D1 = read_png(sd / "depth" / frame_file(t + 1));
      const cv::Mat S0 = read_png(sd / "semantic" / frame_file(t));
      const cv::Mat N0 = read_png(sd / "instance" / frame_file(t));
      const std::set<int> moving = moving_instances(tracks, t);
      const Pose& P0 = poses[t];
      const Pose& P1 = poses[t + 1];
      // World point -> sampled colour error in t+1, or -1 if out of view (or occluded, if asked).
      auto error_at = [&](const Eigen::Vector3d& Xw, int u, int v, bool need_visible) {
        const Eigen::Vector3d Xc = P1.R.transpose() * (Xw - P1.C);
        if (Xc.z() < 0.1) return -1.0;
        const Eigen::Vector3d p = K * Xc;
        const double u1 = p.x() / p.z(), v1 = p.y() / p.z();
        if (u1 < 0 || v1 < 0 || u1 > o.width - 1 || v1 > o.height - 1) return -1.0;
        if (need_visible) {
          const double z1 = D1.at<uint16_t>(int(v1 + 0.5), int(u1 + 0.5)) / 256.0;
          if (std::abs(z1 - Xc.z()) > 0.03 * Xc.z()) return -1.0;
        }
        const Eigen::Vector3d c = bilinear(I1, u1, v1);
        const cv::Vec3b& a = I0.at<cv::Vec3b>(v, u);
        return (std::abs(a[0] - c[0]) + std::abs(a[1] - c[1]) + std::abs(a[2] - c[2])) /
               (3 * 255.0);
      };
      for (int v = 0; v < o.height; ++v) {
        for (int u = 0; u < o.width; ++u) {
          const double z = D0.at<uint16_t>(v, u) / 256.0;
          if (z <= 0) continue;
          const Eigen::Vector3d Xw = P0.R * (z * Ki * Eigen::Vector3d(u, v, 1)) + P0.C;
          const int id = N0.at<uint16_t>(v, u);
          if (!dd::synth::is_dynamic_label(S0.at<uint8_t>(v, u))) {
            const double e = error_at(Xw, u, v, true);
            if (e >= 0) err_static += e, ++n_static;
            const Eigen::Vector3d Xs = P0.R * (1.5 * z * Ki * Eigen::Vector3d(u, v, 1)) + P0.C;
            const double es = error_at(Xs, u, v, false);
            if (e >= 0 && es >= 0) err_scaled += es, ++n_scaled;
          } else if (moving.count(id)) {
            const double e = error_at(Xw, u, v, false);  // as if the object had not moved
            if (e >= 0) err_cam += e, ++n_cam;
            Eigen::Matrix3d Ra, Rb;
            Eigen::Vector3d pa, pb;
            track_pose(*by_id[id], t, Ra, pa);
            track_pose(*by_id[id], t + 1, Rb, pb);
            const Eigen::Vector3d Xm = Rb * (Ra.transpose() * (Xw - pa)) + pb;  // its true motion
            const double et = error_at(Xm, u, v, true);
            if (et >= 0) err_true += et, ++n_true;
          }
        }
      }
    }
  }
  err_static /= n_static, err_scaled /= n_scaled, err_cam /= n_cam, err_true /= n_true;
  WARN("static " << err_static << " (" << n_static << " px), depth x1.5 " << err_scaled
                 << "; moving objects: camera motion only " << err_cam << " (" << n_cam
                 << " px), with their true motion " << err_true << " (" << n_true << " px)");
  CHECK(n_static > 100000);
  CHECK(n_cam > 2000);
  CHECK(err_static < 0.02);
  CHECK(err_true < 0.03);
  CHECK(err_scaled > 2 * err_static);
  CHECK(err_cam > 4 * err_static);
  fs::remove_all(d);
}

TEST_CASE("synth: bad options are refused with the option named", "[synth]") {
  SynthOptions o = small(fresh_dir("bad"), 1, 1);
  CHECK_THROWS_WITH(dd::synth::render_dataset(o), Catch::Contains("frames must be >= 2, got 1"));
  o.frames = 2;
  o.supersample = 0;
  CHECK_THROWS_WITH(dd::synth::render_dataset(o),
                    Catch::Contains("supersample must be in [1, 8], got 0"));
}
