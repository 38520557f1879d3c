// KITTI raw loader on the fixture tests/data/kitti_raw (frames 0-2 of drive 2011_09_26_0023 in the
// exact raw layout) and on broken copies of it that the tests write themselves.
#include <catch2/catch.hpp>

#include <Eigen/LU>
#include <cmath>
#include <fstream>
#include <sstream>

#include "data_test_util.h"
#include "dynamicdepth/data/image_io.h"
#include "dynamicdepth/data/kitti.h"
#include "geometry/pose.h"

using namespace dd::data;
using dd_test::TempDir;
namespace fs = std::filesystem;

namespace {

const std::string kRoot = std::string(DD_TEST_DATA_DIR) + "/kitti_raw";
const std::string kDate = kRoot + "/2011_09_26";
const std::string kDrive = kDate + "/2011_09_26_drive_0023_sync";
const std::string kDepthPng = "{root}/{date}/{drive}/proj_depth/velodyne/image_0{cam}/{frame}.png";

// The calibration of the fixture: P_rect_02 = [721.5377 0 609.5593 44.85728; 0 721.5377 172.854
// 0.2163791; 0 0 1 0.002745884], S_rect_02 = 1242 x 375.
constexpr double kFx = 721.5377, kCx = 609.5593, kFy = 721.5377, kCy = 172.854;

KittiOptions fixture_options() {
  KittiOptions o;
  o.root = kRoot;
  o.width = 416;
  o.height = 128;
  return o;
}

// A KITTI tree with the fixture's calibration and `frames` images of width x height.
void make_tree(const fs::path& root, int frames, int width = 1242, int height = 375) {
  fs::create_directories(root / "2011_09_26");
  for (const char* f : {"calib_cam_to_cam.txt", "calib_velo_to_cam.txt", "calib_imu_to_velo.txt"}) {
    fs::copy_file(fs::path(kDate) / f, root / "2011_09_26" / f);
  }
  const fs::path data = root / "2011_09_26/2011_09_26_drive_0023_sync/image_02/data";
  for (int i = 0; i < frames; ++i) {
    char name[32];
    std::snprintf(name, sizeof name, "%010d.png", i);
    dd_test::write_png(data / name, cv::Mat(height, width, CV_8UC3, cv::Scalar(i * 40, 90, 200)));
  }
}

std::string image_path(const fs::path& root, int i) {
  char name[32];
  std::snprintf(name, sizeof name, "%010d.png", i);
  return (root / "2011_09_26/2011_09_26_drive_0023_sync/image_02/data" / name).string();
}

}  // namespace

TEST_CASE("kitti: calibration gives K of camera 2 and the size from S_rect_02", "[kitti]") {
  const KittiCamera cam = read_kitti_camera(kDate + "/calib_cam_to_cam.txt", 2);
  CHECK(cam.width == 1242);
  CHECK(cam.height == 375);
  CHECK(cam.P_rect(0, 0) == Approx(kFx));
  CHECK(cam.P_rect(0, 3) == Approx(44.85728));
  const auto in = cam.intrinsics();
  CHECK(in.fx == Approx(kFx / 1242));  // 0.58095: Monodepth2's hard-coded 0.58
  CHECK(in.cx == Approx(kCx / 1242));
  CHECK(in.fy == Approx(kFy / 375));  // 1.92410: Monodepth2's 1.92
  CHECK(in.cy == Approx(kCy / 375));
  // The shared set's image_02/cam.txt (the pixel K) says the same.
  std::ifstream f(kDrive + "/image_02/cam.txt");
  double k[9];
  for (double& x : k) f >> x;
  CHECK(k[0] == Approx(kFx));
  CHECK(k[2] == Approx(kCx));
  CHECK(k[5] == Approx(kCy));
}

