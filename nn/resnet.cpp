#include "nn/resnet.h"

#include <cmath>

#include "core/autograd.h"

namespace dd::nn {
namespace {

// torchvision: kaiming_normal_(mode="fan_out", nonlinearity="relu"): std = sqrt(2 / fan_out).
void kaiming_normal_fan_out(Tensor& w, Generator& gen) {
  const int64_t fan_out = w.size(0) * w.size(2) * w.size(3);
  const float std = std::sqrt(2.f / static_cast<float>(fan_out));
  NoGradGuard no_grad;
  w.copy_(Tensor::randn(w.shape(), gen, 0.f, std));
}

std::shared_ptr<Conv2d> conv(int64_t in, int64_t out, int k, int stride, int pad, Generator& gen) {
  auto c = std::make_shared<Conv2d>(in, out, k, stride, pad, /*bias=*/false, gen);
  kaiming_normal_fan_out(c->weight, gen);
  return c;
}

}  // namespace

BasicBlock::BasicBlock(int64_t in_channels, int64_t out_channels, int stride, Generator& gen) {
  conv1 = register_module("conv1", conv(in_channels, out_channels, 3, stride, 1, gen));
  bn1 = register_module("bn1", std::make_shared<BatchNorm2d>(out_channels));
  conv2 = register_module("conv2", conv(out_channels, out_channels, 3, 1, 1, gen));
  bn2 = register_module("bn2", std::make_shared<BatchNorm2d>(out_channels));
  if (stride != 1 || in_channels != out_channels) {
    downsample = register_module("downsample", std::make_shared<Module>());
    down_conv =
        downsample->register_module("0", conv(in_channels, out_channels, 1, stride, 0, gen));
    down_bn = downsample->register_module("1", std::make_shared<BatchNorm2d>(out_channels));
  }
}

Tensor BasicBlock::forward(const Tensor& x) {
  Tensor out = bn2->forward(conv2->forward(bn1->forward_relu(conv1->forward(x))));
  Tensor identity = downsample ? down_bn->forward(down_conv->forward(x)) : x;
  return relu(add(out, identity));
}

std::array<int64_t, 5> resnet18_channels(int64_t width) {
  DD_CHECK(width >= 1, "ResNet18Encoder: width must be >= 1, got ", width);
  return {width, width, 2 * width, 4 * width, 8 * width};
}

ResNet18Encoder::ResNet18Encoder(int num_frames_, Generator& gen, int64_t width)
    : num_frames(num_frames_), channels(resnet18_channels(width)) {
  DD_CHECK(num_frames >= 1, "ResNet18Encoder: num_frames must be >= 1, got ", num_frames);
  conv1 = register_module("conv1", conv(3 * num_frames, channels[0], 7, 2, 3, gen));
  bn1 = register_module("bn1", std::make_shared<BatchNorm2d>(channels[0]));
  int64_t in = channels[0];
  for (int l = 1; l <= 4; ++l) {
    auto layer = register_module("layer" + std::to_string(l), std::make_shared<Module>());
    const int64_t out = channels[l];
    for (int b = 0; b < 2; ++b) {
      const int stride = (l > 1 && b == 0) ? 2 : 1;
      blocks.push_back(layer->register_module(
          std::to_string(b), std::make_shared<BasicBlock>(b == 0 ? in : out, out, stride, gen)));
    }
    in = out;
  }
}

Tensor ResNet18Encoder::stem(const Tensor& x) {
  DD_CHECK(x.dim() == 4 && x.size(1) == 3 * num_frames, "ResNet18Encoder: input must be [B, ",
           3 * num_frames, ", H, W] for ", num_frames, " frame(s), got ", x.shape_str());
  Tensor normalised = mul(add(x, -0.45f), 1.f / 0.225f);
  return bn1->forward_relu(conv1->forward(normalised));
}

void ResNet18Encoder::zero_init_residual() {
  NoGradGuard no_grad;
  for (const auto& block : blocks) block->bn2->weight.fill_(0.f);
}

std::shared_ptr<Module> ResNet18Encoder::layer(int index) const {
  DD_CHECK(index >= 1 && index <= 4, "ResNet18Encoder: layer index must be 1..4, got ", index);
  return named_children()[1 + index].second;  // conv1, bn1, layer1..layer4
}

Tensor ResNet18Encoder::run_layer(int index, const Tensor& x) {
  DD_CHECK(index >= 1 && index <= 4, "ResNet18Encoder: layer index must be 1..4, got ", index);
  Tensor out = x;
  for (int b = 0; b < 2; ++b) out = blocks[2 * (index - 1) + b]->forward(out);
  return out;
}

std::vector<Tensor> ResNet18Encoder::forward(const Tensor& x) {
  std::vector<Tensor> features;
  features.push_back(stem(x));
  features.push_back(run_layer(1, max_pool_3x3_s2(features.back())));
  for (int l = 2; l <= 4; ++l) features.push_back(run_layer(l, features.back()));
  return features;
}

void ResNet18Encoder::load_pretrained(const StateDict& imagenet, const std::string& source) {
  DD_CHECK(channels[0] == 64, source,
           ": ImageNet weights are for a ResNet18 of width 64, but this encoder has width ",
           channels[0], " (config 'encoder_width' or 'pose_width')");
  StateDict values;
  const StateDict mine = state_dict();
  for (const auto& [name, t] : imagenet) {
    if (mine.count(name) == 0 && name.rfind("fc.", 0) == 0) continue;  // the classifier
    values[name] = t;
  }
  auto it = values.find("conv1.weight");
  if (it != values.end() && num_frames > 1) {
    DD_CHECK(it->second.dim() == 4 && it->second.size(1) == 3, source,
             ": conv1.weight must be [64, 3, 7, 7] for an ImageNet encoder, got ",
             it->second.shape_str());
    std::vector<Tensor> copies(num_frames, it->second);
    it->second = mul(concat(copies, 1), 1.f / static_cast<float>(num_frames));
  }
  load_state_dict(values, source);
}

}  // namespace dd::nn
