// The data set interface shared by KITTI raw, Cityscapes and the synthetic street.
//
// A loader resolves, when it is OPENED, every sample to a SampleSpec: the files of each frame, the
// crop, the normalised intrinsics, where the ground truth lives. Opening then scans every distinct
// file once (existence, image header and size; no pixel decoding) and throws a dd::Error naming
// the first bad file and its problem, so a broken tree fails at start-up and never mid-training.
// get(i, rng) then decodes, crops, resizes and augments one sample; it is const and thread-safe
// (the prefetch workers of loader.h call it concurrently).
//
// Masks for any data set: a PNG per frame, at the path of the image relative to the data set root
// under MaskOptions::dir, extension .png (e.g. masks/2011_09_26/..._sync/image_02/data/N.png).
// Either binary (any non-zero value is dynamic: 0/255 and 0/1 files) or label ids with a
// configurable dynamic set (default: the Cityscapes train ids 11-18 of a segmenter's output).
// A mask is either the size of its image (then cropped like it) or the training size.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "core/tensor.h"
#include "dynamicdepth/data/augment.h"
#include "dynamicdepth/data/sample.h"
#include "geometry/camera.h"

namespace dd::data {

// Cityscapes train ids of the dynamic classes: person 11, rider 12, car 13, truck 14, bus 15,
// train 16, motorcycle 17, bicycle 18 (what segmenters trained on Cityscapes output).
std::vector<int> cityscapes_dynamic_train_ids();
// Cityscapes label ids of the dynamic classes: person 24, rider 25, car 26, truck 27, bus 28,
// caravan 29, trailer 30, motorcycle 32, bicycle 33 (the synthetic renderer's semantic maps).
std::vector<int> cityscapes_dynamic_label_ids();

enum class MaskFormat { Binary, Labels };

struct MaskOptions {
  std::string dir;  // empty: no masks (Sample::masks zeros, has_masks false)
  MaskFormat format = MaskFormat::Labels;
  std::vector<int> dynamic_ids = cityscapes_dynamic_train_ids();
};

struct DatasetOptions {
  int64_t width = 416, height = 128;      // training resolution
  std::vector<int> offsets = {-1, 0, 1};  // {-1, 0} for testing; must contain 0
  AugmentOptions augment;                 // off by default; AugmentOptions::training() to train
  MaskOptions masks;
  bool load_depth = false;  // ground-truth depth (each data set says where it comes from)
  bool load_poses = false;  // ground-truth poses
  // Without load_poses: the ground-truth poses of the samples that have them (synthetic:
  // poses.txt; KITTI: the oxts packets and calib_imu_to_velo.txt), none for the others (the
  // evaluation scores the pose net where it can). A file that is there but unreadable still fails.
  bool poses_if_present = false;
};

// ---- what opening resolves (public so that tools and tests can inspect it) ----

enum class DepthKind {
  None,
  Png16,     // 16-bit PNG, metres x 256, 0 = none (KITTI annotated / projected, synthetic)
  Velodyne,  // KITTI velodyne .bin projected with P_velo_to_image, depth = velodyne x (Monodepth2's
             // export_gt_depth)
  Disparity,  // Cityscapes 16-bit disparity: d = (p - 1) / 256 for p > 0, depth = baseline fx / d
};

struct DepthSpec {
  DepthKind kind = DepthKind::None;
  std::string path;
  int64_t width = 0, height = 0;                // size of the ground truth as returned
  Eigen::Matrix<double, 3, 4> P_velo_to_image;  // Velodyne: P_rect R_rect [R|T]_velo_to_cam
  double baseline_fx = 0;                       // Disparity: baseline (m) x fx (pixels)
};

struct FrameSpec {
  std::string image;
  std::string mask;            // empty: none
  std::string true_V, true_O;  // synthetic only; empty: none (always so in the target's slot)
  std::string instances;       // synthetic only: the 16-bit instance id map; empty: none
};

struct SampleSpec {
  std::string sequence;
  int64_t frame = 0;
  std::vector<FrameSpec> frames;              // one per offset
  int64_t image_width = 0, image_height = 0;  // the size every image file must have
  int64_t crop_height = 0;  // rows kept from the top before resizing (== image_height: no crop)
  geometry::Intrinsics intrinsics;  // normalised, of the cropped image
  std::string size_source;          // what fixes the expected size, for messages
  DepthSpec depth;
  std::vector<Eigen::Matrix4d> cam_to_world;  // per frame; empty: no ground-truth poses
  std::vector<int> moving_instances;  // synthetic only: ids of the sequence's instances that move
};

class Dataset {
 public:
  virtual ~Dataset() = default;

  int64_t size() const { return int64_t(specs_.size()); }
  // Sample i (0 <= i < size()), with augmentation drawn from rng (nothing drawn when off).
  Sample get(int64_t i, Generator& rng) const;

  const DatasetOptions& options() const { return options_; }
  const SampleSpec& spec(int64_t i) const { return specs_.at(size_t(i)); }
  const std::string& name() const { return name_; }  // "kitti", "cityscapes", "synthetic"
  int target_index() const { return target_; }

 protected:
  Dataset(std::string name, DatasetOptions options);
  // The open-time scan of every distinct file of specs_; derived constructors call it last.
  void validate() const;
  // "<name>: " + parts; the prefix of every message of this data set.
  [[noreturn]] void fail(const std::string& message) const;
  // The mask path of an image (empty when masks are off); root is the data set root.
  std::string mask_path(const std::string& root, const std::string& image) const;

  std::string name_;
  DatasetOptions options_;
  int target_ = 0;
  std::vector<SampleSpec> specs_;
};

// KITTI and Cityscapes list frames as "folder number side" or by name; the loaders share this.
std::vector<std::string> split_whitespace(const std::string& line);

}  // namespace dd::data
