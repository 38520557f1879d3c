// Tests of dynamicdepth/metrics.h and report.h: cases small enough to check by hand (each states
// the numbers it expects and where they come from), the crops, the disparity-space resize, the
// dynamic-object metrics over S_t only, averaging over images, and the report's tables and JSON.
#include <catch2/catch.hpp>
#include <cmath>
#include <nlohmann/json.hpp>
#include <vector>

#include <opencv2/core.hpp>

#include "dynamicdepth/data/image_io.h"
#include "dynamicdepth/data/sample.h"
#include "dynamicdepth/metrics.h"
#include "dynamicdepth/report.h"

using dd::Tensor;
namespace ddd = dd::dynamicdepth;

namespace {

Tensor map_of(const std::vector<float>& v, int64_t H, int64_t W) {
  return Tensor::from_vector(v, {1, H, W});
}

ddd::EvalOptions no_scaling() {
  ddd::EvalOptions o;
  o.median_scaling = false;
  return o;
}

}  // namespace

TEST_CASE("evaluate: a prediction of twice the GT has ratio 0.5 and no error", "[evaluate]") {
  // Median scaling multiplies by median(gt) / median(2 gt) = 0.5 exactly (doubling is exact in
  // float), so the scaled prediction equals the GT: every error 0, every delta 1.
  std::vector<float> gt, pred;
  for (int i = 0; i < 6 * 7; ++i) {
    gt.push_back(1.f + 0.37f * float(i));
    pred.push_back(2.f * gt.back());
  }
  const ddd::ImageEval e = ddd::evaluate_image(map_of(pred, 6, 7), map_of(gt, 6, 7), {}, {});
  CHECK(e.ratio == 0.5);
  CHECK(e.n_valid == 42);
  CHECK(e.all.abs_rel == 0);
  CHECK(e.all.sq_rel == 0);
  CHECK(e.all.rmse == 0);
  CHECK(e.all.rmse_log == 0);
  CHECK(e.all.a1 == 1);
  CHECK(e.all.a2 == 1);
  CHECK(e.all.a3 == 1);
}

TEST_CASE("evaluate: two pixels by hand", "[evaluate]") {
  // gt = {2, 4}, pred = {1, 4}. Medians 3 and 2.5 (numpy: mean of the two middle values), ratio
  // 1.2, scaled pred = {1.2, 4.8}:
  //   abs_rel  = (0.8 / 2 + 0.8 / 4) / 2        = 0.3
  //   sq_rel   = (0.64 / 2 + 0.64 / 4) / 2      = 0.24
  //   rmse     = sqrt((0.64 + 0.64) / 2)        = 0.8
  //   rmse_log = sqrt((ln(2/1.2)^2 + ln(4/4.8)^2) / 2)
  //   thresholds max(g/p, p/g) = {1.667, 1.2}: a1 = a2 = 0.5 (1.667 >= 1.5625), a3 = 1 (< 1.953).
  const Tensor gt = map_of({2, 4}, 1, 2), pred = map_of({1, 4}, 1, 2);
  const ddd::ImageEval e = ddd::evaluate_image(pred, gt, {}, {});
  CHECK(e.ratio == Approx(1.2));
  CHECK(e.all.abs_rel == Approx(0.3));
  CHECK(e.all.sq_rel == Approx(0.24));
  CHECK(e.all.rmse == Approx(0.8));
  const double l1 = std::log(2 / 1.2), l2 = std::log(4 / 4.8);
  CHECK(e.all.rmse_log == Approx(std::sqrt((l1 * l1 + l2 * l2) / 2)));  // 0.3835
  CHECK(e.all.a1 == 0.5);
  CHECK(e.all.a2 == 0.5);
  CHECK(e.all.a3 == 1.0);

  // Without median scaling: |2 - 1| / 2 and 0 -> abs_rel 0.25, ratio 1.
  const ddd::ImageEval m = ddd::evaluate_image(pred, gt, {}, no_scaling());
  CHECK(m.ratio == 1);
  CHECK(m.all.abs_rel == Approx(0.25));

  // compute_errors on its own: the same numbers from the scaled pair.
  const ddd::DepthMetrics c = ddd::compute_errors({2.f, 4.f}, {1.2f, 4.8f});
  CHECK(c.abs_rel == Approx(0.3));
  CHECK(c.rmse == Approx(0.8));
}

