// KITTI raw (Geiger et al.) in its published layout:
//   ROOT/YYYY_MM_DD/calib_cam_to_cam.txt      P_rect_0c (3x4), S_rect_0c (W H), R_rect_00
//   ROOT/YYYY_MM_DD/calib_velo_to_cam.txt     R, T (velodyne -> camera 0, unrectified)
//   ROOT/YYYY_MM_DD/calib_imu_to_velo.txt     R, T (GPS/IMU -> velodyne)
//   ROOT/YYYY_MM_DD/YYYY_MM_DD_drive_XXXX_sync/image_0c/data/NNNNNNNNNN.png   (c = 2 left, 3 right)
//   ROOT/YYYY_MM_DD/YYYY_MM_DD_drive_XXXX_sync/velodyne_points/data/NNNNNNNNNN.bin
//   ROOT/YYYY_MM_DD/YYYY_MM_DD_drive_XXXX_sync/oxts/data/NNNNNNNNNN.txt
// Split files (Eigen, Eigen-Zhou, Monodepth2's): "2011_09_26/2011_09_26_drive_0023_sync 5 l" lines
// (side l = camera 2, r = camera 3; the number may be zero-padded).
//
// Intrinsics come from P_rect_0c and the image size from S_rect_0c; each image is checked against
// that size at open. The images are resized whole (no crop) to the training size, so the
// normalised intrinsics are fx / W, cx / W, fy / H, cy / H of the full frame.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "dynamicdepth/data/dataset.h"
#include "geometry/camera.h"

