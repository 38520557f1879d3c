// What a data set hands the trainer and the evaluator: one Sample per target frame, and Batches of
// them (collate). Tensors are float32, contiguous, outside autograd.
//
// Frames are ordered by the data set's frame offsets, {-1, 0, +1} for training and {-1, 0} for
// testing by default (METHOD.md section 7); `target` is the index of offset 0. F = number of
// frames.
//
// Two copies of the images exist, as in Monodepth2/ManyDepth: `frames` (un-jittered, what the
// photometric loss compares) and `frames_aug` (colour-jittered, what the networks see). Without
// jitter they are the same tensor. Flips apply to both, and to everything else spatial.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "core/tensor.h"
#include "geometry/camera.h"

namespace dd::data {

constexpr int kNumScales = 4;  // pyramid levels 0..3 (W / 2^s, H / 2^s)

struct Sample {
  Tensor frames;      // [F, 3, H, W] RGB in [0, 1] at the training resolution
  Tensor frames_aug;  // [F, 3, H, W] the same after colour jitter (== frames when not jittered)
  std::vector<int> offsets;  // frame offsets, e.g. {-1, 0, 1}
  int target = 0;            // index of offset 0 in frames

  geometry::Intrinsics intrinsics;       // normalised, after the flip (if any)
  std::array<Tensor, kNumScales> K;      // [4, 4] pixel K at level s
  std::array<Tensor, kNumScales> inv_K;  // [4, 4] its inverse

  Tensor masks;  // [F, 1, H, W] dynamic-object masks S in {0, 1}; zeros when has_masks is false
  bool has_masks = false;

  // Synthetic data only: the true V and O masks of the target against each other frame, in that
  // frame's image plane (DATA.md section 1). [F, 1, H, W], zeros in the target's slot.
  Tensor true_V, true_O;
  bool has_true_occlusion = false;

  // Synthetic data only: the pixels of instances that move at some time in their sequence
  // (tracks.json "moving"), [F, 1, H, W]. Unlike S (semantic classes) it leaves parked cars and
  // standing people out; the evaluation's breakdown uses it to split S into moving and still.
  Tensor moving;
  bool has_moving = false;

  Tensor depth_gt;  // [1, Hgt, Wgt] metres, 0 = no measurement, at the ground truth's own size
  bool has_depth = false;

  // Ground-truth relative poses T_{t -> f} (target camera to frame f's camera), [F, 4, 4];
  // identity in the target's slot. Mirrored with the images when flipped.
  Tensor gt_poses;
  bool has_poses = false;

  // What augmentation did (METHOD.md section 7). The two cost-volume augmentations are flags only:
  // the trainer replaces the lookup frame by the target (static_camera) or zeroes the pose
  // (zero_pose) and drops the cost-volume-dependent terms for the sample.
  bool colour_jittered = false;
  bool flipped = false;
  bool static_camera = false;
  bool zero_pose = false;

  std::string sequence;  // e.g. "2011_09_26/2011_09_26_drive_0023_sync", "aachen_000012", "seq_003"
  int64_t frame = 0;     // the target's frame number in its sequence
  int64_t index = 0;     // the sample's index in its data set
};

// B samples of one data set (same F, H, W).
struct Batch {
  int64_t size = 0;
  Tensor frames, frames_aug;  // [B, F, 3, H, W]
  std::vector<int> offsets;
  int target = 0;
  std::vector<geometry::Intrinsics> intrinsics;  // one per sample (flipped ones differ)
  std::array<Tensor, kNumScales> K, inv_K;       // [B, 4, 4]
  Tensor masks;                                  // [B, F, 1, H, W]
  Tensor true_V, true_O;         // [B, F, 1, H, W] when any sample has them, else undefined
  Tensor moving;                 // [B, F, 1, H, W] when any sample has it, else undefined
  Tensor gt_poses;               // [B, F, 4, 4] (identity where a sample has none)
  std::vector<Tensor> depth_gt;  // per sample [1, Hgt, Wgt] or undefined (sizes may differ)
  // Per-sample flags as 0/1 floats [B], ready to multiply into per-sample loss terms.
  Tensor has_masks, has_true_occlusion, has_moving, has_depth, has_poses;
  Tensor colour_jittered, flipped, static_camera, zero_pose;
  std::vector<std::string> sequence;
  std::vector<int64_t> frame, index;
};

// Stacks samples into a batch; throws dd::Error naming the sample whose shapes differ.
Batch collate(const std::vector<Sample>& samples);

// The 4x4 float tensors of K / inverse K at every pyramid level for one camera.
void fill_pyramid_K(const geometry::Intrinsics& cam, int64_t width, int64_t height,
                    std::array<Tensor, kNumScales>& K, std::array<Tensor, kNumScales>& inv_K);

// Eigen <-> [4, 4] tensors (double <-> float).
Tensor mat4_tensor(const Eigen::Matrix4d& m);

}  // namespace dd::data