TEST_CASE("evaluate: GT at or below 1e-3 or above 80 is ignored, 80 itself counts", "[evaluate]") {
  // The two pixels of the hand case plus four that must not count: no measurement (0), exactly
  // min_depth (1e-3, the interval is open there), 80.5 and 1000 m. Same numbers as by hand.
  const Tensor gt = map_of({2, 4, 0, 1e-3f, 80.5f, 1000}, 2, 3);
  const Tensor pred = map_of({1, 4, 50, 0.01f, 0.1f, 7}, 2, 3);
  const ddd::ImageEval e = ddd::evaluate_image(pred, gt, {}, {});
  CHECK(e.n_valid == 2);
  CHECK(e.ratio == Approx(1.2));
  CHECK(e.all.abs_rel == Approx(0.3));

  // GT exactly 80 is kept (the interval is closed at max_depth): ratio 80 / 40 = 2.
  const ddd::ImageEval f = ddd::evaluate_image(map_of({40}, 1, 1), map_of({80}, 1, 1), {}, {});
  CHECK(f.n_valid == 1);
  CHECK(f.ratio == 2);

  // max_depth is configurable: at 50, 80.5 is still out and so is a 60 m pixel.
  ddd::EvalOptions o;
  o.max_depth = 50;
  const ddd::ImageEval g =
      ddd::evaluate_image(map_of({1, 4, 3}, 1, 3), map_of({2, 4, 60}, 1, 3), {}, o);
  CHECK(g.n_valid == 2);
  CHECK(g.all.abs_rel == Approx(0.3));
}

TEST_CASE("evaluate: the scaled prediction is clamped to 1e-3 .. 80", "[evaluate]") {
  // gt = {10, 10, 10}, pred = {1, 1, 100}: ratio 10 / 1 = 10, scaled {10, 10, 1000} -> clamped to
  // 80: abs_rel = (70 / 10) / 3 = 7 / 3.
  const ddd::ImageEval e =
      ddd::evaluate_image(map_of({1, 1, 100}, 1, 3), map_of({10, 10, 10}, 1, 3), {}, {});
  CHECK(e.ratio == 10);
  CHECK(e.all.abs_rel == Approx(7.0 / 3.0));
}

TEST_CASE("evaluate: crop boxes (Garg, Cityscapes, explicit) and their effect", "[evaluate]") {
  // Monodepth2: crop = [0.40810811 h, 0.99189189 h, 0.03594771 w, 0.96405229 w].astype(int32):
  // for 375 x 1242 rows 153 .. 371 (0.99189189 * 375 = 371.96, truncated) and columns 44 .. 1197,
  // half-open as the numpy slices crop[0]:crop[1], crop[2]:crop[3].
  const dd::data::CropBox b = ddd::eval_crop_box(ddd::EvalOptions::kitti_eigen(), 375, 1242);
  CHECK(b.top == 153);
  CHECK(b.bottom == 371);
  CHECK(b.left == 44);
  CHECK(b.right == 1197);
  // Cityscapes, 768 x 2048 (after the hood crop): ManyDepth's [256:, 192:1856].
  const dd::data::CropBox c = ddd::eval_crop_box(ddd::EvalOptions::cityscapes(), 768, 2048);
  CHECK(c.top == 256);
  CHECK(c.bottom == 768);
  CHECK(c.left == 192);
  CHECK(c.right == 1856);
  // No crop: the whole image.
  const dd::data::CropBox n = ddd::eval_crop_box({}, 5, 7);
  CHECK((n.top == 0 && n.bottom == 5 && n.left == 0 && n.right == 7));

  // GT 10 m everywhere; the prediction is right (10) inside the Garg box and 1 m outside it. With
  // the crop only the inside counts: ratio 1, no error, 218 x 1153 = 251354 pixels.
  const int64_t H = 375, W = 1242;
  Tensor gt = Tensor::full({1, H, W}, 10.f), pred = Tensor::full({1, H, W}, 1.f);
  for (int64_t y = b.top; y < b.bottom; ++y)
    for (int64_t x = b.left; x < b.right; ++x) pred.data()[y * W + x] = 10.f;
  const ddd::ImageEval e = ddd::evaluate_image(pred, gt, {}, ddd::EvalOptions::kitti_eigen());
  CHECK(e.n_valid == 218 * 1153);
  CHECK(e.ratio == 1);
  CHECK(e.all.abs_rel == 0);
  // Without it the 1 m pixels count (and the median is still 10: most pixels are inside).
  const ddd::ImageEval all = ddd::evaluate_image(pred, gt, {}, {});
  CHECK(all.n_valid == H * W);
  CHECK(all.all.abs_rel > 0.1);

  // An explicit box; one that does not fit throws naming the sizes.
  ddd::EvalOptions o;
  o.crop = ddd::EvalCrop::Box;
  o.box = {0, 1, 1, 2};  // only pixel (0, 1)
  const ddd::ImageEval p =
      ddd::evaluate_image(map_of({1, 4, 3, 3}, 2, 2), map_of({2, 4, 6, 8}, 2, 2), {}, o);
  CHECK(p.n_valid == 1);
  CHECK(p.all.abs_rel == 0);
  o.box = {0, 3, 0, 2};
  CHECK_THROWS_WITH(ddd::eval_crop_box(o, 2, 2), Catch::Contains("does not fit a 2 x 2"));
}