TEST_CASE("kitti: intrinsics scaled to the training size and each pyramid level", "[kitti]") {
  KittiRawDataset ds(fixture_options());
  // Three frames on disk and offsets {-1, 0, 1}: one sample, target frame 1.
  REQUIRE(ds.size() == 1);
  CHECK(ds.spec(0).frame == 1);
  CHECK(ds.spec(0).sequence == "2011_09_26/2011_09_26_drive_0023_sync/image_02");
  dd::Generator rng(0);
  const Sample s = ds.get(0, rng);
  REQUIRE(s.frames.shape() == dd::Shape{3, 3, 128, 416});
  CHECK(s.target == 1);
  for (int level = 0; level < 4; ++level) {
    // Level s: fx = (fx_px / 1242) * 416 / 2^s, cy = (cy_px / 375) * 128 / 2^s.
    const double W = 416.0 / (1 << level), H = 128.0 / (1 << level);
    const dd::Tensor& K = s.K[size_t(level)];
    REQUIRE(K.shape() == dd::Shape{4, 4});
    CHECK(K.at({0, 0}) == Approx(kFx / 1242 * W));
    CHECK(K.at({0, 2}) == Approx(kCx / 1242 * W));
    CHECK(K.at({1, 1}) == Approx(kFy / 375 * H));
    CHECK(K.at({1, 2}) == Approx(kCy / 375 * H));
    CHECK(K.at({3, 3}) == 1.f);
    // inv_K K = I.
    const dd::Tensor& iK = s.inv_K[size_t(level)];
    for (int i = 0; i < 4; ++i) {
      for (int j = 0; j < 4; ++j) {
        double sum = 0;
        for (int m = 0; m < 4; ++m) sum += iK.at({i, m}) * K.at({m, j});
        CHECK(sum == Approx(i == j ? 1.0 : 0.0).margin(1e-6));
      }
    }
  }
  // Level 0 at 416x128: fx = 241.68 px, the KITTI value every Monodepth2-style model sees.
  CHECK(s.K[0].at({0, 0}) == Approx(241.676).epsilon(1e-4));
  // Images in [0, 1]; the un-augmented sample shares one tensor for frames and frames_aug.
  const auto v = s.frames.to_vector();
  CHECK(*std::min_element(v.begin(), v.end()) >= 0.f);
  CHECK(*std::max_element(v.begin(), v.end()) <= 1.f);
  CHECK(s.frames_aug.data() == s.frames.data());
  CHECK_FALSE(s.has_masks);
  CHECK_FALSE(s.has_depth);
  CHECK_FALSE(s.has_poses);
}

TEST_CASE("kitti: the target frame is the area-resized image, RGB order", "[kitti]") {
  KittiRawDataset ds(fixture_options());
  dd::Generator rng(0);
  const Sample s = ds.get(0, rng);
  cv::Mat bgr = cv::imread(kDrive + "/image_02/data/0000000001.png");
  cv::Mat small;
  cv::resize(bgr, small, cv::Size(416, 128), 0, 0, cv::INTER_AREA);
  for (auto [v, u] : {std::pair{0, 0}, {64, 200}, {127, 415}, {90, 33}}) {
    const cv::Vec3b px = small.at<cv::Vec3b>(v, u);
    CHECK(s.frames.at({1, 0, v, u}) == Approx(px[2] / 255.0).margin(1e-6));  // R
    CHECK(s.frames.at({1, 1, v, u}) == Approx(px[1] / 255.0).margin(1e-6));  // G
    CHECK(s.frames.at({1, 2, v, u}) == Approx(px[0] / 255.0).margin(1e-6));  // B
  }
}

TEST_CASE("kitti: LiDAR depth PNG read in metres at its original size", "[kitti]") {
  KittiOptions o = fixture_options();
  o.load_depth = true;
  o.depth_source = KittiDepthSource::Png;
  o.png_depth_template = kDepthPng;
  KittiRawDataset ds(o);
  dd::Generator rng(0);
  const Sample s = ds.get(0, rng);
  REQUIRE(s.has_depth);
  REQUIRE(s.depth_gt.shape() == dd::Shape{1, 375, 1242});  // not resized: evaluation resizes
  // Raw 16-bit values of frame 1 (read once with OpenCV): metres = value / 256.
  CHECK(s.depth_gt.at({0, 234, 973}) == Approx(4279 / 256.0));  // 16.71 m
  CHECK(s.depth_gt.at({0, 302, 585}) == Approx(2445 / 256.0));  // 9.55 m
  CHECK(s.depth_gt.at({0, 319, 488}) == Approx(2169 / 256.0));  // 8.47 m
  CHECK(s.depth_gt.at({0, 0, 0}) == 0.f);                       // no LiDAR above the horizon
  int64_t valid = 0;
  for (float d : s.depth_gt.to_vector()) valid += d > 0;
  CHECK(valid == 19201);  // about 19,000 returns per frame (shared data README)
}

