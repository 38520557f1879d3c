#include "dynamicdepth/data/kitti.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

#include "core/error.h"
#include "dynamicdepth/data/image_io.h"
#include "geometry/pose.h"

namespace dd::data {

namespace fs = std::filesystem;

namespace {

bool parse_numbers(const std::string& text, std::vector<double>& out) {
  std::istringstream s(text);
  out.clear();
  std::string w;
  while (s >> w) {
    char* end = nullptr;
    const double x = std::strtod(w.c_str(), &end);
    if (end == w.c_str() || *end != '\0') return false;
    out.push_back(x);
  }
  return true;
}

const std::vector<double>& need(const std::map<std::string, std::vector<double>>& calib,
                                const std::string& key, size_t n, const std::string& path) {
  const auto it = calib.find(key);
  if (it == calib.end()) throw_error("kitti: calibration ", path, ": no line ", key);
  if (it->second.size() != n) {
    throw_error("kitti: calibration ", path, ": line ", key, " has ", it->second.size(),
                " numbers, expected ", n);
  }
  return it->second;
}

std::string frame_name(int64_t n) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%010lld", static_cast<long long>(n));
  return buf;
}

std::string replace_all(std::string s, const std::string& key, const std::string& value) {
  for (size_t at = s.find(key); at != std::string::npos; at = s.find(key, at + value.size())) {
    s.replace(at, key.size(), value);
  }
  return s;
}

bool is_date_folder(const std::string& s) {
  if (s.size() != 10 || s[4] != '_' || s[7] != '_') return false;
  for (size_t i : {0, 1, 2, 3, 5, 6, 8, 9}) {
    if (!std::isdigit(static_cast<unsigned char>(s[i]))) return false;
  }
  return true;
}

}  // namespace

std::map<std::string, std::vector<double>> read_kitti_calib_file(const std::string& path) {
  std::ifstream f(path);
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) throw_error("kitti: calibration ", path, ": missing file");
  if (!f) throw_error("kitti: calibration ", path, ": cannot be read");
  std::map<std::string, std::vector<double>> out;
  std::vector<double> numbers;
  for (std::string line; std::getline(f, line);) {
    const size_t colon = line.find(':');
    if (colon == std::string::npos) continue;
    if (parse_numbers(line.substr(colon + 1), numbers)) out[line.substr(0, colon)] = numbers;
  }
  return out;
}

geometry::Intrinsics KittiCamera::intrinsics() const {
  return geometry::Intrinsics::from_pixels(P_rect(0, 0), P_rect(0, 2), P_rect(1, 1), P_rect(1, 2),
                                           width, height);
}

KittiCamera read_kitti_camera(const std::string& path, int cam) {
  DD_CHECK(cam >= 0 && cam <= 3, "kitti: camera must be 0..3, got ", cam);
  const auto calib = read_kitti_calib_file(path);
  const std::string c = "0" + std::to_string(cam);
  KittiCamera k;
  k.cam = cam;
  const auto& P = need(calib, "P_rect_" + c, 12, path);
  const auto& S = need(calib, "S_rect_" + c, 2, path);
  const auto& R = need(calib, "R_rect_00", 9, path);
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 4; ++j) k.P_rect(i, j) = P[size_t(4 * i + j)];
    for (int j = 0; j < 3; ++j) k.R_rect_00(i, j) = R[size_t(3 * i + j)];
  }
  k.width = int64_t(std::lround(S[0]));
  k.height = int64_t(std::lround(S[1]));
  if (k.width <= 0 || k.height <= 0 || k.P_rect(0, 0) <= 0 || k.P_rect(1, 1) <= 0) {
    throw_error("kitti: calibration ", path, ": camera ", c, " has size ", k.width, "x", k.height,
                " and focal lengths ", k.P_rect(0, 0), ", ", k.P_rect(1, 1), " (must be positive)");
  }
  return k;
}