TEST_CASE("evaluate: the prediction is resized as a disparity", "[evaluate]") {
  // depth {1, 0.5} -> disparity {1, 2}; OpenCV's bilinear to width 4 (half-pixel centres, source
  // x = (x + 0.5) / 2 - 0.5 = -0.25, 0.25, 0.75, 1.25, clamped at the borders) gives disparities
  // {1, 1.25, 1.75, 2}, i.e. depths {1, 0.8, 4/7, 0.5}. Resizing the depth would give
  // {1, 0.875, 0.625, 0.5}.
  const ddd::AlignedPrediction a =
      ddd::align_prediction(map_of({1, 0.5f}, 1, 2), map_of({1, 1, 1, 1}, 1, 4), no_scaling());
  REQUIRE(a.depth.shape() == dd::Shape{1, 1, 4});
  const std::vector<float> d = a.depth.to_vector();
  CHECK(d[0] == Approx(1.0));
  CHECK(d[1] == Approx(0.8));
  CHECK(d[2] == Approx(4.0 / 7.0));
  CHECK(d[3] == Approx(0.5));
  CHECK(a.n_valid == 4);
  // So a GT equal to those depths has no error, also at a 2 x 4 size from a 1 x 2 prediction.
  const ddd::ImageEval e = ddd::evaluate_image(
      map_of({1, 0.5f}, 1, 2), map_of({1, 0.8f, 4.f / 7.f, 0.5f}, 1, 4), {}, no_scaling());
  CHECK(e.all.abs_rel == Approx(0).margin(1e-6));
  CHECK(e.all.a1 == 1);
}

