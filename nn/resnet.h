// The ResNet18 encoder (torchvision's layout and parameter names, without the classifier), taking
// N stacked frames: N = 1 for depth, N = 2 for the pose network (6 input channels).
#pragma once

#include <array>
#include <memory>
#include <vector>

#include "nn/layers.h"

namespace dd::nn {

// torchvision BasicBlock: relu(bn2(conv2(relu(bn1(conv1(x))))) + identity), where identity is
// downsample(x) (1x1 conv with the block's stride + BN) when the shape changes.
class BasicBlock : public Module {
 public:
  BasicBlock(int64_t in_channels, int64_t out_channels, int stride, Generator& gen);
  Tensor forward(const Tensor& x);
  std::shared_ptr<Conv2d> conv1, conv2;
  std::shared_ptr<BatchNorm2d> bn1, bn2;
  std::shared_ptr<Module> downsample;  // children "0" (Conv2d) and "1" (BatchNorm2d), or null
  std::shared_ptr<Conv2d> down_conv;
  std::shared_ptr<BatchNorm2d> down_bn;
};

// The channels of the five maps for a stem width w: {w, w, 2w, 4w, 8w}. w = 64 is ResNet18
// (METHOD.md section 3); a narrower w keeps the layout and divides the work by about (64 / w)^2,
// for small-resolution runs on a CPU (config 'encoder_width').
std::array<int64_t, 5> resnet18_channels(int64_t width = 64);

class ResNet18Encoder : public Module {
 public:
  // Weights initialised as torchvision does (kaiming-normal, fan_out, for convolutions; BN 1 / 0).
  ResNet18Encoder(int num_frames, Generator& gen, int64_t width = 64);
  // x [B, 3N, H, W] in [0, 1] (normalised inside: (x - 0.45) / 0.225) -> five feature maps, for
  // width 64: [B, 64, H/2, W/2], [B, 64, H/4, W/4], [B, 128, H/8, W/8], [B, 256, H/16, W/16],
  //   [B, 512, H/32, W/32] (channels[i] in general).
  std::vector<Tensor> forward(const Tensor& x);
  // Stage by stage, for the multi-frame network that inserts its cost volume after layer1.
  Tensor stem(const Tensor& x);                    // normalise, conv1, bn1, relu: [B, w, H/2, W/2]
  std::shared_ptr<Module> layer(int index) const;  // 1..4
  Tensor run_layer(int index, const Tensor& x);

  // Loads an ImageNet (single-frame) torchvision state dict: when num_frames > 1 the first conv's
  // weights are repeated num_frames times along the input channels and divided by num_frames.
  // Keys the encoder lacks (fc.*) are ignored. Only for width 64 (ImageNet's shapes).
  void load_pretrained(const StateDict& imagenet, const std::string& source);
  // Sets every block's last BatchNorm scale (bn2.weight) to 0, so that each block starts as its
  // shortcut alone (the identity, or the 1x1 downsampling) and the untrained encoder is a shallow
  // net that deepens as the scales grow: Goyal et al. 2017, torchvision's zero_init_residual.
  void zero_init_residual();

  int num_frames;
  std::array<int64_t, 5> channels;
  std::shared_ptr<Conv2d> conv1;
  std::shared_ptr<BatchNorm2d> bn1;
  std::vector<std::shared_ptr<BasicBlock>> blocks;  // layer1.0, layer1.1, ..., layer4.1
};

}  // namespace dd::nn
