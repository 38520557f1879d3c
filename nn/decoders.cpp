#include "nn/decoders.h"

#include <cmath>

namespace dd::nn {

DepthDecoder::DepthDecoder(Generator& gen, std::array<int64_t, 5> enc, int64_t width) {
  DD_CHECK(width >= 1, "DepthDecoder: width must be >= 1, got ", width);
  for (int i = 0; i < 5; ++i) channels[i] = width << i;
  auto decoder = register_module("decoder", std::make_shared<Module>());
  int index = 0;
  for (int i = 4; i >= 0; --i) {
    const int64_t in0 = i == 4 ? enc[4] : channels[i + 1];
    upconv0[i] = decoder->register_module(std::to_string(index++),
                                          std::make_shared<ConvBlock>(in0, channels[i], gen));
    const int64_t in1 = channels[i] + (i > 0 ? enc[i - 1] : 0);
    upconv1[i] = decoder->register_module(std::to_string(index++),
                                          std::make_shared<ConvBlock>(in1, channels[i], gen));
  }
  for (int s = 0; s < 4; ++s) {
    dispconv[s] = decoder->register_module(std::to_string(index++),
                                           std::make_shared<Conv3x3>(channels[s], 1, gen));
  }
}

std::vector<Tensor> DepthDecoder::forward(const std::vector<Tensor>& features) const {
  DD_CHECK(features.size() == 5, "DepthDecoder: expects 5 encoder feature maps, got ",
           features.size());
  std::vector<Tensor> disparities(4);
  Tensor x = features[4];
  for (int i = 4; i >= 0; --i) {
    x = upsample2x(upconv0[i]->forward(x));
    if (i > 0) {
      DD_CHECK(features[i - 1].size(2) == x.size(2) && features[i - 1].size(3) == x.size(3),
               "DepthDecoder: encoder map ", i - 1, " has shape ", features[i - 1].shape_str(),
               " but the upsampled decoder map is ", x.shape_str(),
               " (input H and W must be multiples of 32)");
      x = concat({x, features[i - 1]}, 1);
    }
    x = upconv1[i]->forward(x);
    if (i < 4) disparities[i] = sigmoid(dispconv[i]->forward(x));
  }
  return disparities;
}

void DepthDecoder::set_initial_disparity(float sigmoid_out) {
  DD_CHECK(sigmoid_out > 0 && sigmoid_out < 1,
           "DepthDecoder::set_initial_disparity: need a value in (0, 1), got ", sigmoid_out);
  const float logit = std::log(sigmoid_out / (1 - sigmoid_out));
  for (auto& head : dispconv) {
    float* b = head->conv->bias.data();
    for (int64_t c = 0; c < head->conv->bias.numel(); ++c) b[c] = logit;
  }
}

PoseDecoder::PoseDecoder(Generator& gen, int64_t enc, int64_t hidden) {
  DD_CHECK(hidden >= 1, "PoseDecoder: hidden channels must be >= 1, got ", hidden);
  auto seq = register_module("net", std::make_shared<Module>());
  net[0] = seq->register_module("0", std::make_shared<Conv2d>(enc, hidden, 1, 1, 0, true, gen));
  net[1] = seq->register_module("1", std::make_shared<Conv2d>(hidden, hidden, 3, 1, 1, true, gen));
  net[2] = seq->register_module("2", std::make_shared<Conv2d>(hidden, hidden, 3, 1, 1, true, gen));
  net[3] = seq->register_module("3", std::make_shared<Conv2d>(hidden, 6, 1, 1, 0, true, gen));
}

Tensor PoseDecoder::forward(const Tensor& deepest) const {
  Tensor x = relu(net[0]->forward(deepest));
  x = relu(net[1]->forward(x));
  x = relu(net[2]->forward(x));
  x = net[3]->forward(x);                     // [B, 6, h, w]
  return mul(mean(x, {2, 3}), kOutputScale);  // [B, 6]
}

}  // namespace dd::nn