Eigen::Matrix4d read_kitti_rigid(const std::string& path) {
  const auto calib = read_kitti_calib_file(path);
  const auto& R = need(calib, "R", 9, path);
  const auto& T = need(calib, "T", 3, path);
  Eigen::Matrix4d M = Eigen::Matrix4d::Identity();
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) M(i, j) = R[size_t(3 * i + j)];
    M(i, 3) = T[size_t(i)];
  }
  return M;
}

Matrix34d velo_to_image(const KittiCamera& camera, const Eigen::Matrix4d& velo_to_cam) {
  Eigen::Matrix4d R_rect = Eigen::Matrix4d::Identity();
  R_rect.topLeftCorner<3, 3>() = camera.R_rect_00;
  return camera.P_rect * R_rect * velo_to_cam;
}

std::vector<float> read_velodyne_bin(const std::string& path) {
  require_file(path, "kitti: velodyne scan");
  std::ifstream f(path, std::ios::binary);
  if (!f) throw_error("kitti: velodyne scan ", path, ": cannot be read");
  f.seekg(0, std::ios::end);
  const std::streamoff bytes = f.tellg();
  f.seekg(0);
  if (bytes % 16 != 0) {
    throw_error("kitti: velodyne scan ", path, ": size ", bytes,
                " bytes is not a whole number of (x, y, z, r) float32 points");
  }
  std::vector<float> pts(size_t(bytes / 4));
  if (!f.read(reinterpret_cast<char*>(pts.data()), bytes)) {
    throw_error("kitti: velodyne scan ", path, ": cannot be read");
  }
  return pts;
}

std::vector<float> velodyne_depth_map(const float* points, int64_t num_points, const Matrix34d& P,
                                      int64_t width, int64_t height, VelodyneDepth kind) {
  std::vector<float> depth(size_t(width * height), 0.f);
  std::vector<uint8_t> hit(depth.size(), 0);
  for (int64_t i = 0; i < num_points; ++i) {
    const double x = points[4 * i], y = points[4 * i + 1], z = points[4 * i + 2];
    if (!(x >= 0)) continue;  // behind the velodyne (its x axis points forward)
    const Eigen::Vector3d p = P * Eigen::Vector4d(x, y, z, 1.0);
    const double u = p[0] / p[2], v = p[1] / p[2];
    if (!std::isfinite(u) || !std::isfinite(v)) continue;
    // numpy's np.round (half to even, which nearbyint does in the default rounding mode), then
    // the devkit's -1 (its MATLAB origin).
    const double ui = std::nearbyint(u) - 1, vi = std::nearbyint(v) - 1;
    if (ui < 0 || vi < 0 || ui >= double(width) || vi >= double(height)) continue;
    const size_t q = size_t(vi) * size_t(width) + size_t(ui);
    const float d = float(kind == VelodyneDepth::kForwardX ? x : p[2]);
    if (!hit[q] || d < depth[q]) depth[q] = d;  // several points on a pixel: the nearest wins
    hit[q] = 1;
  }
  for (float& d : depth) d = std::max(d, 0.f);
  return depth;
}

OxtsPacket read_oxts(const std::string& path) {
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) throw_error("kitti: oxts record ", path, ": missing file");
  std::ifstream f(path);
  std::string line;
  std::vector<double> v;
  if (!f || !std::getline(f, line) || !parse_numbers(line, v) || v.size() < 6) {
    throw_error("kitti: oxts record ", path,
                ": expected at least 6 numbers (lat lon alt roll pitch ",
                "yaw ...) on its first line");
  }
  return OxtsPacket{v[0], v[1], v[2], v[3], v[4], v[5]};
}