TEST_CASE("kitti: Garg crop box", "[kitti]") {
  // 375 x 1242: rows int(0.40810811 * 375) = 153 .. int(0.99189189 * 375) = 371, columns
  // int(0.03594771 * 1242) = 44 .. int(0.96405229 * 1242) = 1197 (Monodepth2's numbers).
  const CropBox b = garg_crop(375, 1242);
  CHECK(b.top == 153);
  CHECK(b.bottom == 371);
  CHECK(b.left == 44);
  CHECK(b.right == 1197);
  // Another date's size (1241 x 376 on 2011_10_03).
  const CropBox c = garg_crop(376, 1241);
  CHECK(c.top == 153);
  CHECK(c.bottom == 372);
  CHECK(c.left == 44);
  CHECK(c.right == 1196);
}

TEST_CASE("kitti: velodyne projection keeps points in front, nearest wins, devkit rounding",
          "[kitti]") {
  // P maps velodyne (x forward, y left, z up) to the camera (x right, y down, z forward) and
  // projects with fx = fy = 100, cx = 50, cy = 40: u = 50 - 100 y / x, v = 40 - 100 z / x.
  Matrix34d P;
  P << 50, -100, 0, 0,  //
      40, 0, -100, 0,   //
      1, 0, 0, 0;
  const std::vector<float> pts = {
      10, 0,       0,  0.5f,  // u 50, v 40 -> pixel (49, 39) after the devkit's -1, depth 10
      5,  0,       0,  0.5f,  // the same pixel, nearer: wins with depth 5
      -3, 0,       0,  0.5f,  // behind the sensor: dropped
      20, -2,      -1, 0.5f,  // u 60, v 45 -> (59, 44), depth 20
      10, -100,    0,  0.5f,  // u 1050: outside, dropped
      25, -0.125f, 0,  0.5f,  // u 50.5 exactly -> np.round half to even: 50 -> 49 (not 50)
      25, -0.375f, 0,  0.5f,  // u 51.5 exactly -> 52 -> 51: pixel (51, 39), depth 25
  };
  // This P's third row is velodyne x, so both kinds of depth agree here (the next test tells
  // them apart with a real rig).
  for (const VelodyneDepth kind : {VelodyneDepth::kForwardX, VelodyneDepth::kCameraZ}) {
    const std::vector<float> d = velodyne_depth_map(pts.data(), 7, P, 100, 80, kind);
    auto at = [&](int u, int v) { return d[size_t(v * 100 + u)]; };
    CHECK(at(49, 39) == 5.f);
    CHECK(at(50, 39) == 0.f);
    CHECK(at(59, 44) == 20.f);
    CHECK(at(51, 39) == 25.f);
    int valid = 0;
    for (float x : d) valid += x > 0;
    CHECK(valid == 3);
  }
}

