// Module registration, dotted names, train/eval, all-or-nothing state loading.
#include <array>
#include <catch2/catch.hpp>

#include "core/autograd.h"
#include "nn/layers.h"
#include "nn/resnet.h"

using namespace dd;
using namespace dd::nn;

namespace {
struct Tiny : Module {
  std::shared_ptr<Conv2d> conv;
  std::shared_ptr<BatchNorm2d> bn;
  explicit Tiny(Generator& gen) {
    conv = register_module("conv", std::make_shared<Conv2d>(2, 3, 3, 1, 1, true, gen));
    bn = register_module("bn", std::make_shared<BatchNorm2d>(3));
  }
};
}  // namespace

TEST_CASE("parameters and buffers have dotted names in registration order", "[module]") {
  Generator gen(1);
  Tiny m(gen);
  std::vector<std::string> names;
  for (auto& [n, t] : m.named_parameters()) names.push_back(n);
  CHECK(names == std::vector<std::string>{"conv.weight", "conv.bias", "bn.weight", "bn.bias"});
  names.clear();
  for (auto& [n, t] : m.named_buffers()) names.push_back(n);
  CHECK(names ==
        std::vector<std::string>{"bn.running_mean", "bn.running_var", "bn.num_batches_tracked"});
  CHECK(m.state_dict().size() == 7);
  for (const Tensor& p : m.parameters()) CHECK(p.requires_grad());
  m.eval();
  CHECK(!m.bn->is_training());
  m.train();
  CHECK(m.bn->is_training());
}

TEST_CASE("load_state_dict is all-or-nothing and names the tensor", "[module]") {
  Generator gen(2);
  Tiny m(gen);
  StateDict good;
  for (auto& [n, t] : m.state_dict()) good[n] = Tensor::full(t.shape(), 0.5f);
  StateDict bad = good;
  bad["bn.bias"] = Tensor::zeros({4});
  const float before = m.conv->weight.at({0, 0, 0, 0});
  CHECK_THROWS_WITH(m.load_state_dict(bad, "w.safetensors"),
                    Catch::Contains("w.safetensors: tensor 'bn.bias' has shape [4] but the module "
                                    "expects [3]"));
  CHECK(m.conv->weight.at({0, 0, 0, 0}) == before);  // nothing was written
  StateDict missing = good;
  missing.erase("conv.bias");
  CHECK_THROWS_WITH(m.load_state_dict(missing), Catch::Contains("missing tensor 'conv.bias'"));
  StateDict extra = good;
  extra["fc.weight"] = Tensor::zeros({1});
  CHECK_THROWS_WITH(m.load_state_dict(extra), Catch::Contains("unexpected tensor 'fc.weight'"));
  m.load_state_dict(good);
  CHECK(m.conv->weight.at({1, 1, 2, 2}) == 0.5f);
  CHECK(m.bn->running_var.at({2}) == 0.5f);
}

TEST_CASE("ResNet18 encoder has torchvision's names and parameter count", "[module]") {
  Generator gen(3);
  ResNet18Encoder enc(1, gen);
  const auto params = enc.named_parameters();
  int64_t count = 0;
  for (auto& [n, t] : params) count += t.numel();
  // torchvision resnet18 has 11,689,512 parameters; without fc (512 * 1000 + 1000) 11,176,512.
  CHECK(count == 11176512);
  const StateDict sd = enc.state_dict();
  for (const char* name :
       {"conv1.weight", "bn1.running_mean", "layer1.0.conv1.weight", "layer2.0.downsample.0.weight",
        "layer2.0.downsample.1.running_var", "layer4.1.bn2.bias"}) {
    INFO(name);
    CHECK(sd.count(name) == 1);
  }
  CHECK(sd.at("layer3.0.conv1.weight").shape() == Shape{256, 128, 3, 3});
  ResNet18Encoder pose_enc(2, gen);
  CHECK(pose_enc.conv1->weight.shape() == Shape{64, 6, 7, 7});
}

TEST_CASE("a ResNet18 of width w has channels w to 8w and 2724 w^2 + 297 w parameters",
          "[module]") {
  // Counting by hand: conv1 3*49*w + bn1 2w; layer1 two blocks of two w->w 3x3 convs and BNs,
  // 36 w^2 + 8 w; layer2 (w -> 2w, with the 1x1 downsample) 128 w^2 + 20 w; layer3 and layer4
  // are layer2 at 2w and 4w: 512 w^2 + 40 w and 2048 w^2 + 80 w. At w = 64 that is 11,176,512,
  // torchvision's count above; at w = 32: 2724 * 1024 + 297 * 32 = 2,798,880.
  Generator gen(3);
  ResNet18Encoder enc(1, gen, 32);
  int64_t count = 0;
  for (auto& [n, t] : enc.named_parameters()) count += t.numel();
  CHECK(count == 2798880);
  CHECK(enc.channels == std::array<int64_t, 5>{32, 32, 64, 128, 256});
  const auto features = enc.forward(Tensor::rand({1, 3, 64, 64}, gen));
  CHECK(features[0].shape() == Shape{1, 32, 32, 32});
  CHECK(features[4].shape() == Shape{1, 256, 2, 2});
  // ImageNet's weights have width 64's shapes: refused up front, naming the file and the width.
  ResNet18Encoder full(1, gen);
  CHECK_THROWS_WITH(enc.load_pretrained(full.state_dict(), "r18.safetensors"),
                    Catch::Contains("r18.safetensors: ImageNet weights are for a ResNet18 of width "
                                    "64, but this encoder has width 32"));
}

TEST_CASE("an N-frame encoder loads ImageNet weights with conv1 repeated and divided by N",
          "[module]") {
  Generator gen(4);
  ResNet18Encoder single(1, gen), pair(2, gen);
  StateDict imagenet = single.state_dict();
  imagenet["fc.weight"] = Tensor::zeros({1000, 512});  // ignored
  pair.load_pretrained(imagenet, "imagenet");
  const float w = single.conv1->weight.at({5, 1, 3, 4});
  CHECK(pair.conv1->weight.at({5, 1, 3, 4}) == Approx(w / 2));
  CHECK(pair.conv1->weight.at({5, 4, 3, 4}) == Approx(w / 2));  // channel 1 of the second frame
  CHECK(pair.blocks[3]->conv2->weight.at({0, 0, 0, 0}) ==
        single.blocks[3]->conv2->weight.at({0, 0, 0, 0}));
}