TEST_CASE("evaluate: dynamic metrics only over S_t, reusing the image's ratio", "[evaluate]") {
  // gt {2, 4, 6, 8}, pred {2, 4, 6, 16}: medians 5 and 5 -> ratio 1. All pixels: abs_rel =
  // (8 / 8) / 4 = 0.25. S = {0, 1, 0, 1}: pixels 4 (exact) and 8 (off by 8): abs_rel 0.5.
  const Tensor gt = map_of({2, 4, 6, 8}, 2, 2), pred = map_of({2, 4, 6, 16}, 2, 2);
  const ddd::ImageEval e = ddd::evaluate_image(pred, gt, map_of({0, 1, 0, 1}, 2, 2), {});
  CHECK(e.ratio == 1);
  CHECK(e.all.abs_rel == Approx(0.25));
  CHECK(e.n_dynamic == 2);
  CHECK(e.dynamic.abs_rel == Approx(0.5));
  CHECK(e.dynamic.a1 == 0.5);

  // The ratio is the whole image's, not the dynamic pixels' own: gt {2, 4, 6, 8}, pred
  // {1, 2, 3, 8}: medians 5 and 2.5 -> ratio 2, scaled {2, 4, 6, 16}. S = pixel 0 only: exact
  // (its own ratio would be 2 as well); S = pixel 3 only: (16 - 8) / 8 = 1.
  const Tensor pred2 = map_of({1, 2, 3, 8}, 2, 2);
  CHECK(ddd::evaluate_image(pred2, gt, map_of({1, 0, 0, 0}, 2, 2), {}).dynamic.abs_rel == 0);
  const ddd::ImageEval f = ddd::evaluate_image(pred2, gt, map_of({0, 0, 0, 1}, 2, 2), {});
  CHECK(f.ratio == 2);
  CHECK(f.dynamic.abs_rel == Approx(1.0));

  // The mask is nearest-resized to the GT: a 1 x 2 mask {0, 1} on a 2 x 4 GT marks the right two
  // columns (source column floor((x + 0.5) / 2) = 0, 0, 1, 1). GT 1..8 row-major, pred = GT except
  // the right columns doubled: medians 4.5 and 6.5 differ, so use no scaling to keep it exact.
  const Tensor gt24 = map_of({1, 2, 3, 4, 5, 6, 7, 8}, 2, 4);
  const Tensor pred24 = map_of({1, 2, 6, 8, 5, 6, 14, 16}, 2, 4);
  const ddd::ImageEval g = ddd::evaluate_image(pred24, gt24, map_of({0, 1}, 1, 2), no_scaling());
  CHECK(g.n_dynamic == 4);
  CHECK(g.dynamic.abs_rel == Approx(1.0));  // every dynamic pixel off by 100 %
  CHECK(g.all.abs_rel == Approx(0.5));

  // Dynamic pixels without valid GT do not count: S everywhere, GT only at pixel 1.
  const ddd::ImageEval h =
      ddd::evaluate_image(map_of({3, 3}, 1, 2), map_of({0, 4}, 1, 2), map_of({1, 1}, 1, 2), {});
  CHECK(h.n_dynamic == 1);
  // No mask -> no dynamic pixels.
  CHECK(ddd::evaluate_image(pred, gt, {}, {}).n_dynamic == 0);
}

TEST_CASE("evaluate: a mask brought to the training size and back is not shifted", "[evaluate]") {
  // A car in columns 100..108 of a 416-wide label map (Cityscapes id 26), brought to the
  // training width 192 as the loaders do, then back to the 416-wide GT as evaluate_image does.
  // Centre-aligned both ways (OpenCV's INTER_NEAREST_EXACT): source column floor((x + 0.5)
  // 416 / 192) is in 100..108 for x in 46..49, and floor((X + 0.5) 192 / 416) is in 46..49 for
  // X in 100..107: the car comes back at its own left edge, one column narrower (the coarse grid
  // holds 4 columns of 2.17). INTER_NEAREST, floor(x 416 / 192), kept columns 47..50, which came
  // back as 102..109: two columns to the right.
  cv::Mat labels(4, 416, CV_8UC1, cv::Scalar(7));  // 7: road
  labels.colRange(100, 109).setTo(26);
  std::vector<float> small(size_t(4 * 192));
  dd::data::labels_to_mask(labels, 192, 4, /*binary=*/false, {26}, small.data());
  for (int64_t x = 0; x < 192; ++x) {
    INFO("training column " << x);
    CHECK(small[size_t(192 + x)] == ((x >= 46 && x <= 49) ? 1.f : 0.f));
  }
  const Tensor back = ddd::mask_at_size(Tensor::from_vector(small, {1, 4, 192}), 4, 416);
  for (int64_t x = 0; x < 416; ++x) {
    INFO("column " << x);
    CHECK(back.at({0, 1, x}) == ((x >= 100 && x <= 107) ? 1.f : 0.f));
  }
}