Eigen::Matrix4d oxts_imu_to_world(const OxtsPacket& o, double scale) {
  const double er = 6378137.0;  // earth radius (m), as in the KITTI devkit
  const double pi = 3.14159265358979323846;
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T(0, 3) = scale * o.lon * pi * er / 180.0;
  T(1, 3) = scale * er * std::log(std::tan((90.0 + o.lat) * pi / 360.0));
  T(2, 3) = o.alt;
  T.topLeftCorner<3, 3>() = (Eigen::AngleAxisd(o.yaw, Eigen::Vector3d::UnitZ()) *
                             Eigen::AngleAxisd(o.pitch, Eigen::Vector3d::UnitY()) *
                             Eigen::AngleAxisd(o.roll, Eigen::Vector3d::UnitX()))
                                .toRotationMatrix();
  return T;
}

Eigen::Matrix4d imu_to_camera(const KittiCamera& camera, const Eigen::Matrix4d& velo_to_cam,
                              const Eigen::Matrix4d& imu_to_velo) {
  Eigen::Matrix4d R_rect = Eigen::Matrix4d::Identity();
  R_rect.topLeftCorner<3, 3>() = camera.R_rect_00;
  // P_rect_0c = K [I | t_c]: the rectified cameras differ by a translation only.
  Eigen::Matrix4d T_c = Eigen::Matrix4d::Identity();
  T_c.topRightCorner<3, 1>() = camera.P_rect.leftCols<3>().inverse() * camera.P_rect.col(3);
  return T_c * R_rect * velo_to_cam * imu_to_velo;
}

std::vector<Eigen::Matrix4d> kitti_poses_from_oxts(const std::vector<OxtsPacket>& packets,
                                                   const OxtsPacket& origin,
                                                   const Eigen::Matrix4d& imu_to_cam) {
  const double scale = std::cos(origin.lat * 3.14159265358979323846 / 180.0);
  const Eigen::Matrix4d W0_inv = geometry::invert_rigid(oxts_imu_to_world(origin, scale));
  const Eigen::Matrix4d cam_to_imu = geometry::invert_rigid(imu_to_cam);
  std::vector<Eigen::Matrix4d> out;
  for (const OxtsPacket& p : packets) {
    out.push_back(imu_to_cam * W0_inv * oxts_imu_to_world(p, scale) * cam_to_imu);
  }
  return out;
}

CropBox garg_crop(int64_t height, int64_t width) {
  const double h = double(height), w = double(width);
  // numpy's astype(np.int32) truncates toward zero.
  return CropBox{int64_t(0.40810811 * h), int64_t(0.99189189 * h), int64_t(0.03594771 * w),
                 int64_t(0.96405229 * w)};
}

std::vector<KittiFrameRef> read_kitti_split(const std::string& path) {
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) throw_error("kitti: split file ", path, ": missing file");
  std::ifstream f(path);
  if (!f) throw_error("kitti: split file ", path, ": cannot be read");
  std::vector<KittiFrameRef> out;
  int line_no = 0;
  for (std::string line; std::getline(f, line);) {
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    const auto w = split_whitespace(line);
    if (w.empty()) continue;
    KittiFrameRef r;
    r.line = line_no;
    r.text = line;
    char* end = nullptr;
    const long long n = w.size() >= 2 ? std::strtoll(w[1].c_str(), &end, 10) : -1;
    const bool number_ok = w.size() >= 2 && end != w[1].c_str() && *end == '\0' && n >= 0;
    const bool side_ok = w.size() == 2 || (w.size() == 3 && (w[2] == "l" || w[2] == "r"));
    if (!number_ok || !side_ok) {
      throw_error("kitti: split file ", path, ": line ", line_no, " (\"", line,
                  "\"): expected 'YYYY_MM_DD/YYYY_MM_DD_drive_XXXX_sync frame l|r'");
    }
    r.drive = w[0];
    while (!r.drive.empty() && r.drive.back() == '/') r.drive.pop_back();
    r.frame = n;
    r.cam = (w.size() == 3 && w[2] == "r") ? 3 : 2;
    out.push_back(r);
  }
  return out;
}