namespace dd::data {

using Matrix34d = Eigen::Matrix<double, 3, 4>;

// "key: n1 n2 ..." lines of a KITTI calibration file (lines that are not all numbers, such as
// calib_time, are skipped). Throws "kitti: calibration <path>: missing file".
std::map<std::string, std::vector<double>> read_kitti_calib_file(const std::string& path);

// The rectified camera c (2 or 3) of a calib_cam_to_cam.txt. Throws "kitti: calibration <path>:
// no line P_rect_02" (or S_rect_02, R_rect_00), or "...: line P_rect_02 has 5 numbers, expected
// 12".
struct KittiCamera {
  int cam = 2;
  Matrix34d P_rect;                         // rectified projection of camera c (pixels)
  Eigen::Matrix3d R_rect_00;                // rectifying rotation of camera 0
  int64_t width = 0, height = 0;            // S_rect_0c
  geometry::Intrinsics intrinsics() const;  // normalised from P_rect and the size
};
KittiCamera read_kitti_camera(const std::string& calib_cam_to_cam, int cam);

// [R T; 0 1] from a calibration file's R (9) and T (3) lines (calib_velo_to_cam,
// calib_imu_to_velo).
Eigen::Matrix4d read_kitti_rigid(const std::string& path);

// Velodyne point -> image: P_rect_0c R_rect_00 [R|T]_velo_to_cam (3x4).
Matrix34d velo_to_image(const KittiCamera& camera, const Eigen::Matrix4d& velo_to_cam);

// The points of a velodyne .bin (x, y, z, reflectance float32 each). Throws naming the file when
// it is missing or its size is not a multiple of 16 bytes.
std::vector<float> read_velodyne_bin(const std::string& path);

// What a pixel of the velodyne depth map holds.
enum class VelodyneDepth {
  kForwardX,  // the point's velodyne x, its distance ahead of the sensor: Monodepth2's
              // export_gt_depth.py (generate_depth_map(..., vel_depth=True)), the ground truth of
              // the Eigen split that the papers' Table 1 is scored on
  kCameraZ,   // its depth in the rectified camera (generate_depth_map's default), about
              // x - 0.29 m on the 2011_09_26 rig: 3 % nearer at 10 m
};

// Monodepth2's generate_depth_map: points [N, 4] (x, y, z, r) in velodyne coordinates; keeps the
// points in front (x >= 0), projects them with P, rounds to pixel (round(u) - 1, round(v) - 1) as
// the KITTI devkit does, keeps those inside width x height, and at a pixel hit by several points
// keeps the nearest (by the depth it stores). Returns the depth in metres row-major
// [height, width], 0 = none.
std::vector<float> velodyne_depth_map(const float* points, int64_t num_points, const Matrix34d& P,
                                      int64_t width, int64_t height,
                                      VelodyneDepth kind = VelodyneDepth::kForwardX);

// One GPS/IMU record (oxts/data/N.txt: lat, lon, alt, roll, pitch, yaw, then velocities ...).
struct OxtsPacket {
  double lat = 0, lon = 0, alt = 0, roll = 0, pitch = 0, yaw = 0;
};
OxtsPacket read_oxts(const std::string& path);

// IMU-to-world of a packet (pykitti's pose_from_oxts_packet): Mercator x, y with the scale
// cos(lat_0) of the drive's first packet, z = altitude; R = Rz(yaw) Ry(pitch) Rx(roll).
Eigen::Matrix4d oxts_imu_to_world(const OxtsPacket& packet, double mercator_scale);

// IMU -> rectified camera c: T_c R_rect_00 [R|T]_velo_to_cam [R|T]_imu_to_velo, where T_c is the
// translation K^-1 P_rect_0c[:, 3] from rectified camera 0 to camera c.
Eigen::Matrix4d imu_to_camera(const KittiCamera& camera, const Eigen::Matrix4d& velo_to_cam,
                              const Eigen::Matrix4d& imu_to_velo);

// Camera-to-world poses of a drive's frames from their packets, the world being the camera at
// `origin` (packnet-sfm's odometry convention; Mercator scale from origin's latitude):
//   C_i = imu_to_cam  W_origin^-1  W_i  imu_to_cam^-1.
std::vector<Eigen::Matrix4d> kitti_poses_from_oxts(const std::vector<OxtsPacket>& packets,
                                                   const OxtsPacket& origin,
                                                   const Eigen::Matrix4d& imu_to_cam);

// A half-open pixel box: rows [top, bottom), columns [left, right).
struct CropBox {
  int64_t top = 0, bottom = 0, left = 0, right = 0;
};
// Garg's crop for the Eigen split (Monodepth2's evaluate_depth.py, truncating as numpy's astype):
// rows 0.40810811 h .. 0.99189189 h, columns 0.03594771 w .. 0.96405229 w.
CropBox garg_crop(int64_t height, int64_t width);

// One line of a split file.
struct KittiFrameRef {
  std::string drive;  // "2011_09_26/2011_09_26_drive_0023_sync"
  int64_t frame = 0;
  int cam = 2;  // l -> 2, r -> 3
  int line = 0;
  std::string text;
};
// Throws "kitti: split file <path>: missing file" or "...: line 3 ("..."): expected 'folder frame
// side'" for a malformed line.
std::vector<KittiFrameRef> read_kitti_split(const std::string& path);

enum class KittiDepthSource { Velodyne, Png };

struct KittiOptions : DatasetOptions {
  std::string root;
  std::string split_file;  // empty: every frame of every drive under root with all its neighbours
  std::vector<int> cams = {2};     // cameras used when there is no split file
  std::string image_ext = ".png";  // Monodepth2 users often convert to ".jpg"
  // Ground-truth depth when load_depth: projected velodyne scans, or 16-bit PNGs (metres x 256,
  // 0 = none) at png_depth_template, where {root}, {date}, {drive} (the _sync folder name), {cam}
  // and {frame} (10 digits) are replaced. The default is KITTI's annotated depth moved into the raw
  // tree; point it elsewhere for data_depth_annotated's own layout or the velodyne_raw PNGs.
  KittiDepthSource depth_source = KittiDepthSource::Velodyne;
  std::string png_depth_template =
      "{root}/{date}/{drive}/proj_depth/groundtruth/image_0{cam}/{frame}.png";
};

// Sample sequence "YYYY_MM_DD/..._sync/image_0c", frame = the number.
// Poses (load_poses) come from oxts, the world being camera c at the drive's frame 0 if its oxts
// record exists, else at the sample's first frame.
class KittiRawDataset : public Dataset {
 public:
  explicit KittiRawDataset(const KittiOptions& options);
  const KittiOptions& kitti_options() const { return kopt_; }

 private:
  KittiOptions kopt_;
};

}  // namespace dd::data