TEST_CASE("evaluate: averaging over images, ratios and counts", "[evaluate]") {
  ddd::Evaluator ev;
  // A: the two-pixel hand case with S on pixel 0: abs_rel 0.3, ratio 1.2, dynamic abs_rel 0.4.
  const ddd::ImageEval a = ev.add(map_of({1, 4}, 1, 2), map_of({2, 4}, 1, 2), map_of({1, 0}, 1, 2));
  CHECK(a.dynamic.abs_rel == Approx(0.4));
  // B: exact up to scale (ratio 0.5), no dynamic pixel.
  ev.add(map_of({4, 8}, 1, 2), map_of({2, 4}, 1, 2), map_of({0, 0}, 1, 2));
  // C: no valid GT at all: skipped, counted.
  const ddd::ImageEval c = ev.add(map_of({1, 1}, 1, 2), map_of({0, 0}, 1, 2));
  CHECK(c.n_valid == 0);

  const ddd::EvalResult r = ev.result();
  CHECK(r.images == 2);
  CHECK(r.images_dynamic == 1);
  CHECK(r.images_without_gt == 1);
  CHECK(r.all.abs_rel == Approx((0.3 + 0.0) / 2));  // mean over A and B
  CHECK(r.all.a3 == Approx(1.0));
  CHECK(r.dynamic.abs_rel == Approx(0.4));  // A only: B has no dynamic pixels
  // Ratios {1.2, 0.5}: mean 0.85, population std 0.35, median 0.85, std / median 0.35 / 0.85.
  CHECK(r.ratio_mean == Approx(0.85));
  CHECK(r.ratio_std == Approx(0.35));
  CHECK(r.ratio_median == Approx(0.85));
  CHECK(r.ratio_std_rel == Approx(0.35 / 0.85));
  CHECK(ev.images().size() == 3);
}

TEST_CASE("evaluate: the median-scaled constant-depth baseline", "[evaluate]") {
  // gt {2, 4, 6, 8}: the constant becomes median 5 everywhere: abs_rel = (3/2 + 1/4 + 1/6 + 3/8) /
  // 4 = 0.572917; any other constant gives the same.
  const Tensor gt = map_of({2, 4, 6, 8}, 2, 2);
  const ddd::ImageEval b = ddd::evaluate_constant_baseline(gt, {}, {});
  CHECK(b.all.abs_rel == Approx((1.5 + 0.25 + 1.0 / 6 + 0.375) / 4));
  CHECK(b.ratio == 5);
  const ddd::ImageEval seven = ddd::evaluate_image(Tensor::full({1, 3, 5}, 7.f), gt, {}, {});
  CHECK(seven.all.abs_rel == Approx(b.all.abs_rel));
  // Dynamic pixels too: S on pixel 3 -> |8 - 5| / 8.
  CHECK(ddd::evaluate_constant_baseline(gt, map_of({0, 0, 0, 1}, 2, 2), {}).dynamic.abs_rel ==
        Approx(0.375));
}

TEST_CASE("evaluate: a batch uses each sample's GT and the target's mask", "[evaluate]") {
  // B = 2, F = 2, target = 1. Sample 0: GT 1 x 2 {2, 4}, prediction {1, 4}, S_t on pixel 0 (the
  // other frame's mask marks pixel 1 and must not be used): abs_rel 0.3, dynamic 0.4. Sample 1 has
  // no depth and is skipped.
  dd::data::Batch batch;
  batch.size = 2;
  batch.target = 1;
  batch.has_depth = Tensor::from_vector({1, 0}, {2});
  batch.has_masks = Tensor::from_vector({1, 1}, {2});
  batch.masks = Tensor::from_vector({0, 1, 1, 0, 0, 0, 0, 0}, {2, 2, 1, 1, 2});
  batch.depth_gt = {map_of({2, 4}, 1, 2), Tensor()};
  const Tensor pred = Tensor::from_vector({1, 4, 5, 5}, {2, 1, 1, 2});
  ddd::Evaluator ev;
  ev.add_batch(batch, pred);
  REQUIRE(ev.images().size() == 1);
  CHECK(ev.images()[0].all.abs_rel == Approx(0.3));
  CHECK(ev.images()[0].n_dynamic == 1);
  CHECK(ev.images()[0].dynamic.abs_rel == Approx(0.4));
  CHECK_THROWS_WITH(ev.add_batch(batch, Tensor::ones({3, 1, 1, 2})),
                    Catch::Contains("must be [B, 1, h, w] with B = 2, got [3, 1, 1, 2]"));
}

