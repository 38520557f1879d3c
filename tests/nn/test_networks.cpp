// The networks end to end: output shapes, gradients reaching every parameter, and a training step
// that, repeated, allocates nothing from the system.
#include <array>
#include <catch2/catch.hpp>

#include "core/autograd.h"
#include "nn/decoders.h"
#include "nn/optim.h"
#include "nn/resnet.h"

using namespace dd;
using namespace dd::nn;

TEST_CASE("encoder and depth decoder give Monodepth2's shapes", "[networks]") {
  Generator gen(5);
  ResNet18Encoder enc(1, gen);
  DepthDecoder dec(gen);
  Tensor x = Tensor::rand({2, 3, 64, 96}, gen);
  auto feats = enc.forward(x);
  REQUIRE(feats.size() == 5);
  CHECK(feats[0].shape() == Shape{2, 64, 32, 48});
  CHECK(feats[1].shape() == Shape{2, 64, 16, 24});
  CHECK(feats[2].shape() == Shape{2, 128, 8, 12});
  CHECK(feats[3].shape() == Shape{2, 256, 4, 6});
  CHECK(feats[4].shape() == Shape{2, 512, 2, 3});
  auto disps = dec.forward(feats);
  CHECK(disps[0].shape() == Shape{2, 1, 64, 96});
  CHECK(disps[3].shape() == Shape{2, 1, 8, 12});
  for (const Tensor& d : disps) {
    const auto v = d.to_vector();
    for (float f : v) REQUIRE((f > 0.f && f < 1.f));  // sigmoid output
  }
  CHECK_THROWS_WITH(
      enc.forward(Tensor::zeros({1, 6, 64, 64})),
      Catch::Contains("input must be [B, 3, H, W] for 1 frame(s), got [1, 6, 64, 64]"));
}

TEST_CASE("a narrower encoder and decoder keep Monodepth2's shapes", "[networks]") {
  Generator gen(5);
  ResNet18Encoder enc(1, gen, 16);
  DepthDecoder dec(gen, enc.channels, 4);
  CHECK(dec.channels == std::array<int64_t, 5>{4, 8, 16, 32, 64});
  // Level 1's second ConvBlock sees its own 8 channels and the encoder's 1/2-scale map's 16;
  // level 0 has no skip.
  CHECK(dec.upconv1[1]->conv->conv->weight.shape() == Shape{8, 8 + 16, 3, 3});
  CHECK(dec.upconv1[0]->conv->conv->weight.shape() == Shape{4, 4, 3, 3});
  const auto disps = dec.forward(enc.forward(Tensor::rand({2, 3, 64, 96}, gen)));
  CHECK(disps[0].shape() == Shape{2, 1, 64, 96});
  CHECK(disps[3].shape() == Shape{2, 1, 8, 12});
  PoseDecoder pose(gen, 128, 64);
  CHECK(pose.net[1]->weight.shape() == Shape{64, 64, 3, 3});
  CHECK(pose.forward(Tensor::rand({2, 128, 2, 3}, gen)).shape() == Shape{2, 6});
}

TEST_CASE("pose network: B x 6 outputs at 0.01 scale, gradients reach every parameter",
          "[networks]") {
  Generator gen(6);
  ResNet18Encoder enc(2, gen);
  PoseDecoder dec(gen);
  Tensor pair = Tensor::rand({2, 6, 64, 64}, gen);
  Tensor pose = dec.forward(enc.forward(pair)[4]);
  CHECK(pose.shape() == Shape{2, 6});
  sum(mul(pose, pose)).backward();
  for (auto& [name, p] : enc.named_parameters()) {
    INFO(name);
    REQUIRE(p.grad().defined());
  }
  for (auto& [name, p] : dec.named_parameters()) {
    INFO(name);
    REQUIRE(p.grad().defined());
  }
}

TEST_CASE("a repeated training step is served from the pool", "[networks]") {
  Generator gen(7);
  ResNet18Encoder enc(1, gen);
  DepthDecoder dec(gen);
  NamedTensors params = enc.named_parameters();
  for (auto& p : dec.named_parameters()) params.push_back(p);
  Adam adam(params, AdamOptions{});
  Tensor x = Tensor::rand({1, 3, 64, 64}, gen);
  auto step = [&] {
    adam.zero_grad();
    auto disps = dec.forward(enc.forward(x));
    Tensor loss = mean(disps[0]);
    for (int s = 1; s < 4; ++s) loss = add(loss, mean(disps[s]));
    loss.backward();
    adam.step();
    return loss.item();
  };
  step();
  step();  // the pool has seen every size class by now
  const PoolStats before = pool_stats();
  step();
  CHECK(pool_stats().system_allocs == before.system_allocs);
}
