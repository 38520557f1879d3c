#include "dynamicdepth/data/image_io.h"

#include <algorithm>
#include <array>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <memory>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.h"

namespace dd::data {

namespace fs = std::filesystem;

namespace {

struct FileCloser {
  void operator()(std::FILE* f) const { std::fclose(f); }
};
using File = std::unique_ptr<std::FILE, FileCloser>;

uint32_t be32(const unsigned char* p) {
  return (uint32_t(p[0]) << 24) | (uint32_t(p[1]) << 16) | (uint32_t(p[2]) << 8) | uint32_t(p[3]);
}
uint32_t be16(const unsigned char* p) {
  return (uint32_t(p[0]) << 8) | uint32_t(p[1]);
}

[[noreturn]] void fail(const std::string& what, const std::string& path, const std::string& why) {
  throw_error(what, " ", path, ": ", why);
}

// PNG: 8-byte signature, then the IHDR chunk (length, "IHDR", width, height, depth, colour type).
ImageInfo png_header(const unsigned char* b, size_t n, const std::string& path,
                     const std::string& what) {
  if (n < 26 || std::memcmp(b + 12, "IHDR", 4) != 0) fail(what, path, "truncated PNG header");
  ImageInfo info;
  info.width = be32(b + 16);
  info.height = be32(b + 20);
  info.bit_depth = b[24];
  switch (b[25]) {
    case 0:
      info.channels = 1;
      break;
    case 2:
      info.channels = 3;
      break;
    case 3:
      info.channels = 3;
      break;  // palette: decodes to RGB
    case 4:
      info.channels = 2;
      break;
    case 6:
      info.channels = 4;
      break;
    default:
      fail(what, path, "PNG header has an invalid colour type " + std::to_string(b[25]));
  }
  if (info.width <= 0 || info.height <= 0) fail(what, path, "PNG header has a zero size");
  return info;
}

// JPEG: walk the marker segments (SOI, APPn, DQT, ...) to the first start-of-frame marker, whose
// payload holds precision, height, width and the component count. EXIF blocks can be large, so
// segments are skipped with fseek rather than read.
ImageInfo jpeg_header(std::FILE* f, const std::string& path, const std::string& what) {
  if (std::fseek(f, 2, SEEK_SET) != 0) fail(what, path, "truncated JPEG header");
  for (;;) {
    int c = std::fgetc(f);
    while (c != EOF && c != 0xFF) c = std::fgetc(f);  // tolerate fill bytes between segments
    while (c == 0xFF) c = std::fgetc(f);
    if (c == EOF) fail(what, path, "truncated JPEG header (no frame marker)");
    const int marker = c;
    if (marker == 0xD8 || marker == 0x01 || (marker >= 0xD0 && marker <= 0xD7)) continue;
    if (marker == 0xD9 || marker == 0xDA) fail(what, path, "JPEG has no frame header before data");
    unsigned char len_bytes[2];
    if (std::fread(len_bytes, 1, 2, f) != 2) fail(what, path, "truncated JPEG header");
    const uint32_t len = be16(len_bytes);
    if (len < 2) fail(what, path, "corrupt JPEG segment length");
    const bool sof =
        marker >= 0xC0 && marker <= 0xCF && marker != 0xC4 && marker != 0xC8 && marker != 0xCC;
    if (sof) {
      unsigned char p[6];
      if (len < 8 || std::fread(p, 1, 6, f) != 6) fail(what, path, "truncated JPEG frame header");
      ImageInfo info;
      info.bit_depth = p[0];
      info.height = be16(p + 1);
      info.width = be16(p + 3);
      info.channels = p[5];
      if (info.width <= 0 || info.height <= 0)
        fail(what, path, "JPEG frame header has a zero size");
      return info;
    }
    if (std::fseek(f, long(len) - 2, SEEK_CUR) != 0) fail(what, path, "truncated JPEG header");
  }
}

}  // namespace

void require_file(const std::string& path, const std::string& what) {
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) fail(what, path, "missing file");
}

ImageInfo probe_image(const std::string& path, const std::string& what) {
  require_file(path, what);
  File f(std::fopen(path.c_str(), "rb"));
  if (!f) fail(what, path, "cannot be read");
  std::array<unsigned char, 32> b{};
  const size_t n = std::fread(b.data(), 1, b.size(), f.get());
  static const unsigned char kPng[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1A, '\n'};
  if (n >= 8 && std::memcmp(b.data(), kPng, 8) == 0) return png_header(b.data(), n, path, what);
  if (n >= 3 && b[0] == 0xFF && b[1] == 0xD8 && b[2] == 0xFF)
    return jpeg_header(f.get(), path, what);
  fail(what, path, n == 0 ? "empty file" : "not a PNG or JPEG image");
}

