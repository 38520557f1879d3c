// Tests of dynamicdepth/breakdown.h: the rows of a 1x4 image worked out by hand (no median scaling,
// so each pixel's error is read off directly), a mask at another size, pooling over two images,
// invalid ground truth, and the JSON.
#include <catch2/catch.hpp>
#include <cmath>
#include <nlohmann/json.hpp>
#include <vector>

#include "dynamicdepth/breakdown.h"

using dd::Tensor;
namespace ddd = dd::dynamicdepth;

namespace {

Tensor row_of(const std::vector<float>& v) {
  return Tensor::from_vector(v, {1, 1, int64_t(v.size())});
}

ddd::EvalOptions no_scaling() {
  ddd::EvalOptions o;
  o.median_scaling = false;
  return o;
}

const ddd::BreakdownRow& find(const std::vector<ddd::BreakdownRow>& rows, const std::string& n) {
  for (const auto& r : rows)
    if (r.name == n) return r;
  FAIL("no row " << n);
  return rows.front();
}

}  // namespace

TEST_CASE("breakdown: a 1x4 image by hand", "[breakdown]") {
  // GT 4, 8, 30, 60 m; prediction 4, 12, 15, 60: per-pixel Abs Rel 0, 0.5, 0.5, 0, and
  // ln(pred / gt) 0, ln 1.5, ln 0.5, 0. S_t marks the middle two pixels.
  ddd::ErrorBreakdown b(no_scaling());
  b.add(row_of({4, 12, 15, 60}), row_of({4, 8, 30, 60}), row_of({0, 1, 1, 0}));
  const auto rows = b.rows();
  REQUIRE(rows.size() == 11);  // all, five depth ranges, three column bands, static, dynamic
  CHECK(rows[0].name == "all");
  CHECK(rows[1].name == "0-5 m");
  CHECK(rows[5].name == "40-80 m");

  const auto& all = find(rows, "all");
  CHECK(all.pixels == 4);
  CHECK(all.share == Approx(1.0));
  CHECK(all.abs_rel == Approx(0.25));  // (0 + 0.5 + 0.5 + 0) / 4
  CHECK(all.contribution == Approx(0.25));

  // One pixel per range except 10-20 m, which is empty (zeros, not NaN).
  CHECK(find(rows, "0-5 m").abs_rel == Approx(0.0));
  CHECK(find(rows, "5-10 m").abs_rel == Approx(0.5));
  CHECK(find(rows, "5-10 m").log_ratio == Approx(std::log(1.5)));
  CHECK(find(rows, "10-20 m").pixels == 0);
  CHECK(find(rows, "10-20 m").abs_rel == 0.0);
  CHECK(find(rows, "20-40 m").log_ratio == Approx(std::log(0.5)));
  CHECK(find(rows, "20-40 m").contribution == Approx(0.125));  // share 1/4 x 0.5

  const auto& dyn = find(rows, "dynamic");
  CHECK(dyn.pixels == 2);
  CHECK(dyn.share == Approx(0.5));
  CHECK(dyn.abs_rel == Approx(0.5));
  CHECK(dyn.log_ratio == Approx((std::log(1.5) + std::log(0.5)) / 2));  // -0.1438: too near
  CHECK(find(rows, "static").abs_rel == Approx(0.0));

  // The contributions of a partition add up to the pooled Abs Rel.
  double ranges = 0;
  for (size_t k = 1; k <= 5; ++k) ranges += rows[k].contribution;
  CHECK(ranges == Approx(all.abs_rel));
  CHECK(find(rows, "static").contribution + dyn.contribution == Approx(all.abs_rel));
}