TEST_CASE("kitti: velodyne .bin through the data set, with the drive's calibration", "[kitti]") {
  TempDir tmp;
  make_tree(tmp.path(), 3);
  // Points a car's LiDAR would see ahead: 10 m and 25 m in front, 1.5 m below the sensor.
  const std::vector<float> pts = {10, 0, -1.5f, 0.3f, 25, 2, -1.5f, 0.3f, -8, 0, -1.5f, 0.3f};
  const fs::path bin = tmp.path() / "2011_09_26/2011_09_26_drive_0023_sync/velodyne_points/data";
  fs::create_directories(bin);
  {
    std::ofstream f(bin / "0000000001.bin", std::ios::binary);
    f.write(reinterpret_cast<const char*>(pts.data()), std::streamsize(pts.size() * 4));
  }
  KittiOptions o;
  o.root = tmp.str();
  o.load_depth = true;
  KittiRawDataset ds(o);
  dd::Generator rng(0);
  const Sample s = ds.get(0, rng);
  REQUIRE(s.depth_gt.shape() == dd::Shape{1, 375, 1242});
  // Expected: the calibration chain P_rect_02 R_rect_00 [R|T] applied here by hand.
  const Matrix34d P = velo_to_image(read_kitti_camera(kDate + "/calib_cam_to_cam.txt", 2),
                                    read_kitti_rigid(kDate + "/calib_velo_to_cam.txt"));
  int found = 0;
  for (int i = 0; i < 2; ++i) {
    const Eigen::Vector3d p = P * Eigen::Vector4d(pts[4 * i], pts[4 * i + 1], pts[4 * i + 2], 1);
    const int u = int(std::nearbyint(p[0] / p[2])) - 1, v = int(std::nearbyint(p[1] / p[2])) - 1;
    // The ground truth is the point's velodyne x, as Monodepth2's export_gt_depth.py stores it
    // for the Eigen split (10 m and 25 m exactly); the camera's z would be about x - 0.29, since
    // the camera sits 0.27 m in front of the velodyne (T_z = -0.2718).
    CHECK(s.depth_gt.at({0, v, u}) == pts[4 * i]);
    CHECK(p[2] == Approx(pts[4 * i] - 0.29).margin(0.03));
    const std::vector<float> z =
        velodyne_depth_map(pts.data(), 3, P, 1242, 375, VelodyneDepth::kCameraZ);
    CHECK(z[size_t(v) * 1242 + size_t(u)] == Approx(p[2]));
    ++found;
  }
  int valid = 0;
  for (float x : s.depth_gt.to_vector()) valid += x > 0;
  CHECK(valid == found);  // the point behind the car is dropped
}