namespace {

// Whether a JPEG file ends with its end-of-image marker FF D9 (trailing zero padding allowed).
// libjpeg decodes a file cut short with only a warning on stderr ("Premature end of JPEG file")
// and OpenCV returns the image with its missing rows grey: a frame that would be silently wrong.
bool jpeg_is_whole(std::FILE* f) {
  std::array<unsigned char, 64> tail{};
  if (std::fseek(f, 0, SEEK_END) != 0) return false;
  const long size = std::ftell(f);
  const long n = std::min<long>(size, static_cast<long>(tail.size()));
  if (n < 4 || std::fseek(f, size - n, SEEK_SET) != 0) return false;
  if (std::fread(tail.data(), 1, size_t(n), f) != size_t(n)) return false;
  long end = n;
  while (end > 2 && tail[size_t(end - 1)] == 0) --end;
  return tail[size_t(end - 2)] == 0xFF && tail[size_t(end - 1)] == 0xD9;
}

}  // namespace

cv::Mat read_bgr8(const std::string& path) {
  require_file(path, "image");  // OpenCV says only "cannot decode" for a missing file
  {
    File f(std::fopen(path.c_str(), "rb"));
    if (!f) fail("image", path, "cannot be read");
    std::array<unsigned char, 3> head{};
    const bool jpeg = std::fread(head.data(), 1, 3, f.get()) == 3 && head[0] == 0xFF &&
                      head[1] == 0xD8 && head[2] == 0xFF;
    if (jpeg && !jpeg_is_whole(f.get()))
      fail("image", path, "truncated JPEG (it does not end with the end-of-image marker FF D9)");
  }
  cv::Mat m = cv::imread(path, cv::IMREAD_COLOR);
  if (m.empty()) fail("image", path, "cannot decode");
  return m;
}

cv::Mat read_u16(const std::string& path, const std::string& what) {
  require_file(path, what);
  cv::Mat m = cv::imread(path, cv::IMREAD_UNCHANGED);
  if (m.empty()) fail(what, path, "cannot decode");
  if (m.type() != CV_16UC1) fail(what, path, "is not a 16-bit single-channel PNG");
  return m;
}

cv::Mat read_labels(const std::string& path, const std::string& what) {
  require_file(path, what);
  cv::Mat m = cv::imread(path, cv::IMREAD_UNCHANGED);
  if (m.empty()) fail(what, path, "cannot decode");
  if (m.channels() != 1) {
    // A colour-coded mask: take the first channel (segmenters that save grey as RGB repeat it).
    cv::Mat first;
    cv::extractChannel(m, first, 0);
    m = first;
  }
  if (m.depth() != CV_8U && m.depth() != CV_16U) fail(what, path, "is not an 8- or 16-bit image");
  return m;
}

void bgr_to_planar_rgb(const cv::Mat& bgr, int64_t width, int64_t height, float* out) {
  DD_CHECK(bgr.type() == CV_8UC3, "bgr_to_planar_rgb: needs CV_8UC3, got type ", bgr.type());
  cv::Mat resized;
  if (bgr.cols == width && bgr.rows == height) {
    resized = bgr;
  } else {
    const bool shrink = width <= bgr.cols && height <= bgr.rows;
    cv::resize(bgr, resized, cv::Size(int(width), int(height)), 0, 0,
               shrink ? cv::INTER_AREA : cv::INTER_LINEAR);
  }
  const float s = 1.f / 255.f;
  const int64_t plane = width * height;
  for (int64_t v = 0; v < height; ++v) {
    const uint8_t* row = resized.ptr<uint8_t>(int(v));
    float* r = out + v * width;
    float* g = r + plane;
    float* b = g + plane;
    for (int64_t u = 0; u < width; ++u) {
      b[u] = row[3 * u] * s;
      g[u] = row[3 * u + 1] * s;
      r[u] = row[3 * u + 2] * s;
    }
  }
}

void labels_to_mask(const cv::Mat& labels, int64_t width, int64_t height, bool binary,
                    const std::vector<int>& ids, float* out) {
  DD_CHECK(labels.type() == CV_8UC1 || labels.type() == CV_16UC1,
           "labels_to_mask: needs an 8- or 16-bit single-channel map, got type ", labels.type());
  cv::Mat resized;
  if (labels.cols == width && labels.rows == height) {
    resized = labels;
  } else {
    // Pixel centres aligned (as the images' INTER_AREA and the evaluation's way back,
    // metrics.h mask_at_size): INTER_NEAREST samples floor(x * scale) and moves a mask by up to a
    // source pixel to the right and down.
    cv::resize(labels, resized, cv::Size(int(width), int(height)), 0, 0, cv::INTER_NEAREST_EXACT);
  }
  std::vector<uint8_t> lut(65536, 0);
  if (binary) {
    std::fill(lut.begin() + 1, lut.end(), uint8_t(1));
  } else {
    for (int id : ids) {
      if (id >= 0 && id < 65536) lut[size_t(id)] = 1;
    }
  }
  for (int64_t v = 0; v < height; ++v) {
    float* o = out + v * width;
    if (resized.depth() == CV_8U) {
      const uint8_t* row = resized.ptr<uint8_t>(int(v));
      for (int64_t u = 0; u < width; ++u) o[u] = lut[row[u]];
    } else {
      const uint16_t* row = resized.ptr<uint16_t>(int(v));
      for (int64_t u = 0; u < width; ++u) o[u] = lut[row[u]];
    }
  }
}

}  // namespace dd::data