TEST_CASE("breakdown: pixels are pooled over images, invalid GT and masks at another size",
          "[breakdown]") {
  ddd::ErrorBreakdown b(no_scaling());
  // Image 1: GT 0 (no depth) in the last pixel; the mask [1, 1, 2] is resized to 1x4 by nearest
  // (pixels 0-1 take its first value, 2-3 its second): dynamic = pixels 0 and 1.
  b.add(row_of({5, 10, 20, 1}), row_of({4, 8, 20, 0}), row_of({1, 0}));
  // Image 2, no mask: counts in "all" and the ranges, in neither static nor dynamic.
  b.add(row_of({8}), row_of({8}));
  const auto rows = b.rows();
  const auto& all = find(rows, "all");
  CHECK(all.pixels == 4);                             // 3 valid + 1
  CHECK(all.abs_rel == Approx((0.25 + 0.25) / 4.0));  // 5 vs 4 and 10 vs 8; the others exact
  CHECK(find(rows, "dynamic").pixels == 2);
  CHECK(find(rows, "dynamic").abs_rel == Approx(0.25));
  CHECK(find(rows, "static").pixels == 1);  // the 20 m pixel of image 1
  CHECK(find(rows, "5-10 m").pixels == 2);  // 8 m in both images
  CHECK(find(rows, "5-10 m").abs_rel == Approx(0.125));
}

TEST_CASE("breakdown: a moving mask splits the dynamic pixels into moving and still ones",
          "[breakdown]") {
  // The 1x4 image of the first case; S_t = pixels 1 and 2, and only pixel 2 moves (pixel 1 is a
  // parked car), so "dyn moving" is pixel 2 alone (Abs Rel 0.5, ln 0.5) and "dyn still" pixel 1
  // (0.5, ln 1.5). The moving mask of pixel 3 lies outside S_t and counts in neither.
  ddd::ErrorBreakdown b(no_scaling());
  b.add(row_of({4, 12, 15, 60}), row_of({4, 8, 30, 60}), row_of({0, 1, 1, 0}),
        row_of({0, 0, 1, 1}));
  const auto rows = b.rows();
  REQUIRE(rows.size() == 13);
  CHECK(rows[11].name == "dyn moving");
  CHECK(rows[12].name == "dyn still");
  CHECK(rows[11].pixels == 1);
  CHECK(rows[11].share == Approx(0.25));
  CHECK(rows[11].log_ratio == Approx(std::log(0.5)));
  CHECK(rows[12].pixels == 1);
  CHECK(rows[12].log_ratio == Approx(std::log(1.5)));
  // moving + still = dynamic.
  CHECK(rows[11].contribution + rows[12].contribution ==
        Approx(find(rows, "dynamic").contribution));
  // Without S_t the moving mask is ignored: no static / dynamic rows and no split.
  ddd::ErrorBreakdown c(no_scaling());
  c.add(row_of({4, 12}), row_of({4, 8}), Tensor(), row_of({1, 1}));
  CHECK(c.rows().size() == 9);
}

TEST_CASE("breakdown: a batch's target masks and moving masks, for both depths", "[breakdown]") {
  // One sample with frames {t-1, t}: the target's S and moving mask are the first case's; frame
  // t-1's are all ones and must not be read. D^pr is exact, D_t the first case's prediction.
  dd::data::Batch batch;
  batch.size = 1;
  batch.offsets = {-1, 0};
  batch.target = 1;
  batch.masks = Tensor::from_vector({1, 1, 1, 1, 0, 1, 1, 0}, {1, 2, 1, 1, 4});
  batch.moving = Tensor::from_vector({1, 1, 1, 1, 0, 0, 1, 1}, {1, 2, 1, 1, 4});
  batch.has_masks = Tensor::ones({1});
  batch.has_moving = Tensor::ones({1});
  batch.has_depth = Tensor::ones({1});
  batch.depth_gt = {row_of({4, 8, 30, 60})};
  ddd::ModelBreakdown b(no_scaling());
  b.add_batch(batch, Tensor::from_vector({4, 12, 15, 60}, {1, 1, 1, 4}),
              Tensor::from_vector({4, 8, 30, 60}, {1, 1, 1, 4}));
  const auto rows = b.final_depth.rows();
  CHECK(find(rows, "dynamic").pixels == 2);
  CHECK(find(rows, "dyn moving").pixels == 1);
  CHECK(find(rows, "dyn moving").log_ratio == Approx(std::log(0.5)));  // pixel 2
  CHECK(find(rows, "dyn still").log_ratio == Approx(std::log(1.5)));   // pixel 1
  CHECK(find(b.prior.rows(), "all").abs_rel == 0.0);
  const auto j = nlohmann::json::parse(b.json());
  CHECK(j["final"]["dyn still"]["abs_rel"].get<double>() == Approx(0.5));
  CHECK(j["prior"]["dyn moving"]["pixels"].get<int>() == 1);
  const std::string md = b.tables(ddd::TableFormat::Markdown);
  CHECK_THAT(md, Catch::Contains("D_t") && Catch::Contains("D^pr") &&
                     Catch::Contains("| dyn moving | 0.2500 | 0.5000 | 0.1250 | -0.6931 | 1 |"));
  // Without has_moving the split is left out.
  batch.has_moving = Tensor::zeros({1});
  ddd::ModelBreakdown c(no_scaling());
  c.add_batch(batch, Tensor::from_vector({4, 12, 15, 60}, {1, 1, 1, 4}),
              Tensor::from_vector({4, 8, 30, 60}, {1, 1, 1, 4}));
  CHECK(c.final_depth.rows().size() == 11);
}