TEST_CASE("kitti: poses chained from oxts agree with GPS and with the images", "[kitti]") {
  KittiOptions o = fixture_options();
  o.load_poses = true;
  o.load_depth = true;
  o.depth_source = KittiDepthSource::Png;
  o.png_depth_template = kDepthPng;
  KittiRawDataset ds(o);
  dd::Generator rng(0);
  const Sample s = ds.get(0, rng);
  REQUIRE(s.has_poses);
  REQUIRE(s.gt_poses.shape() == dd::Shape{3, 4, 4});
  Eigen::Matrix4d T[3];
  for (int f = 0; f < 3; ++f) {
    for (int i = 0; i < 4; ++i) {
      for (int j = 0; j < 4; ++j) T[f](i, j) = s.gt_poses.at({f, i, j});
    }
  }
  CHECK(T[1].isIdentity(1e-6));
  // GPS displacement of the oxts records 0 -> 1, from latitude/longitude by hand: north
  // dlat R, east dlon R cos(lat), up dalt (R = 6378137 m).
  const OxtsPacket a = read_oxts(kDrive + "/oxts/data/0000000000.txt");
  const OxtsPacket b = read_oxts(kDrive + "/oxts/data/0000000001.txt");
  const double deg = 3.14159265358979323846 / 180, R = 6378137;
  const double dn = (b.lat - a.lat) * deg * R,
               de = (b.lon - a.lon) * deg * R * std::cos(a.lat * deg);
  const double gps = std::sqrt(dn * dn + de * de + (b.alt - a.alt) * (b.alt - a.alt));
  CHECK(gps == Approx(0.974).margin(0.002));
  // |t| of T_{1->0}: the camera moved 0.974 m (the lever arm turns by 0.002 rad: < 1 cm).
  CHECK(T[0].topRightCorner<3, 1>().norm() == Approx(gps).margin(0.01));
  // Driving forward: frame 0's camera sees target points further away (+z in camera 0).
  CHECK(T[0](2, 3) == Approx(gps).margin(0.02));
  CHECK(T[2](2, 3) < -0.8);  // 0.89 m the other way to frame 2

  // Photometric check at full resolution: carry each LiDAR point of frame 1 into frame 0 with
  // T_{1->0}; the colours must agree far better than with no motion, and best at the true scale.
  const cv::Mat I1 = cv::imread(kDrive + "/image_02/data/0000000001.png");
  const cv::Mat I0 = cv::imread(kDrive + "/image_02/data/0000000000.png");
  Eigen::Matrix3d K;
  K << kFx, 0, kCx, 0, kFy, kCy, 0, 0, 1;
  const Eigen::Matrix3d Kinv = K.inverse();
  auto error = [&](const Eigen::Matrix4d& M) {
    double e = 0;
    int n = 0;
    for (int v = 0; v < 375; ++v) {
      for (int u = 0; u < 1242; ++u) {
        const float d = s.depth_gt.at({0, v, u});
        if (d <= 0) continue;
        const Eigen::Vector3d X = double(d) * Kinv * Eigen::Vector3d(u, v, 1);
        const Eigen::Vector3d p = K * (M.topLeftCorner<3, 3>() * X + M.topRightCorner<3, 1>());
        const int ui = int(std::lround(p[0] / p[2])), vi = int(std::lround(p[1] / p[2]));
        if (ui < 0 || vi < 0 || ui >= 1242 || vi >= 375) continue;
        const cv::Vec3b x = I1.at<cv::Vec3b>(v, u), y = I0.at<cv::Vec3b>(vi, ui);
        for (int c = 0; c < 3; ++c) e += std::abs(int(x[c]) - int(y[c]));
        ++n;
      }
    }
    return e / n;
  };
  const double still = error(Eigen::Matrix4d::Identity()), moved = error(T[0]);
  // Measured: 122.5 still, 53.8 with the oxts pose (mean |dR| + |dG| + |dB| in 8-bit steps).
  CHECK(moved < 0.5 * still);
  for (double scale : {0.8, 1.2}) {
    Eigen::Matrix4d M = T[0];
    M.topRightCorner<3, 1>() *= scale;
    CHECK(error(M) > moved);
  }
  // The shared kitti_tiny's poses.txt does not fit these frames: its first step is 0.46 m with
  // 1.2 degrees of yaw, against 0.97 m (GPS, and vf = 8.74 m/s in the record) and 0.1 degrees;
  // warped with it the error is 112, barely better than no motion. Its first two poses:
  Eigen::Matrix4d P1 = Eigen::Matrix4d::Identity();
  P1 << 9.997620e-01, -3.365402e-03, -2.155695e-02, -2.842654e-02, 3.346873e-03, 9.999940e-01,
      -8.955841e-04, 7.587899e-03, 2.155983e-02, 8.232225e-04, 9.997672e-01, 4.605817e-01, 0, 0, 0,
      1;
  CHECK(error(P1) > 1.8 * moved);  // pose 0 is the identity: T_{1->0} = P1
}

TEST_CASE("kitti: Eigen split file lines", "[kitti]") {
  TempDir tmp;
  dd_test::write_text(tmp.path() / "split.txt",
                      "2011_09_26/2011_09_26_drive_0023_sync 1 l\n"
                      "2011_09_26/2011_09_26_drive_0023_sync 0000000001 r\n"
                      "\n");
  const auto refs = read_kitti_split((tmp.path() / "split.txt").string());
  REQUIRE(refs.size() == 2);
  CHECK(refs[0].drive == "2011_09_26/2011_09_26_drive_0023_sync");
  CHECK(refs[0].frame == 1);
  CHECK(refs[0].cam == 2);
  CHECK(refs[1].frame == 1);  // zero-padded numbers (Monodepth2's test_files.txt)
  CHECK(refs[1].cam == 3);

  // Through the data set, evaluation style: frames {-1, 0} and depth.
  dd_test::write_text(tmp.path() / "test.txt", "2011_09_26/2011_09_26_drive_0023_sync 2 l\n");
  KittiOptions o = fixture_options();
  o.split_file = (tmp.path() / "test.txt").string();
  o.offsets = {-1, 0};
  o.load_depth = true;
  o.depth_source = KittiDepthSource::Png;
  o.png_depth_template = kDepthPng;
  KittiRawDataset ds(o);
  REQUIRE(ds.size() == 1);
  dd::Generator rng(0);
  const Sample s = ds.get(0, rng);
  CHECK(s.frames.shape() == dd::Shape{2, 3, 128, 416});
  CHECK(s.target == 1);
  CHECK(s.frame == 2);
}

