#include "geometry/ply.h"

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <sstream>
#include <vector>

#include "core/error.h"
#include "core/file_io.h"
#include "geometry/project.h"

namespace dd::geometry {
namespace {

struct Point {
  float x, y, z;
  uint8_t rgb[3];
};

// The 4 bytes of f, least significant first (PLY's binary_little_endian on any host).
void put_le(char* dst, float f) {
  uint32_t bits;
  std::memcpy(&bits, &f, 4);
  for (int k = 0; k < 4; ++k) dst[k] = static_cast<char>((bits >> (8 * k)) & 0xFF);
}

uint8_t to_byte(float c) {
  return static_cast<uint8_t>(std::lround(std::clamp(c, 0.f, 1.f) * 255.f));
}

}  // namespace

int64_t write_ply(const std::string& path, const Tensor& depth, const Tensor& colour,
                  const Eigen::Matrix3d& K, bool binary) {
  DD_CHECK(depth.dim() >= 2, "write_ply: depth must end in [H, W], got ", depth.shape_str());
  const int64_t H = depth.size(-2), W = depth.size(-1), HW = H * W;
  DD_CHECK(depth.numel() == HW, "write_ply: depth must hold one map [1, 1, H, W], got ",
           depth.shape_str());
  DD_CHECK(
      !colour.defined() || (colour.dim() >= 3 && colour.numel() == 3 * HW && colour.size(-3) == 3 &&
                            colour.size(-2) == H && colour.size(-1) == W),
      "write_ply: colour must be [1, 3, H, W] with H, W = ", H, ", ", W, ", got ",
      colour.shape_str());
  const std::vector<float> d = depth.to_vector();
  const std::vector<float> c = colour.defined() ? colour.to_vector() : std::vector<float>();
  const Eigen::Matrix3d inv_K = K.inverse();
  std::vector<Point> points;
  for (int64_t v = 0; v < H; ++v) {
    for (int64_t u = 0; u < W; ++u) {
      const int64_t i = v * W + u;
      if (!(std::isfinite(d[i]) && d[i] > 0)) continue;
      const Eigen::Vector3d X = backproject(double(u), double(v), d[i], inv_K);
      Point p{float(X.x()), float(X.y()), float(X.z()), {128, 128, 128}};
      if (!c.empty()) {
        for (int k = 0; k < 3; ++k) p.rgb[k] = to_byte(c[k * HW + i]);
      }
      points.push_back(p);
    }
  }

  // Built in memory and written atomically: a failed write leaves no half a point cloud.
  std::ostringstream out(binary ? std::ios::binary | std::ios::out : std::ios::out);
  out << "ply\nformat " << (binary ? "binary_little_endian" : "ascii") << " 1.0\n"
      << "element vertex " << points.size() << "\n"
      << "property float x\nproperty float y\nproperty float z\n"
      << "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n";
  for (const Point& p : points) {
    if (binary) {
      char buf[15];
      put_le(buf, p.x);
      put_le(buf + 4, p.y);
      put_le(buf + 8, p.z);
      std::memcpy(buf + 12, p.rgb, 3);
      out.write(buf, sizeof(buf));
    } else {
      out << p.x << ' ' << p.y << ' ' << p.z << ' ' << int(p.rgb[0]) << ' ' << int(p.rgb[1]) << ' '
          << int(p.rgb[2]) << '\n';
    }
  }
  write_file_atomic(path, out.str());
  return static_cast<int64_t>(points.size());
}

}  // namespace dd::geometry
