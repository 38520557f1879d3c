// The Monodepth2 depth decoder and pose decoder, with the parameter names of the authors'
// checkpoints (decoder.N.conv.conv.weight, net.N.weight) so converted weights load by name.
#pragma once

#include <array>
#include <memory>
#include <vector>

#include "nn/layers.h"

namespace dd::nn {

// Channels 16, 32, 64, 128, 256 (width w = 16; in general w, 2w, 4w, 8w, 16w). From the deepest map
// down, at each level i = 4..0: ConvBlock, nearest x2 upsample, concat the encoder map one level up
// (i > 0), ConvBlock; at scales 0..3 a disparity head sigmoid(Conv3x3(., 1)). decoder.{0..9} are
// upconv (4,0), (4,1), (3,0), ..., (0,1); decoder.{10..13} are dispconv 0..3, the insertion order
// of Monodepth2's OrderedDict.
class DepthDecoder : public Module {
 public:
  explicit DepthDecoder(Generator& gen,
                        std::array<int64_t, 5> encoder_channels = {64, 64, 128, 256, 512},
                        int64_t width = 16);
  // features: the five encoder maps -> disparities in (0, 1) at scales 0..3:
  //   [B, 1, H, W], [B, 1, H/2, W/2], [B, 1, H/4, W/4], [B, 1, H/8, W/8] (H, W of the input image).
  std::vector<Tensor> forward(const std::vector<Tensor>& features) const;
  // Sets every disparity head's bias to logit(sigmoid_out), so that an untrained decoder outputs
  // about sigmoid_out (the heads' weights stay as initialised). sigmoid_out in (0, 1).
  void set_initial_disparity(float sigmoid_out);

  std::array<int64_t, 5> channels;                             // by level i: w * 2^i
  std::array<std::shared_ptr<ConvBlock>, 5> upconv0, upconv1;  // indexed by level i
  std::array<std::shared_ptr<Conv3x3>, 4> dispconv;            // indexed by scale
};

// Squeeze 1x1 512->256 + ReLU, 3x3 256->256 + ReLU, 3x3 256->256 + ReLU, 1x1 256->6, mean over
// H and W, times 0.01 (512 = encoder_channels, 256 = hidden, for a narrower encoder). Names net.0
// .. net.3 (Monodepth2's PoseDecoder, one input feature map, one frame to predict for).
class PoseDecoder : public Module {
 public:
  explicit PoseDecoder(Generator& gen, int64_t encoder_channels = 512, int64_t hidden = 256);
  // deepest [B, encoder_channels, h, w] -> [B, 6]: axis-angle (3) then translation (3), the
  // last conv's map averaged over h, w and times kOutputScale (METHOD.md section 3).
  Tensor forward(const Tensor& deepest) const;
  static constexpr float kOutputScale = 0.01f;
  std::array<std::shared_ptr<Conv2d>, 4> net;
};

}  // namespace dd::nn