TEST_CASE("kitti: masks from PNG label maps or binary files", "[kitti]") {
  TempDir tmp;
  // Label map (Cityscapes train ids): car (13) on the left half, road (0) elsewhere; the mask of
  // an image lives at the image's path relative to the root under the mask folder.
  cv::Mat labels(375, 1242, CV_8UC1, cv::Scalar(0));
  labels(cv::Rect(0, 0, 621, 375)).setTo(13);
  cv::Mat binary(375, 1242, CV_8UC1, cv::Scalar(0));
  binary(cv::Rect(621, 0, 621, 375)).setTo(255);
  for (int i = 0; i < 3; ++i) {
    char name[128];
    std::snprintf(name, sizeof name,
                  "2011_09_26/2011_09_26_drive_0023_sync/image_02/data/%010d.png", i);
    dd_test::write_png(tmp.path() / "labels" / name, labels);
    dd_test::write_png(tmp.path() / "binary" / name, binary);
  }
  KittiOptions o = fixture_options();
  o.masks.dir = (tmp.path() / "labels").string();
  {
    KittiRawDataset ds(o);
    dd::Generator rng(0);
    const Sample s = ds.get(0, rng);
    REQUIRE(s.has_masks);
    REQUIRE(s.masks.shape() == dd::Shape{3, 1, 128, 416});
    CHECK(s.masks.at({0, 0, 64, 10}) == 1.f);
    CHECK(s.masks.at({2, 0, 64, 400}) == 0.f);
  }
  o.masks.dynamic_ids = {7};  // a set without 13: nothing dynamic
  {
    KittiRawDataset ds(o);
    dd::Generator rng(0);
    const Sample s = ds.get(0, rng);
    CHECK(s.masks.at({0, 0, 64, 10}) == 0.f);
  }
  o.masks.dir = (tmp.path() / "binary").string();
  o.masks.format = MaskFormat::Binary;
  {
    KittiRawDataset ds(o);
    dd::Generator rng(0);
    const Sample s = ds.get(0, rng);
    CHECK(s.masks.at({1, 0, 64, 10}) == 0.f);
    CHECK(s.masks.at({1, 0, 64, 400}) == 1.f);
    double sum = 0;
    for (float x : s.masks.to_vector()) sum += x;
    CHECK(sum == 3 * 128 * 208);  // right half of every frame
  }
}

// ---- bad data: every problem is found when the data set is opened, and named ----

TEST_CASE("kitti: a split line naming a missing frame fails at open", "[kitti][errors]") {
  TempDir tmp;
  dd_test::write_text(tmp.path() / "split.txt", "2011_09_26/2011_09_26_drive_0023_sync 5 l\n");
  KittiOptions o = fixture_options();
  o.split_file = (tmp.path() / "split.txt").string();
  CHECK_THROWS_WITH(KittiRawDataset(o),
                    Catch::Contains("kitti: split file " + o.split_file + ": line 1") &&
                        Catch::Contains("image_02/data/0000000004.png: missing file"));
  // The target exists but its next frame does not.
  dd_test::write_text(tmp.path() / "split.txt", "2011_09_26/2011_09_26_drive_0023_sync 2 l\n");
  CHECK_THROWS_WITH(KittiRawDataset(o),
                    Catch::Contains("0000000003.png: missing file (frame 3, offset 1)"));
  // A malformed line.
  dd_test::write_text(tmp.path() / "split.txt", "2011_09_26/2011_09_26_drive_0023_sync x l\n");
  CHECK_THROWS_WITH(KittiRawDataset(o),
                    Catch::Contains("line 1 (\"2011_09_26/2011_09_26_drive_0023_sync x l\"): "
                                    "expected 'YYYY_MM_DD/YYYY_MM_DD_drive_XXXX_sync frame l|r'"));
  // A missing split file.
  o.split_file = (tmp.path() / "nope.txt").string();
  CHECK_THROWS_WITH(KittiRawDataset(o), "kitti: split file " + o.split_file + ": missing file");
}

