// The demo's judgement of its own results against the four targets
// (dynamicdepth/demo_targets.h).
#include "dynamicdepth/demo_targets.h"

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

namespace {

using namespace dd::dynamicdepth;

// A result with the given Abs Rel on all pixels and on dynamic objects (dynamic < 0: no image
// has dynamic ground truth).
EvalResult result(double all, double dynamic) {
  EvalResult r;
  r.images = 10;
  r.all.abs_rel = all;
  if (dynamic >= 0) {
    r.images_dynamic = 10;
    r.dynamic.abs_rel = dynamic;
  }
  return r;
}

DemoTiming whole_job(double seconds) {
  DemoTiming t;
  t.seconds = seconds;
  t.from_job_start = true;
  return t;
}

}  // namespace

TEST_CASE("demo targets: the README's demo run meets two of the four", "[demo_targets]") {
  // The numbers of the README's demo (session 13's build): D_t / D^pr / baseline 0.207 / 0.208 /
  // 0.614 on all pixels and 0.422 / 0.403 / 0.988 on dynamic objects, 1337 s from a clean clone.
  const auto t = demo_targets(result(0.207, 0.422), result(0.208, 0.403), result(0.614, 0.988),
                              whole_job(1337));
  REQUIRE(t.size() == 4);
  CHECK(t[0].met == false);  // 0.207 > 0.15
  CHECK(t[0].measured == "0.207");
  CHECK(t[1].met == false);  // 0.422 is not below 0.403
  CHECK(t[1].measured == "0.422 against 0.403");
  // Shares of the baseline: 0.337, 0.339, 0.427 (D_t dynamic), 0.408: the largest is <= 0.5.
  CHECK(t[2].met == true);
  CHECK(t[2].measured == "0.207 against 0.614; largest share 0.427 (D_t, dynamic)");
  CHECK(t[3].met == true);  // 1337 s <= 1800 s
  CHECK(t[3].measured == "1337 s (22.3 min)");
  DemoTiming two = whole_job(1337);
  two.threads = 2;
  CHECK(demo_targets(result(0.2, 0.4), result(0.2, 0.4), result(1, 1), two)[3].measured ==
        "1337 s (22.3 min) on 2 threads");
}

TEST_CASE("demo targets: where each threshold lies", "[demo_targets]") {
  const DemoTiming fast = whole_job(100);
  // Abs Rel exactly 0.15 meets the first target ("at most"), one thousandth more does not.
  CHECK(demo_targets(result(0.15, 0.2), result(0.2, 0.3), result(1, 1), fast)[0].met == true);
  CHECK(demo_targets(result(0.151, 0.2), result(0.2, 0.3), result(1, 1), fast)[0].met == false);
  // "Better" on dynamic objects is strict: level with the prior is not better.
  CHECK(demo_targets(result(0.1, 0.3), result(0.1, 0.3), result(1, 1), fast)[1].met == false);
  CHECK(demo_targets(result(0.1, 0.299), result(0.1, 0.3), result(1, 1), fast)[1].met == true);
  // Half the baseline's Abs Rel is still "far better"; the worst of the four pairs decides: here
  // D^pr on dynamic objects, 0.25 of 0.5 (exactly half), then 0.26 of 0.5.
  CHECK(demo_targets(result(0.1, 0.1), result(0.1, 0.25), result(1, 0.5), fast)[2].met == true);
  const auto over = demo_targets(result(0.1, 0.1), result(0.1, 0.26), result(1, 0.5), fast);
  CHECK(over[2].met == false);
  CHECK(over[2].measured == "0.100 against 1.000; largest share 0.520 (D^pr, dynamic)");
  // 30 minutes exactly is within the budget; a second more is not.
  CHECK(demo_targets(result(0.1, 0.1), result(0.1, 0.1), result(1, 1), whole_job(1800))[3].met ==
        true);
  CHECK(demo_targets(result(0.1, 0.1), result(0.1, 0.1), result(1, 1), whole_job(1801))[3].met ==
        false);
}

