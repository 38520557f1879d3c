// Tests of geometry/ply.h: what an ASCII and a binary file hold, and the error naming the file.
#include <catch2/catch.hpp>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include "geometry/camera.h"
#include "geometry/ply.h"

using dd::Tensor;
namespace geo = dd::geometry;

namespace {

std::string temp_path(const char* name) {
  return (std::filesystem::temp_directory_path() / name).string();
}

std::string read_all(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

}  // namespace

TEST_CASE("ply: a 2x3 depth map with one hole gives 5 points", "[geometry]") {
  // Depth 2 everywhere but pixel (u 1, v 0), which is 0 (no depth) and is skipped.
  const Tensor depth = Tensor::from_vector({2, 0, 2, 2, 2, 2}, {1, 1, 2, 3});
  const Tensor colour = Tensor::full({1, 3, 2, 3}, 1.f);
  Eigen::Matrix3d K;
  K << 2, 0, 1, 0, 2, 0.5, 0, 0, 1;  // fx = fy = 2, cx = 1, cy = 0.5
  const std::string path = temp_path("dd_test_ply_ascii.ply");
  CHECK(geo::write_ply(path, depth, colour, K) == 5);
  const std::string text = read_all(path);
  CHECK(text.find("format ascii 1.0\nelement vertex 5\n") != std::string::npos);
  // Pixel (0, 0) at depth 2: X = 2 (0 - 1) / 2 = -1, Y = 2 (0 - 0.5) / 2 = -0.5, Z = 2, white.
  CHECK(text.find("end_header\n-1 -0.5 2 255 255 255\n") != std::string::npos);
  std::remove(path.c_str());

  // Binary: the same header (binary format) and then 5 points of 3 floats + 3 bytes.
  const std::string bin = temp_path("dd_test_ply_binary.ply");
  CHECK(geo::write_ply(bin, depth, Tensor(), K, true) == 5);
  const std::string data = read_all(bin);
  const size_t end = data.find("end_header\n") + 11;
  CHECK(data.find("format binary_little_endian 1.0") != std::string::npos);
  CHECK(data.size() - end == 5 * 15);
  float x;
  std::memcpy(&x, data.data() + end, 4);  // x86 is little-endian, like the file
  CHECK(x == -1.f);
  CHECK(static_cast<unsigned char>(data[end + 12]) == 128);  // no colour: grey
  std::remove(bin.c_str());
}

TEST_CASE("ply: errors name the file and the shapes", "[geometry]") {
  const Tensor depth = Tensor::ones({1, 1, 2, 3});
  const Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  CHECK_THROWS_WITH(geo::write_ply("/nonexistent_dir/cloud.ply", depth, Tensor(), K),
                    Catch::Contains("/nonexistent_dir/cloud.ply: cannot create"));
  CHECK_THROWS_WITH(geo::write_ply("x.ply", depth, Tensor::ones({1, 3, 3, 2}), K),
                    Catch::Contains("write_ply: colour must be [1, 3, H, W] with H, W = 2, 3, got "
                                    "[1, 3, 3, 2]"));
}