TEST_CASE("kitti: unreadable, truncated and wrongly sized images fail at open", "[kitti][errors]") {
  TempDir tmp;
  make_tree(tmp.path(), 3);
  KittiOptions o;
  o.root = tmp.str();
  const std::string img = image_path(tmp.path(), 2);
  dd_test::write_text(img, "this is not an image, just text in a .png file");
  CHECK_THROWS_WITH(KittiRawDataset(o), "kitti: image " + img + ": not a PNG or JPEG image");
  // A PNG cut after its signature.
  const std::string good = dd_test::read_all(image_path(tmp.path(), 1));
  dd_test::write_text(img, good.substr(0, 12));
  CHECK_THROWS_WITH(KittiRawDataset(o), "kitti: image " + img + ": truncated PNG header");
  dd_test::write_text(img, "");
  CHECK_THROWS_WITH(KittiRawDataset(o), "kitti: image " + img + ": empty file");
  // A valid PNG of the wrong size (as after a resize that broke the layout).
  dd_test::write_png(img, cv::Mat(375, 1000, CV_8UC3, cv::Scalar(1, 2, 3)));
  CHECK_THROWS_WITH(KittiRawDataset(o),
                    "kitti: image " + img + ": is 1000x375, expected 1242x375 (S_rect_02 of " +
                        (tmp.path() / "2011_09_26/calib_cam_to_cam.txt").string() + ")");
}

TEST_CASE("kitti: calibration without the needed line fails at open", "[kitti][errors]") {
  TempDir tmp;
  make_tree(tmp.path(), 3);
  const fs::path calib = tmp.path() / "2011_09_26/calib_cam_to_cam.txt";
  std::string text = dd_test::read_all(calib), kept;
  std::istringstream lines(text);
  for (std::string l; std::getline(lines, l);) {
    if (l.rfind("P_rect_02", 0) != 0) kept += l + "\n";
  }
  dd_test::write_text(calib, kept);
  KittiOptions o;
  o.root = tmp.str();
  CHECK_THROWS_WITH(KittiRawDataset(o),
                    "kitti: calibration " + calib.string() + ": no line P_rect_02");
  // A line with the wrong count of numbers.
  dd_test::write_text(calib, kept + "P_rect_02: 1 2 3\n");
  CHECK_THROWS_WITH(KittiRawDataset(o), "kitti: calibration " + calib.string() +
                                            ": line P_rect_02 has 3 numbers, expected 12");
  fs::remove(calib);
  CHECK_THROWS_WITH(KittiRawDataset(o), "kitti: calibration " + calib.string() + ": missing file");
}

