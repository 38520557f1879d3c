// The method's networks: shapes, the cost volume wired in after layer1, the adaptive bins rule.
#include <algorithm>
#include <catch2/catch.hpp>
#include <vector>

#include "core/autograd.h"
#include "core/ops.h"
#include "dynamicdepth/config.h"
#include "dynamicdepth/model.h"
#include "dynamicdepth/networks.h"
#include "geometry/camera.h"
#include "geometry/pose.h"
#include "geometry/project.h"

using namespace dd;
using namespace dd::dynamicdepth;

TEST_CASE("MatchingNet gives four disparities and a 1/4-scale cost volume", "[networks]") {
  Generator gen(1);
  MatchingNet net(16, AdaptiveBins{0.5, 30.0}, gen);
  const int64_t B = 2, H = 64, W = 96;
  Tensor image = Tensor::rand({B, 3, H, W}, gen), lookup = Tensor::rand({B, 3, H, W}, gen);
  const geometry::Intrinsics intr{0.58, 0.5, 1.92, 0.5};
  Tensor K = geometry::K_batch({intr, intr}, W, H, 2),
         invK = geometry::inv_K_batch({intr, intr}, W, H, 2);
  Tensor T = Tensor::zeros({B, 4, 4});
  for (int b = 0; b < B; ++b) {
    for (int i = 0; i < 4; ++i) T.data()[b * 16 + i * 5] = 1.f;
    T.data()[b * 16 + 11] = -0.5f;  // half a metre forward
  }
  auto out = net.forward(image, lookup, K, invK, T, Tensor(), {true, false}, CostVolumeOptions{});
  REQUIRE(out.disparities.size() == 4);
  CHECK(out.disparities[0].shape() == Shape{B, 1, H, W});
  CHECK(out.cost_volume.cost.shape() == Shape{B, 16, H / 4, W / 4});
  // The second sample had use_cv = false: its cost volume and confidence are zero.
  const Tensor second = out.cost_volume.cost.narrow(0, 1, 1);
  CHECK(sum(abs(second)).item() == 0.f);
  CHECK(sum(out.cost_volume.confidence.narrow(0, 1, 1)).item() == 0.f);
  // Gradients reach the reduce conv and the first layers through the pre-matching features.
  sum(out.disparities[0]).backward();
  CHECK(net.encoder->reduce_conv->weight.grad().defined());
  CHECK(net.encoder->conv1->weight.grad().defined());
  const auto sd = net.state_dict();
  CHECK(sd.count("encoder.reduce_conv.0.weight") == 1);
  CHECK(sd.at("encoder.reduce_conv.0.weight").shape() == Shape{64, 64 + 16, 3, 3});
  CHECK(sd.count("encoder.min_depth_bin") == 1);
}

// A prior's batch [2, 1, 2, 2] of two samples: minima 2 and 4 (mean 3), maxima 10 and 30
// (mean 20).
static Tensor prior_with_mean_min_3_and_mean_max_20() {
  Tensor d = Tensor::full({2, 1, 2, 2}, 5.f);
  d.data()[0] = 2.f;
  d.data()[1] = 10.f;
  d.data()[4] = 4.f;
  d.data()[5] = 30.f;
  return d;
}

TEST_CASE("adaptive bins move 1% towards 0.9 min and 1.1 max of the prior", "[networks]") {
  Generator gen(2);
  MatchingEncoder enc(96, AdaptiveBins{0.1, 20.0}, gen);
  const Tensor d = prior_with_mean_min_3_and_mean_max_20();
  enc.update_bins(d);
  // new_min = max(0.1, 0.9 * 3) = 2.7: 0.99 * 0.1 + 0.01 * 2.7 = 0.126.
  CHECK(enc.min_depth_bin.item() == Approx(0.126));
  // new_max = 1.1 * 20 = 22: 0.99 * 20 + 0.01 * 22 = 20.02.
  CHECK(enc.max_depth_bin.item() == Approx(20.02));
  const Tensor h = enc.hypotheses();
  CHECK(h.numel() == 96);
  CHECK(h.at({0}) == Approx(0.126));
  CHECK(h.at({95}) == Approx(20.02));
  // With momentum 0.9 (config bins_momentum) the same batch moves each bound 10 %:
  // 0.9 * 0.126 + 0.1 * 2.7 = 0.3834 and 0.9 * 20.02 + 0.1 * 22 = 20.218.
  enc.update_bins(d, 0.1, 0.9);
  CHECK(enc.min_depth_bin.item() == Approx(0.3834));
  CHECK(enc.max_depth_bin.item() == Approx(20.218));
}