KittiRawDataset::KittiRawDataset(const KittiOptions& o) : Dataset("kitti", o), kopt_(o) {
  std::error_code ec;
  if (!fs::is_directory(o.root, ec)) fail("root " + o.root + ": missing folder");
  const fs::path root(o.root);

  std::vector<KittiFrameRef> refs;
  const bool from_split = !o.split_file.empty();
  if (from_split) {
    refs = read_kitti_split(o.split_file);
  } else {
    // Every frame of every drive that has all of its neighbours.
    std::vector<fs::path> dates;
    for (const auto& e : fs::directory_iterator(root)) {
      if (e.is_directory() && is_date_folder(e.path().filename().string()))
        dates.push_back(e.path());
    }
    std::sort(dates.begin(), dates.end());
    for (const fs::path& date : dates) {
      std::vector<fs::path> drives;
      for (const auto& e : fs::directory_iterator(date)) {
        const std::string n = e.path().filename().string();
        if (e.is_directory() && n.size() > 5 && n.compare(n.size() - 5, 5, "_sync") == 0) {
          drives.push_back(e.path());
        }
      }
      std::sort(drives.begin(), drives.end());
      for (const fs::path& drive : drives) {
        for (int cam : o.cams) {
          const fs::path dir = drive / ("image_0" + std::to_string(cam)) / "data";
          if (!fs::is_directory(dir, ec)) continue;
          std::set<int64_t> frames;
          for (const auto& e : fs::directory_iterator(dir)) {
            if (e.path().extension() != o.image_ext) continue;
            const std::string stem = e.path().stem().string();
            char* end = nullptr;
            const long long n = std::strtoll(stem.c_str(), &end, 10);
            if (end != stem.c_str() && *end == '\0') frames.insert(n);
          }
          for (int64_t n : frames) {
            bool all = true;
            for (int off : o.offsets) all = all && frames.count(n + off);
            if (!all) continue;
            KittiFrameRef r;
            r.drive = date.filename().string() + "/" + drive.filename().string();
            r.frame = n;
            r.cam = cam;
            refs.push_back(r);
          }
        }
      }
    }
    if (refs.empty()) {
      std::string dirs, offsets;
      for (int cam : o.cams)
        dirs += (dirs.empty() ? "image_0" : " or image_0") + std::to_string(cam);
      for (int off : o.offsets)
        if (off != 0) offsets += (offsets.empty() ? "" : ", ") + std::to_string(off);
      fail("root " + o.root + ": no frame that has its neighbours (offsets " + offsets +
           ") under YYYY_MM_DD/*_sync/" + dirs + "/data/*" + o.image_ext);
    }
  }

  std::map<std::string, KittiCamera> cameras;
  std::map<std::string, Eigen::Matrix4d> velo_to_cam, imu_to_velo;
  std::map<std::string, OxtsPacket> oxts;
  auto camera_of = [&](const std::string& date, int cam) -> const KittiCamera& {
    const std::string key = date + "/" + std::to_string(cam);
    auto it = cameras.find(key);
    if (it == cameras.end()) {
      it =
          cameras
              .emplace(key, read_kitti_camera((root / date / "calib_cam_to_cam.txt").string(), cam))
              .first;
    }
    return it->second;
  };
  auto rigid_of = [&](std::map<std::string, Eigen::Matrix4d>& cache, const std::string& date,
                      const char* file) -> const Eigen::Matrix4d& {
    auto it = cache.find(date);
    if (it == cache.end())
      it = cache.emplace(date, read_kitti_rigid((root / date / file).string())).first;
    return it->second;
  };
  auto oxts_of = [&](const std::string& path) -> const OxtsPacket& {
    auto it = oxts.find(path);
    if (it == oxts.end()) it = oxts.emplace(path, read_oxts(path)).first;
    return it->second;
  };

  for (const KittiFrameRef& r : refs) {
    const std::string where = from_split ? "split file " + o.split_file + ": line " +
                                               std::to_string(r.line) + " (\"" + r.text + "\"): "
                                         : std::string();
    const std::string date = fs::path(r.drive).begin()->string();
    const std::string drive_name = fs::path(r.drive).filename().string();
    const fs::path drive_dir = root / r.drive;
    const std::string cam_dir = "image_0" + std::to_string(r.cam);
    const KittiCamera& camera = camera_of(date, r.cam);

    SampleSpec s;
    s.sequence = r.drive + "/" + cam_dir;
    s.frame = r.frame;
    s.image_width = camera.width;
    s.image_height = camera.height;
    s.crop_height = camera.height;
    s.intrinsics = camera.intrinsics();
    s.size_source = "S_rect_0" + std::to_string(r.cam) + " of " +
                    (root / date / "calib_cam_to_cam.txt").string();
    for (int off : o.offsets) {
      const int64_t n = r.frame + off;
      FrameSpec f;
      f.image = (drive_dir / cam_dir / "data" / (frame_name(n) + o.image_ext)).string();
      if (from_split && (n < 0 || !fs::is_regular_file(f.image, ec))) {
        fail(where + "image " + f.image + ": missing file" +
             (off != 0 ? " (frame " + std::to_string(n) + ", offset " + std::to_string(off) + ")"
                       : ""));
      }
      f.mask = mask_path(o.root, f.image);
      s.frames.push_back(f);
    }
    if (o.load_depth) {
      DepthSpec& d = s.depth;
      d.width = camera.width;
      d.height = camera.height;
      if (o.depth_source == KittiDepthSource::Velodyne) {
        d.kind = DepthKind::Velodyne;
        d.path = (drive_dir / "velodyne_points" / "data" / (frame_name(r.frame) + ".bin")).string();
        d.P_velo_to_image =
            velo_to_image(camera, rigid_of(velo_to_cam, date, "calib_velo_to_cam.txt"));
      } else {
        d.kind = DepthKind::Png16;
        std::string p = o.png_depth_template;
        p = replace_all(p, "{root}", o.root);
        p = replace_all(p, "{date}", date);
        p = replace_all(p, "{drive}", drive_name);
        p = replace_all(p, "{cam}", std::to_string(r.cam));
        p = replace_all(p, "{frame}", frame_name(r.frame));
        d.path = p;
      }
      if (from_split && !fs::is_regular_file(d.path, ec)) {
        fail(where + (d.kind == DepthKind::Velodyne ? "velodyne scan " : "depth ") + d.path +
             ": missing file");
      }
    }
    auto oxts_path = [&](int64_t n) {
      return (drive_dir / "oxts" / "data" / (frame_name(n) + ".txt")).string();
    };
    // poses_if_present: this sample's poses only if the drive has the files they come from.
    auto poses_present = [&]() {
      if (!fs::is_regular_file(root / date / "calib_imu_to_velo.txt", ec) ||
          !fs::is_regular_file(root / date / "calib_velo_to_cam.txt", ec))
        return false;
      for (int off : o.offsets)
        if (!fs::is_regular_file(oxts_path(r.frame + off), ec)) return false;
      return true;
    };
    if (o.load_poses || (o.poses_if_present && poses_present())) {
      const Eigen::Matrix4d imu_to_cam =
          imu_to_camera(camera, rigid_of(velo_to_cam, date, "calib_velo_to_cam.txt"),
                        rigid_of(imu_to_velo, date, "calib_imu_to_velo.txt"));
      std::vector<OxtsPacket> packets;
      for (int off : o.offsets) packets.push_back(oxts_of(oxts_path(r.frame + off)));
      const std::string first = oxts_path(0);
      const OxtsPacket origin = fs::is_regular_file(first, ec) ? oxts_of(first) : packets.front();
      s.cam_to_world = kitti_poses_from_oxts(packets, origin, imu_to_cam);
    }
    specs_.push_back(std::move(s));
  }
  validate();
}

}  // namespace dd::data
