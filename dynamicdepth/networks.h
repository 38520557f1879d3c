// The three networks of DynamicDepth (METHOD.md section 3).
//
//   DepthNet       theta_DPN, the depth prior: ResNet18 encoder + Monodepth2 decoder on I_t alone.
//   PoseNet        ResNet18 on two stacked frames (6 channels) + the pose decoder -> [B, 6].
//   MatchingNet    theta_MF, the multi-frame net: the same ResNet18, but after layer1 (1/4 scale,
//                  64 channels) the occlusion-aware cost volume of the lookup frame (96 bins) is
//                  concatenated with the current features and reduced by a 3x3 conv + ReLU
//                  (64 + 96 -> 64) before layers 2-4; the decoder's 1/4 skip takes the
//                  pre-matching features. The adaptive depth bounds of the hypotheses are buffers
//                  of the encoder, saved with the weights.
// Parameter names follow the authors' checkpoints after tools/convert_torch_weights.py:
// MatchingEncoder's are torchvision's plus reduce_conv.0.*, min_depth_bin, max_depth_bin.
#pragma once

#include <memory>
#include <vector>

#include "dynamicdepth/cost_volume.h"
#include "nn/decoders.h"
#include "nn/resnet.h"

namespace dd::dynamicdepth {

// Channel widths of the networks (config 'encoder_width', 'decoder_width', 'pose_width'). The
// defaults are METHOD.md's: ResNet18 (stem 64, stages 64..512) for both depth nets, Monodepth2's
// decoder (16..256), and a ResNet18 pose encoder with a decoder of 256 = 4 x pose hidden channels.
struct NetworkWidths {
  int64_t encoder = 64;  // depth prior and multi-frame encoders
  int64_t decoder = 16;  // their depth decoders
  int64_t pose = 64;     // pose encoder; the pose decoder has 4 x this many hidden channels
};

class DepthNet : public nn::Module {
 public:
  explicit DepthNet(Generator& gen, NetworkWidths widths = {});
  // image [B, 3, H, W] -> sigmoid disparities at scales 0..3 ([B, 1, H / 2^s, W / 2^s]).
  std::vector<Tensor> forward(const Tensor& image);
  std::shared_ptr<nn::ResNet18Encoder> encoder;
  std::shared_ptr<nn::DepthDecoder> depth;
};

class PoseNet : public nn::Module {
 public:
  explicit PoseNet(Generator& gen, NetworkWidths widths = {});
  // The pair in temporal order (earlier, later), each [B, 3, H, W] -> [B, 6] (axis-angle,
  // translation) of the motion from `earlier` to `later`'s camera, Monodepth2's convention:
  // geometry::pose_vec_to_mat(v, invert) gives T_{t->t-1} with invert = true for (t-1, t) and
  // T_{t->t+1} with invert = false for (t, t+1).
  Tensor forward(const Tensor& earlier, const Tensor& later);
  // Starts the translation at `distance` straight ahead per frame (in the depth's units): the
  // last conv's bias for t_z becomes -distance / kOutputScale (the motion from `earlier` to
  // `later` moves the scene towards the camera, so T_{t->t+1} has t_z = -distance). Its other
  // biases and all weights keep their initialisation.
  void set_initial_forward_motion(double distance);
  std::shared_ptr<nn::ResNet18Encoder> encoder;
  std::shared_ptr<nn::PoseDecoder> pose;
};

// How the hypotheses fill [min_depth, max_depth]: evenly in depth (METHOD.md section 3), or evenly
// in inverse depth (ManyDepth's depth_binning "inverse"), which puts more of them near the camera.
enum class BinSpacing { kLinear, kInverse };

struct AdaptiveBins {
  double min_depth = 0.1, max_depth = 20.0;
  BinSpacing spacing = BinSpacing::kLinear;
};

class MatchingEncoder : public nn::ResNet18Encoder {
 public:
  MatchingEncoder(int64_t num_bins, AdaptiveBins initial, Generator& gen, int64_t width = 64);

  struct Output {
    std::vector<Tensor> features;  // the five maps for the decoder (1/4 = pre-matching)
    CostVolume cost_volume;        // at 1/4 scale, before the reduce conv
  };
  // image, lookup [B, 3, H, W] (lookup = I^d_{t-1} after DOMD, or I_{t-1}); K_q, inv_K_q [B, 4, 4]
  // at 1/4 scale; T [B, 4, 4] = T_{t->t-1}; occlusion_q [B, 1, H/4, W/4] = O_{t-1} at 1/4 scale or
  // undefined; use_cv [B]: false gives that sample a zero cost volume and zero confidence
  // (ManyDepth's zero-pose augmentation and a missing previous frame).
  // The lookup features are computed with the same weights without gradient; the cost volume is
  // built without gradient too, as in ManyDepth and the authors' code.
  Output forward(const Tensor& image, const Tensor& lookup, const Tensor& K_q,
                 const Tensor& inv_K_q, const Tensor& T, const Tensor& occlusion_q,
                 const std::vector<bool>& use_cv, const CostVolumeOptions& options);

  // ImageNet weights for the ResNet18 part (nn::ResNet18Encoder::load_pretrained); the reduce conv
  // and the bins keep their values.
  void load_pretrained_backbone(const nn::StateDict& imagenet, const std::string& source);

  // The 96 hypotheses in increasing depth from min_depth_bin to max_depth_bin: [P], linearly
  // spaced, or with p_i = 1 / (1/max + (1/min - 1/max) (P - 1 - i) / (P - 1)) for kInverse.
  Tensor hypotheses() const;
  // After each training step (METHOD.md section 3): new_min = max(floor, min_factor * mean over
  // the batch of each sample's minimum D^pr), new_max = max_factor * mean of the maxima (METHOD.md:
  // 0.9 and 1.1); each bound moves as momentum * old + (1 - momentum) * new (METHOD.md: 0.99).
  // prior_depth [B, 1, H, W]; floor is the model's min_depth (METHOD.md: 0.1).
  void update_bins(const Tensor& prior_depth, double floor = 0.1, double momentum = 0.99,
                   double min_factor = 0.9, double max_factor = 1.1);

  int64_t num_bins;
  BinSpacing spacing;
  std::shared_ptr<nn::Conv2d> reduce_conv;  // reduce_conv.0: 3x3, 64 + P -> 64 (w + P -> w), ReLU
  Tensor min_depth_bin, max_depth_bin;      // buffers, shape []
};

class MatchingNet : public nn::Module {
 public:
  MatchingNet(int64_t num_bins, AdaptiveBins initial, Generator& gen, NetworkWidths widths = {});
  struct Output {
    std::vector<Tensor> disparities;  // scales 0..3
    CostVolume cost_volume;
  };
  Output forward(const Tensor& image, const Tensor& lookup, const Tensor& K_q,
                 const Tensor& inv_K_q, const Tensor& T, const Tensor& occlusion_q,
                 const std::vector<bool>& use_cv, const CostVolumeOptions& options);
  std::shared_ptr<MatchingEncoder> encoder;
  std::shared_ptr<nn::DepthDecoder> depth;
};

}  // namespace dd::dynamicdepth