TEST_CASE("bins_min_factor and bins_max_factor set the bounds' targets", "[networks]") {
  Generator gen(2);
  MatchingEncoder enc(96, AdaptiveBins{0.1, 20.0}, gen);
  const Tensor d = prior_with_mean_min_3_and_mean_max_20();
  // Factors 0.5 and 2, momentum 0.5: new_min = 1.5, so 0.5 * 0.1 + 0.5 * 1.5 = 0.8;
  // new_max = 40, so 0.5 * 20 + 0.5 * 40 = 30.
  enc.update_bins(d, 0.1, 0.5, 0.5, 2.0);
  CHECK(enc.min_depth_bin.item() == Approx(0.8));
  CHECK(enc.max_depth_bin.item() == Approx(30.0));
  // The floor still holds: a factor that would put the target at 0.03 gives 0.1.
  enc.update_bins(d, 0.1, 0.0, 0.01, 1.0);
  CHECK(enc.min_depth_bin.item() == Approx(0.1));
  CHECK(enc.max_depth_bin.item() == Approx(20.0));
  // The config keys reach the trainer's call; out-of-range values are refused by name.
  const Config c =
      config_from_json(R"({"bins_min_factor": 0.5, "bins_max_factor": 2.0})", "cfg.json");
  CHECK(c.bins_min_factor == 0.5);
  CHECK(c.bins_max_factor == 2.0);
  CHECK_THROWS_WITH(config_from_json(R"({"bins_min_factor": 0})", "cfg.json"),
                    Catch::Contains("'bins_min_factor' must be in (0, 1], got 0"));
  CHECK_THROWS_WITH(config_from_json(R"({"bins_max_factor": 0.9})", "cfg.json"),
                    Catch::Contains("'bins_max_factor' must be at least 1, got 0.9"));
}

TEST_CASE("depth_binning inverse spaces the hypotheses evenly in disparity", "[networks]") {
  Generator gen(2);
  // Bounds 1 and 4, four bins: disparities 1/4, 1/2, 3/4, 1 evenly spaced, so depths 4, 2, 4/3, 1,
  // read in increasing depth: 1, 4/3, 2, 4 (linear spacing would give 1, 2, 3, 4).
  MatchingEncoder inverse(4, AdaptiveBins{1.0, 4.0, BinSpacing::kInverse}, gen, 8);
  const std::vector<float> h = inverse.hypotheses().to_vector();
  REQUIRE(h.size() == 4);
  CHECK(h[0] == 1.f);
  CHECK(h[1] == Approx(4.0 / 3.0));
  CHECK(h[2] == Approx(2.0));
  CHECK(h[3] == 4.f);
  MatchingEncoder linear(4, AdaptiveBins{1.0, 4.0}, gen, 8);
  CHECK(linear.hypotheses().to_vector() == std::vector<float>{1.f, 2.f, 3.f, 4.f});
  // The config key chooses the spacing; anything else is refused by name.
  Config c;
  c.depth_binning = "inverse";
  c.num_depth_bins = 4;
  c.min_depth_bin = 1.0;
  c.max_depth_bin = 4.0;
  c.encoder_width = c.pose_width = 8;
  DynamicDepthModel model(c, gen);
  CHECK(model.matching->encoder->hypotheses().to_vector()[1] == Approx(4.0 / 3.0));
  CHECK_THROWS_WITH(config_from_json(R"({"depth_binning": "log"})", "cfg.json"),
                    Catch::Contains("'depth_binning' must be linear or inverse, got 'log'"));
}

TEST_CASE("bins_momentum of 1 or more is refused by name", "[networks]") {
  CHECK_THROWS_WITH(config_from_json(R"({"bins_momentum": 1.0})", "cfg.json"),
                    Catch::Contains("'bins_momentum' must be in [0, 1)"));
}

TEST_CASE("initial_depth sets the disparity heads so an untrained model starts near that depth",
          "[networks]") {
  Config c;
  c.initial_depth = 3.0;
  Generator gen(3);
  DynamicDepthModel model(c, gen);
  // 1 / (1/100 + (1/0.1 - 1/100) s) = 3  ->  s = (1/3 - 0.01) / 9.99 = 0.032365, logit -3.3980.
  for (const auto* decoder : {model.prior->depth.get(), model.matching->depth.get()})
    for (const auto& head : decoder->dispconv)
      for (int64_t i = 0; i < head->conv->bias.numel(); ++i)
        CHECK(head->conv->bias.data()[i] == Approx(-3.3980).margin(1e-3));
  // The heads' random weights move each logit by a few tenths, so the untrained depth of a random
  // image stays within a factor 1.5 of 3 (Monodepth2's own start, sigmoid 0.5, is 0.2).
  NoGradGuard no_grad;
  model.eval();
  Tensor image = Tensor::rand({1, 3, 64, 96}, gen);
  const Tensor depth = geometry::disp_to_depth(model.prior->forward(image)[0], 0.1f, 100.f);
  const float* d = depth.data();
  std::vector<float> v(d, d + depth.numel());
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  CHECK(v[v.size() / 2] > 2.f);
  CHECK(v[v.size() / 2] < 4.5f);
}

TEST_CASE("initial_depth outside (min_depth, max_depth) is refused by name", "[networks]") {
  CHECK_THROWS_WITH(config_from_json(R"({"initial_depth": 200})", "cfg.json"),
                    Catch::Contains("'initial_depth' must be 0"));
}

