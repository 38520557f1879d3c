#include "dynamicdepth/data/dataset.h"

#include <algorithm>
#include <filesystem>
#include <sstream>
#include <unordered_set>

#include "core/error.h"
#include "dynamicdepth/data/image_io.h"
#include "dynamicdepth/data/kitti.h"
#include "geometry/pose.h"

namespace dd::data {

namespace fs = std::filesystem;

std::vector<int> cityscapes_dynamic_train_ids() {
  return {11, 12, 13, 14, 15, 16, 17, 18};
}
std::vector<int> cityscapes_dynamic_label_ids() {
  return {24, 25, 26, 27, 28, 29, 30, 32, 33};
}

std::vector<std::string> split_whitespace(const std::string& line) {
  std::istringstream s(line);
  std::vector<std::string> out;
  for (std::string w; s >> w;) out.push_back(w);
  return out;
}

Dataset::Dataset(std::string name, DatasetOptions options)
    : name_(std::move(name)), options_(std::move(options)) {
  const auto& o = options_;
  DD_CHECK(o.width > 0 && o.height > 0 && o.width % 8 == 0 && o.height % 8 == 0, name_,
           ": training size must be positive multiples of 8 (pyramid levels 0..3), got ", o.width,
           "x", o.height);
  const auto it = std::find(o.offsets.begin(), o.offsets.end(), 0);
  DD_CHECK(it != o.offsets.end(), name_, ": frame offsets must contain 0 (the target), got ",
           o.offsets.size(), " offsets without it");
  target_ = int(it - o.offsets.begin());
}

void Dataset::fail(const std::string& message) const {
  throw_error(name_, ": ", message);
}

std::string Dataset::mask_path(const std::string& root, const std::string& image) const {
  if (options_.masks.dir.empty()) return {};
  fs::path rel = fs::path(image).lexically_relative(root);
  if (rel.empty() || *rel.begin() == "..") rel = fs::path(image).filename();
  rel.replace_extension(".png");
  return (fs::path(options_.masks.dir) / rel).string();
}

void Dataset::validate() const {
  std::unordered_set<std::string> seen;
  auto first_time = [&](const std::string& p) { return seen.insert(p).second; };
  auto size_str = [](int64_t w, int64_t h) { return std::to_string(w) + "x" + std::to_string(h); };
  const int64_t W = options_.width, H = options_.height;
  try {
    for (const SampleSpec& s : specs_) {
      const std::string note = s.size_source.empty() ? "" : " (" + s.size_source + ")";
      for (const FrameSpec& f : s.frames) {
        if (first_time(f.image)) {
          const ImageInfo info = probe_image(f.image, "image");
          if (info.width != s.image_width || info.height != s.image_height) {
            fail("image " + f.image + ": is " + size_str(info.width, info.height) + ", expected " +
                 size_str(s.image_width, s.image_height) + note);
          }
        }
        if (!f.mask.empty() && first_time(f.mask)) {
          const ImageInfo info = probe_image(f.mask, "mask");
          const bool full = info.width == s.image_width && info.height == s.image_height;
          const bool train = info.width == W && info.height == H;
          if (!full && !train) {
            fail("mask " + f.mask + ": is " + size_str(info.width, info.height) +
                 ", expected the image size " + size_str(s.image_width, s.image_height) +
                 " or the training size " + size_str(W, H));
          }
        }
        for (const std::string* p : {&f.true_V, &f.true_O}) {
          if (p->empty() || !first_time(*p)) continue;
          const ImageInfo info = probe_image(*p, "mask");
          if (info.width != s.image_width || info.height != s.image_height) {
            fail("mask " + *p + ": is " + size_str(info.width, info.height) + ", expected " +
                 size_str(s.image_width, s.image_height));
          }
        }
        if (!f.instances.empty() && first_time(f.instances)) {
          const ImageInfo info = probe_image(f.instances, "instance map");
          if (info.width != s.image_width || info.height != s.image_height || info.channels != 1) {
            fail("instance map " + f.instances + ": is " + size_str(info.width, info.height) +
                 " with " + std::to_string(info.channels) + " channels, expected " +
                 size_str(s.image_width, s.image_height) + " with 1");
          }
        }
      }
      const DepthSpec& d = s.depth;
      if (d.kind == DepthKind::None || !first_time(d.path)) continue;
      if (d.kind == DepthKind::Velodyne) {
        require_file(d.path, "velodyne scan");
        std::error_code ec;
        const auto bytes = fs::file_size(d.path, ec);
        if (ec || bytes % 16 != 0) {
          fail("velodyne scan " + d.path + ": size " + std::to_string(bytes) +
               " bytes is not a whole number of (x, y, z, r) float32 points");
        }
        continue;
      }
      const char* what = d.kind == DepthKind::Png16 ? "depth" : "disparity";
      const ImageInfo info = probe_image(d.path, what);
      // Disparity files have the image's size and are cropped like it; depth PNGs are returned
      // whole.
      const int64_t ew = d.kind == DepthKind::Png16 ? d.width : s.image_width;
      const int64_t eh = d.kind == DepthKind::Png16 ? d.height : s.image_height;
      if (info.channels != 1 || info.bit_depth != 16) {
        fail(std::string(what) + " " + d.path + ": is not a 16-bit single-channel PNG (" +
             std::to_string(info.channels) + " channels, " + std::to_string(info.bit_depth) +
             " bits)");
      }
      if (info.width != ew || info.height != eh) {
        fail(std::string(what) + " " + d.path + ": is " + size_str(info.width, info.height) +
             ", expected " + size_str(ew, eh));
      }
    }
  } catch (const Error& e) {
    const std::string msg = e.what();
    if (msg.rfind(name_ + ": ", 0) == 0) throw;
    fail(msg);
  }
}

namespace {

// [H, W] u16 depth PNG (metres x 256) -> metres.
void png16_depth(const cv::Mat& m, float* out) {
  for (int v = 0; v < m.rows; ++v) {
    const uint16_t* row = m.ptr<uint16_t>(v);
    for (int u = 0; u < m.cols; ++u) out[int64_t(v) * m.cols + u] = row[u] / 256.f;
  }
}

}  // namespace

Sample Dataset::get(int64_t i, Generator& rng) const {
  DD_CHECK(i >= 0 && i < size(), name_, ": sample index ", i, " out of range [0, ", size(), ")");
  const SampleSpec& s = specs_[size_t(i)];
  const int64_t F = int64_t(s.frames.size()), W = options_.width, H = options_.height;
  const int64_t plane = W * H;
  const AugmentParams p = draw_augment(options_.augment, rng);

  Sample out;
  out.offsets = options_.offsets;
  out.target = target_;
  out.sequence = s.sequence;
  out.frame = s.frame;
  out.index = i;
  try {
    out.frames = Tensor::empty({F, 3, H, W});
    for (int64_t f = 0; f < F; ++f) {
      const std::string& path = s.frames[size_t(f)].image;
      const cv::Mat bgr = read_bgr8(path);
      if (bgr.cols != s.image_width || bgr.rows != s.image_height) {
        fail("image " + path + ": decoded size changed since the data set was opened");
      }
      bgr_to_planar_rgb(bgr.rowRange(0, int(s.crop_height)), W, H,
                        out.frames.data() + f * 3 * plane);
    }
    if (p.colour) {
      // A plain copy: clone() may start an OpenMP team, which loader workers must not do.
      out.frames_aug = Tensor::empty(out.frames.shape());
      std::copy_n(out.frames.data(), out.frames.numel(), out.frames_aug.data());
      for (int64_t f = 0; f < F; ++f) colour_jitter(out.frames_aug.data() + f * 3 * plane, H, W, p);
    } else {
      out.frames_aug = out.frames;
    }

    out.masks = Tensor::zeros({F, 1, H, W});
    const MaskOptions& mo = options_.masks;
    for (int64_t f = 0; f < F; ++f) {
      const std::string& path = s.frames[size_t(f)].mask;
      if (path.empty()) continue;
      cv::Mat m = read_labels(path, "mask");
      if (m.cols == s.image_width && m.rows == s.image_height)
        m = m.rowRange(0, int(s.crop_height));
      labels_to_mask(m, W, H, mo.format == MaskFormat::Binary, mo.dynamic_ids,
                     out.masks.data() + f * plane);
      out.has_masks = true;
    }

    for (int64_t f = 0; f < F; ++f) {
      const FrameSpec& fr = s.frames[size_t(f)];
      if (fr.true_V.empty() && fr.true_O.empty()) continue;
      if (!out.has_true_occlusion) {
        out.true_V = Tensor::zeros({F, 1, H, W});
        out.true_O = Tensor::zeros({F, 1, H, W});
        out.has_true_occlusion = true;
      }
      const std::pair<const std::string*, Tensor*> vo[2] = {{&fr.true_V, &out.true_V},
                                                            {&fr.true_O, &out.true_O}};
      for (const auto& [path, t] : vo) {
        if (path->empty()) continue;
        const cv::Mat m = read_labels(*path, "mask");
        labels_to_mask(m.rowRange(0, int(s.crop_height)), W, H, true, {}, t->data() + f * plane);
      }
    }

    for (int64_t f = 0; f < F; ++f) {
      const std::string& path = s.frames[size_t(f)].instances;
      if (path.empty()) continue;
      if (!out.has_moving) {
        out.moving = Tensor::zeros({F, 1, H, W});
        out.has_moving = true;
      }
      const cv::Mat ids = read_labels(path, "instance map");
      labels_to_mask(ids.rowRange(0, int(s.crop_height)), W, H, false, s.moving_instances,
                     out.moving.data() + f * plane);
    }

    const DepthSpec& d = s.depth;
    if (d.kind != DepthKind::None) {
      out.depth_gt = Tensor::zeros({1, d.height, d.width});
      float* dst = out.depth_gt.data();
      if (d.kind == DepthKind::Png16) {
        png16_depth(read_u16(d.path, "depth"), dst);
      } else if (d.kind == DepthKind::Velodyne) {
        const std::vector<float> pts = read_velodyne_bin(d.path);
        const std::vector<float> map = velodyne_depth_map(pts.data(), int64_t(pts.size() / 4),
                                                          d.P_velo_to_image, d.width, d.height);
        std::copy(map.begin(), map.end(), dst);
      } else {
        const cv::Mat m = read_u16(d.path, "disparity");
        for (int64_t v = 0; v < d.height; ++v) {
          const uint16_t* row = m.ptr<uint16_t>(int(v));
          for (int64_t u = 0; u < d.width; ++u) {
            // Cityscapes: p = 0 is invalid, else disparity (p - 1) / 256 pixels.
            const double disp = row[u] > 0 ? (row[u] - 1.0) / 256.0 : 0.0;
            dst[v * d.width + u] = disp > 0 ? float(d.baseline_fx / disp) : 0.f;
          }
        }
      }
      out.has_depth = true;
    }
  } catch (const Error& e) {
    const std::string msg = e.what();
    if (msg.rfind(name_ + ": ", 0) == 0) throw;
    fail(msg);
  }

  if (!s.cam_to_world.empty()) {
    const Eigen::Matrix4d& C_t = s.cam_to_world[size_t(target_)];
    std::vector<Eigen::Matrix4d> T(static_cast<size_t>(F));
    for (int64_t f = 0; f < F; ++f) {
      // T_{t -> f} = C_f^-1 C_t: target camera -> world -> camera f.
      T[size_t(f)] = geometry::invert_rigid(s.cam_to_world[size_t(f)]) * C_t;
      if (p.flip) T[size_t(f)] = mirror_pose(T[size_t(f)]);
    }
    out.gt_poses = Tensor::empty({F, 4, 4});
    for (int64_t f = 0; f < F; ++f) {
      for (int r = 0; r < 4; ++r) {
        for (int c = 0; c < 4; ++c)
          out.gt_poses.data()[f * 16 + r * 4 + c] = float(T[size_t(f)](r, c));
      }
    }
    out.has_poses = true;
  }

  out.intrinsics = s.intrinsics;
  if (p.flip) {
    flip_horizontal(out.frames.data(), F * 3, H, W);
    if (p.colour) flip_horizontal(out.frames_aug.data(), F * 3, H, W);
    flip_horizontal(out.masks.data(), F, H, W);
    if (out.has_true_occlusion) {
      flip_horizontal(out.true_V.data(), F, H, W);
      flip_horizontal(out.true_O.data(), F, H, W);
    }
    if (out.has_moving) flip_horizontal(out.moving.data(), F, H, W);
    if (out.has_depth)
      flip_horizontal(out.depth_gt.data(), 1, out.depth_gt.size(1), out.depth_gt.size(2));
    out.intrinsics = s.intrinsics.flipped(W);
  }
  fill_pyramid_K(out.intrinsics, W, H, out.K, out.inv_K);
  out.colour_jittered = p.colour;
  out.flipped = p.flip;
  out.static_camera = p.static_camera;
  out.zero_pose = p.zero_pose;
  return out;
}

}  // namespace dd::data