TEST_CASE("breakdown: without any mask there are no static / dynamic rows", "[breakdown]") {
  ddd::ErrorBreakdown b(no_scaling(), {0, 10, 80});
  b.add(row_of({2, 30}), row_of({4, 20}));
  const auto rows = b.rows();
  REQUIRE(rows.size() == 6);  // all, two ranges, three column bands
  CHECK(rows[1].name == "0-10 m");
  CHECK(rows[1].abs_rel == Approx(0.5));
  CHECK(rows[1].log_ratio == Approx(std::log(0.5)));
  CHECK(rows[2].abs_rel == Approx(0.5));
}

TEST_CASE("breakdown: column bands split the image by the centre of each column", "[breakdown]") {
  // A 1x10 image, the default bands: column centres 0.05 .. 0.95 of the width put columns 0-2 on
  // the left (< 0.3), 3-6 in the middle, 7-9 on the right. GT 10 m everywhere; the prediction is
  // 15 m in columns 0 and 9 (Abs Rel 0.5) and exact elsewhere, so the left and right bands each
  // have Abs Rel 0.5 / 3 over 3 pixels and the middle 0; the bands' contributions add to "all".
  ddd::ErrorBreakdown b(no_scaling());
  b.add(row_of({15, 10, 10, 10, 10, 10, 10, 10, 10, 15}), row_of(std::vector<float>(10, 10.f)));
  const auto rows = b.rows();
  const auto& left = find(rows, "cols 0-30%");
  const auto& mid = find(rows, "cols 30-70%");
  const auto& right = find(rows, "cols 70-100%");
  CHECK(left.pixels == 3);
  CHECK(mid.pixels == 4);
  CHECK(right.pixels == 3);
  CHECK(left.abs_rel == Approx(0.5 / 3));
  CHECK(mid.abs_rel == 0.0);
  CHECK(right.log_ratio == Approx(std::log(1.5) / 3));
  CHECK(left.contribution + mid.contribution + right.contribution ==
        Approx(find(rows, "all").abs_rel));  // 0.1 = 2 x 0.5 / 10
  CHECK(find(rows, "all").abs_rel == Approx(0.1));
  // Two halves instead: columns 0-4 and 5-9.
  ddd::ErrorBreakdown h(no_scaling(), {0, 80}, {0, 0.5, 1});
  h.add(row_of({15, 10, 10, 10, 10, 10, 10, 10, 10, 10}), row_of(std::vector<float>(10, 10.f)));
  CHECK(find(h.rows(), "cols 0-50%").abs_rel == Approx(0.1));
  CHECK(find(h.rows(), "cols 50-100%").pixels == 5);
  CHECK(find(h.rows(), "cols 50-100%").abs_rel == 0.0);
}