TEST_CASE("evaluate: bad input throws naming the problem", "[evaluate]") {
  const Tensor gt = map_of({2, 4}, 1, 2);
  CHECK_THROWS_WITH(ddd::evaluate_image(map_of({0, 1}, 1, 2), gt, {}, {}),
                    Catch::Contains("predicted depth must be positive and finite, got 0 at row 0 "
                                    "column 0"));
  CHECK_THROWS_WITH(ddd::evaluate_image(Tensor::ones({3, 1, 2}), gt, {}, {}),
                    Catch::Contains("prediction must be [1, H, W]"));
  CHECK_THROWS_WITH(ddd::evaluate_image(map_of({1, 1}, 1, 2), Tensor(), {}, {}),
                    Catch::Contains("ground truth is undefined"));
}

TEST_CASE("report: tables in the paper's layout, markdown and JSON", "[evaluate]") {
  ddd::Evaluator ev;
  ev.add(map_of({1, 4}, 1, 2), map_of({2, 4}, 1, 2), map_of({1, 0}, 1, 2));  // abs_rel 0.3
  ddd::Evaluator base;
  base.add(ddd::evaluate_constant_baseline(map_of({2, 4}, 1, 2), map_of({1, 0}, 1, 2), {}));
  const auto rows = ddd::standard_rows(ev.result(), ev.result(), base.result());

  const std::string text = ddd::format_report(rows, ddd::TableFormat::Text);
  CHECK_THAT(text, Catch::Contains("DynamicDepth (ours, D_t)"));
  CHECK_THAT(text, Catch::Contains("depth prior D^pr"));
  CHECK_THAT(text, Catch::Contains("constant baseline"));
  CHECK_THAT(text, Catch::Contains("Abs Rel |   Sq Rel |     RMSE | RMSE log |   d<1.25"));
  CHECK_THAT(text, Catch::Contains("0.300"));  // abs_rel
  CHECK_THAT(text, Catch::Contains("0.400"));  // dynamic abs_rel
  CHECK_THAT(text, Catch::Contains("Dynamic objects (Table 2): 1 images"));
  const std::string md = ddd::format_table(rows, false, ddd::TableFormat::Markdown);
  CHECK_THAT(md, Catch::Contains("| DynamicDepth (ours, D_t) | 0.300 | 0.240 | 0.800 |"));
  CHECK_THAT(md, Catch::Contains("|---|---:|"));

  const nlohmann::json j = nlohmann::json::parse(ddd::report_json(rows));
  CHECK(j["final"]["abs_rel"].get<double>() == Approx(0.3));
  CHECK(j["final"]["abs_rel_dynamic"].get<double>() == Approx(0.4));
  CHECK(j["final"]["ratio_mean"].get<double>() == Approx(1.2));
  CHECK(j["final"]["ratio_std"].get<double>() == 0);
  CHECK(j["prior"]["a3"].get<double>() == 1);
  // Baseline: constant 3 against {2, 4}: abs_rel (1/2 + 1/4) / 2 = 0.375, dynamic 0.5.
  CHECK(j["baseline"]["abs_rel"].get<double>() == Approx(0.375));
  CHECK(j["baseline"]["abs_rel_dynamic"].get<double>() == Approx(0.5));
  CHECK(j["baseline"]["images"].get<int>() == 1);
  for (const char* k : ddd::DepthMetrics::keys()) {
    CHECK(j["final"].contains(k));
    CHECK(j["final"].contains(std::string(k) + "_dynamic"));
  }
  // No dynamic ground truth (KITTI's seven frames): the Table 2 part says so instead of zeros.
  ddd::Evaluator static_only;
  static_only.add(map_of({1, 4}, 1, 2), map_of({2, 4}, 1, 2), map_of({0, 0}, 1, 2));
  const auto static_rows =
      ddd::standard_rows(static_only.result(), static_only.result(), static_only.result());
  CHECK_THAT(ddd::format_table(static_rows, true, ddd::TableFormat::Markdown),
             Catch::Equals("Dynamic objects (Table 2): no image has ground truth on a dynamic "
                           "object\n"));
  auto dup = rows;
  dup[1].key = "final";
  CHECK_THROWS_WITH(ddd::report_json(dup), Catch::Contains("duplicate key \"final\""));
}