TEST_CASE("kitti: missing depth, scans, masks and oxts fail at open", "[kitti][errors]") {
  TempDir tmp;
  make_tree(tmp.path(), 3);
  KittiOptions o;
  o.root = tmp.str();
  o.load_depth = true;  // velodyne: no .bin written
  CHECK_THROWS_WITH(KittiRawDataset(o),
                    Catch::Contains("kitti: velodyne scan ") &&
                        Catch::Contains("velodyne_points/data/0000000001.bin: missing file"));
  o.depth_source = KittiDepthSource::Png;
  o.png_depth_template = kDepthPng;
  CHECK_THROWS_WITH(KittiRawDataset(o), Catch::Contains("kitti: depth ") &&
                                            Catch::Contains("proj_depth/velodyne/image_02/"
                                                            "0000000001.png: missing file"));
  o.load_depth = false;
  o.load_poses = true;
  CHECK_THROWS_WITH(KittiRawDataset(o),
                    Catch::Contains("kitti: oxts record ") &&
                        Catch::Contains("oxts/data/0000000000.txt: missing file"));
  o.load_poses = false;
  {
    // poses_if_present: a drive without oxts opens, and its samples have no poses.
    KittiOptions maybe = o;
    maybe.poses_if_present = true;
    const KittiRawDataset ds(maybe);
    dd::Generator rng(0);
    CHECK_FALSE(ds.get(0, rng).has_poses);
  }
  o.masks.dir = (tmp.path() / "masks").string();
  CHECK_THROWS_WITH(KittiRawDataset(o),
                    "kitti: mask " + o.masks.dir +
                        "/2011_09_26/2011_09_26_drive_0023_sync/image_02/data/0000000000.png: "
                        "missing file");
  // A mask of neither the image size nor the training size.
  for (int i = 0; i < 3; ++i) {
    dd_test::write_png(
        fs::path(o.masks.dir) / fs::path(image_path(tmp.path(), i)).lexically_relative(tmp.path()),
        cv::Mat(100, 300, CV_8UC1, cv::Scalar(0)));
  }
  CHECK_THROWS_WITH(KittiRawDataset(o), Catch::Contains("is 300x100, expected the image size "
                                                        "1242x375 or the training size 416x128"));
  o.masks.dir.clear();
  o.root = (tmp.path() / "nothing").string();
  CHECK_THROWS_WITH(KittiRawDataset(o), "kitti: root " + o.root + ": missing folder");
  // A root whose drive has a single frame: no target has both of its neighbours.
  TempDir one;
  make_tree(one.path(), 1);
  o.root = one.str();
  CHECK_THROWS_WITH(KittiRawDataset(o), "kitti: root " + o.root +
                                            ": no frame that has its neighbours (offsets -1, 1) "
                                            "under YYYY_MM_DD/*_sync/image_02/data/*.png");
}

TEST_CASE("image_io: header probe reads PNG and JPEG sizes without decoding", "[kitti]") {
  TempDir tmp;
  dd_test::write_png(tmp.path() / "a.png", cv::Mat(7, 13, CV_16UC1, cv::Scalar(3)));
  const ImageInfo a = probe_image((tmp.path() / "a.png").string());
  CHECK(a.width == 13);
  CHECK(a.height == 7);
  CHECK(a.channels == 1);
  CHECK(a.bit_depth == 16);
  REQUIRE(cv::imwrite((tmp.path() / "b.jpg").string(), dd_test::pattern_bgr(33, 21, 1)));
  const ImageInfo b = probe_image((tmp.path() / "b.jpg").string());
  CHECK(b.width == 33);
  CHECK(b.height == 21);
  CHECK(b.channels == 3);
  CHECK(b.bit_depth == 8);
  CHECK_THROWS_WITH(probe_image((tmp.path() / "c.png").string(), "mask"),
                    "mask " + (tmp.path() / "c.png").string() + ": missing file");
}

TEST_CASE("image_io: a JPEG cut short is refused, not decoded with grey rows", "[kitti]") {
  TempDir tmp;
  const fs::path whole = tmp.path() / "whole.jpg", cut = tmp.path() / "cut.jpg";
  REQUIRE(cv::imwrite(whole.string(), dd_test::pattern_bgr(64, 48, 2)));
  CHECK(read_bgr8(whole.string()).size() == cv::Size(64, 48));
  // The first two thirds of the file: libjpeg would warn and OpenCV return 64x48 pixels anyway.
  const std::string bytes = dd_test::read_all(whole);
  dd_test::write_text(cut, bytes.substr(0, bytes.size() * 2 / 3));
  CHECK_THROWS_WITH(read_bgr8(cut.string()),
                    "image " + cut.string() +
                        ": truncated JPEG (it does not end with the end-of-image marker FF D9)");
  // Zero padding after the marker (some writers pad to a block) is a whole file.
  dd_test::write_text(tmp.path() / "padded.jpg", bytes + std::string(5, '\0'));
  CHECK(read_bgr8((tmp.path() / "padded.jpg").string()).size() == cv::Size(64, 48));
}