TEST_CASE("breakdown: a column window keeps the whole image's median scaling", "[breakdown]") {
  // GT 10 m in all four pixels, prediction 5, 5, 5, 20: the image's median ratio is 10 / 5 = 2, so
  // the aligned prediction is 10, 10, 10, 40 and the last pixel's Abs Rel is 3. Restricted to the
  // last column (centre 0.875 in [0.75, 1)), the breakdown has that pixel alone with Abs Rel 3
  // (its own median would have scaled it to 10, error 0).
  ddd::ErrorBreakdown right;  // median scaling on
  right.restrict_to_columns(0.75, 1);
  right.add(row_of({5, 5, 5, 20}), row_of({10, 10, 10, 10}), row_of({0, 0, 0, 1}));
  const auto rows = right.rows();
  CHECK(find(rows, "all").pixels == 1);
  CHECK(find(rows, "all").abs_rel == Approx(3.0));
  CHECK(find(rows, "dynamic").pixels == 1);
  CHECK(find(rows, "static").pixels == 0);
  CHECK(rows.size() == 8);  // all, five depth ranges, static, dynamic: no column bands

  ddd::ErrorBreakdown left;
  left.restrict_to_columns(0, 0.75);
  left.add(row_of({5, 5, 5, 20}), row_of({10, 10, 10, 10}));
  CHECK(find(left.rows(), "all").pixels == 3);
  CHECK(find(left.rows(), "all").abs_rel == Approx(0.0));

  CHECK_THROWS_WITH(left.restrict_to_columns(0, 0.5), Catch::Contains("before add"));
  ddd::ErrorBreakdown bad;
  CHECK_THROWS_WITH(bad.restrict_to_columns(0.5, 0.5), Catch::Contains("0 <= lo < hi <= 1"));

  // The bands of column_band_breakdowns: three, named, their JSON keys scoped.
  auto bands = ddd::column_band_breakdowns(no_scaling());
  REQUIRE(bands.size() == 3);
  CHECK(bands[2].scope == "cols 70-100%");
  for (auto& b : bands)
    b.final_depth.add(row_of({15, 10, 10, 10, 10, 10, 10, 10, 10, 15}),
                      row_of(std::vector<float>(10, 10.f)));
  CHECK(find(bands[0].final_depth.rows(), "all").pixels == 3);
  CHECK(find(bands[1].final_depth.rows(), "all").pixels == 4);
  CHECK(find(bands[2].final_depth.rows(), "all").abs_rel == Approx(0.5 / 3));
  const auto j = nlohmann::json::parse(bands[2].json());
  CHECK(j.contains("final cols 70-100%"));
  CHECK(j.contains("prior cols 70-100%"));
  CHECK_THAT(bands[2].tables(ddd::TableFormat::Text), Catch::Contains("cols 70-100% only"));
}

TEST_CASE("breakdown: depth edges must increase", "[breakdown]") {
  CHECK_THROWS_WITH(ddd::ErrorBreakdown(ddd::EvalOptions{}, {0, 10, 10}),
                    Catch::Contains("must increase"));
  CHECK_THROWS_WITH(ddd::ErrorBreakdown(ddd::EvalOptions{}, {5}), Catch::Contains("two"));
  CHECK_THROWS_WITH(ddd::ErrorBreakdown(ddd::EvalOptions{}, {0, 80}, {0, 0.5}),
                    Catch::Contains("from 0 to 1"));
  CHECK_THROWS_WITH(ddd::ErrorBreakdown(ddd::EvalOptions{}, {0, 80}, {0, 0.6, 0.4, 1}),
                    Catch::Contains("column edges must increase"));
}

TEST_CASE("breakdown: JSON and tables carry every row", "[breakdown]") {
  ddd::ErrorBreakdown b(no_scaling());
  b.add(row_of({4, 12, 15, 60}), row_of({4, 8, 30, 60}), row_of({0, 1, 1, 0}));
  const auto rows = b.rows();
  const auto j = nlohmann::json::parse(ddd::breakdown_json({{"final", rows}, {"prior", rows}}));
  CHECK(j["final"]["all"]["abs_rel"].get<double>() == Approx(0.25));
  CHECK(j["prior"]["dynamic"]["pixels"].get<int>() == 2);
  CHECK(j["final"]["20-40 m"]["contribution"].get<double>() == Approx(0.125));
  CHECK_THROWS(ddd::breakdown_json({{"final", rows}, {"final", rows}}));
  const std::string text = ddd::format_breakdown("t", rows, ddd::TableFormat::Text);
  const std::string md = ddd::format_breakdown("t", rows, ddd::TableFormat::Markdown);
  CHECK_THAT(text, Catch::Contains("20-40 m") && Catch::Contains("0.1250"));
  CHECK_THAT(md, Catch::Contains("| dynamic | 0.5000 | 0.5000 | 0.2500 | -0.1438 | 2 |"));
}