TEST_CASE("initial_forward_motion starts the pose net's translation straight ahead", "[networks]") {
  Generator gen(4);
  NetworkWidths widths;
  widths.pose = 8;
  PoseNet net(gen, widths);
  net.set_initial_forward_motion(0.01);
  // The last conv's bias for t_z is -0.01 / 0.01 = -1; with its weights and other biases zeroed
  // the output is that bias averaged over the map times 0.01, whatever the frames.
  {
    NoGradGuard no_grad;
    net.pose->net[3]->weight.fill_(0.f);
    for (int i = 0; i < 5; ++i) net.pose->net[3]->bias.data()[i] = 0.f;
  }
  CHECK(net.pose->net[3]->bias.data()[5] == -1.f);
  const Tensor a = Tensor::rand({1, 3, 64, 64}, gen), b = Tensor::rand({1, 3, 64, 64}, gen);
  const std::vector<float> v = net.forward(a, b).to_vector();
  REQUIRE(v.size() == 6);
  for (int i = 0; i < 5; ++i) CHECK(v[size_t(i)] == 0.f);
  CHECK(v[5] == Approx(-0.01f));
  // For (t-1, t) the model inverts it: T_{t->t-1} moves a point of camera t 0.01 farther away,
  // as a camera that drove 0.01 forward between t-1 and t sees it.
  const Tensor T = geometry::pose_vec_to_mat(net.forward(a, b), /*invert=*/true);
  CHECK(T.at({0, 2, 3}) == Approx(0.01f));
  CHECK(T.at({0, 0, 3}) == 0.f);
  // The config key reaches the model; a negative distance is refused by name.
  Config c;
  c.initial_forward_motion = 0.02;
  c.encoder_width = c.pose_width = 8;
  DynamicDepthModel model(c, gen);
  CHECK(model.pose->pose->net[3]->bias.data()[5] == Approx(-2.f));
  CHECK_THROWS_WITH(config_from_json(R"({"initial_forward_motion": -1})", "cfg.json"),
                    Catch::Contains("'initial_forward_motion' must be 0 (off) or positive"));
}

TEST_CASE("zero_init_residual starts every ResNet block as its shortcut", "[networks]") {
  Generator gen(5);
  nn::ResNet18Encoder encoder(1, gen, 8);
  encoder.zero_init_residual();
  for (const auto& block : encoder.blocks) {
    const std::vector<float> scale = block->bn2->weight.to_vector();
    CHECK(std::all_of(scale.begin(), scale.end(), [](float s) { return s == 0.f; }));
  }
  // With bn2's scale 0 (and its shift 0) the residual branch outputs exactly 0: layer1.0 (stride
  // 1, no downsampling) is relu(x) and layer2.0 is relu(down_bn(down_conv(x))), to the bit.
  NoGradGuard no_grad;
  const Tensor x = add(Tensor::rand({2, 8, 8, 8}, gen), -0.5f);
  CHECK(encoder.blocks[0]->forward(x).to_vector() == relu(x).to_vector());
  const auto& down = encoder.blocks[2];
  REQUIRE(down->downsample);
  CHECK(down->forward(x).to_vector() ==
        relu(down->down_bn->forward(down->down_conv->forward(x))).to_vector());
  // The config key reaches the three encoders; without it the scales stay torchvision's 1.
  Config c;
  c.encoder_width = c.pose_width = 8;
  for (const bool zero : {false, true}) {
    c.zero_init_residual = zero;
    DynamicDepthModel model(c, gen);
    for (const auto* e : {static_cast<nn::ResNet18Encoder*>(model.prior->encoder.get()),
                          static_cast<nn::ResNet18Encoder*>(model.pose->encoder.get()),
                          static_cast<nn::ResNet18Encoder*>(model.matching->encoder.get())}) {
      CHECK(e->blocks.size() == 8);
      CHECK(e->blocks.back()->bn2->weight.to_vector()[0] == (zero ? 0.f : 1.f));
    }
  }
}

TEST_CASE("a static-camera sample's cost volume gets no occlusion from t-1", "[networks]") {
  // Sample 0 keeps its occlusion, averaged over 4x4 blocks: the left half of an 8x8 O gives the
  // 2x2 grid's left column 1, the right 0. Sample 1 looks up the target itself (static camera),
  // which has no region that t-1 never saw: all zeros.
  Tensor O = Tensor::zeros({2, 1, 8, 8});
  for (int64_t b = 0; b < 2; ++b) {
    for (int64_t y = 0; y < 8; ++y) {
      for (int64_t x = 0; x < 4; ++x) O.data()[(b * 8 + y) * 8 + x] = 1.f;
    }
  }
  const Tensor Oq = cost_volume_occlusion(O, Tensor::from_vector({0, 1}, {2}));
  REQUIRE(Oq.shape() == Shape{2, 1, 2, 2});
  // (This expected vector is the one GCC 12.2 with AVX-512 stored as {1, 0, 1, 0, 1, 0, 1, 0}:
  // cmake/constant_store_probe.cpp.)
  CHECK(Oq.to_vector() == std::vector<float>{1, 0, 1, 0, 0, 0, 0, 0});
  CHECK_THROWS_WITH(cost_volume_occlusion(O, Tensor::zeros({3})),
                    Catch::Contains("static_camera [B], got [2, 1, 8, 8] and [3]"));
}