TEST_CASE("demo targets: a value that rounds to its threshold prints the digits that decide",
          "[demo_targets]") {
  const DemoTiming fast = whole_job(100);
  // The 9000-step run of session 23 scored 0.1502: "0.150" beside "[no] at most 0.150" would
  // contradict itself, so the fourth decimal is printed; 0.1500 itself stays "0.150".
  const auto near =
      demo_targets(result(0.1502, 0.2594), result(0.1572, 0.2574), result(1, 1), fast);
  CHECK(near[0].met == false);
  CHECK(near[0].measured == "0.1502");
  CHECK(demo_targets(result(0.15, 0.2), result(0.2, 0.3), result(1, 1), fast)[0].measured ==
        "0.150");
  // 0.2594 against 0.2574 reads apart at 3 decimals; 0.25941 against 0.25938 needs 5.
  CHECK(near[1].measured == "0.259 against 0.257");
  const auto level = demo_targets(result(0.1, 0.25941), result(0.1, 0.25938), result(1, 1), fast);
  CHECK(level[1].met == false);
  CHECK(level[1].measured == "0.25941 against 0.25938");
}

TEST_CASE("demo targets: what cannot be judged says why", "[demo_targets]") {
  // No dynamic ground truth: target 2 is not judged, target 3 compares the all-pixel rows only.
  const auto no_dynamic =
      demo_targets(result(0.1, -1), result(0.2, -1), result(0.5, -1), whole_job(60));
  CHECK_FALSE(no_dynamic[1].met.has_value());
  CHECK(no_dynamic[1].measured == "no test image has ground truth on a dynamic object");
  CHECK(no_dynamic[2].met == true);  // shares 0.2 and 0.4
  CHECK(no_dynamic[2].measured == "0.100 against 0.500; largest share 0.400 (D^pr, all pixels)");

  // Without the job's start the install and build are unknown; with reused work the time is not
  // the job's: neither is judged, however short.
  DemoTiming alone;
  alone.seconds = 900;
  const auto t1 = demo_targets(result(0.1, 0.1), result(0.2, 0.2), result(1, 1), alone);
  CHECK_FALSE(t1[3].met.has_value());
  CHECK(t1[3].measured.find("not counted") != std::string::npos);
  DemoTiming rerun = whole_job(30);
  rerun.reused = {"synthetic data data/synth", "the finished training in outputs/demo/train"};
  const auto t2 = demo_targets(result(0.1, 0.1), result(0.2, 0.2), result(1, 1), rerun);
  CHECK_FALSE(t2[3].met.has_value());
  CHECK(t2[3].measured ==
        "30 s (0.5 min), but this run reused synthetic data data/synth, the finished training in "
        "outputs/demo/train: not the time of the whole job");
}

TEST_CASE("demo targets: markdown, text and JSON", "[demo_targets]") {
  DemoTiming alone;
  alone.seconds = 60;
  const auto t = demo_targets(result(0.2, 0.4), result(0.21, 0.39), result(0.6, 1.0), alone);
  const std::string md = format_targets(t, TableFormat::Markdown);
  CHECK(md.rfind("| target | measured | met |\n|---|---|---|\n", 0) == 0);
  CHECK(md.find("| synthetic Abs Rel of D_t at most 0.150 | 0.200 | no |\n") != std::string::npos);
  CHECK(md.find("| not judged |\n") != std::string::npos);
  const std::string text = format_targets(t, TableFormat::Text);
  CHECK(text.rfind("[no] synthetic Abs Rel of D_t at most 0.150: 0.200\n", 0) == 0);
  const auto j = nlohmann::json::parse(targets_json(t));
  REQUIRE(j.size() == 4);
  CHECK(j[0]["met"] == false);
  CHECK(j[2]["met"] == true);  // shares 0.333, 0.350, 0.400, 0.390
  CHECK(j[3]["met"].is_null());
  CHECK(j[1]["measured"] == "0.400 against 0.390");
}
