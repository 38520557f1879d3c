#include "dynamicdepth/demo_targets.h"

#include <cstdio>
#include <nlohmann/json.hpp>

#include "core/format.h"

namespace dd::dynamicdepth {

namespace {

std::string minutes(double seconds) {
  char buf[48];
  std::snprintf(buf, sizeof buf, "%.0f s (%.1f min)", seconds, seconds / 60);
  return buf;
}

// a and b with 3 decimals, or with as many more (up to 6) as it takes for them to read apart when
// they differ: a measured 0.1502 against the threshold 0.150 must not print as "0.150".
int digits_apart(double a, double b) {
  int digits = 3;
  while (digits < 6 && a != b && format_fixed(a, digits) == format_fixed(b, digits)) ++digits;
  return digits;
}

std::string joined(const std::vector<std::string>& items) {
  std::string s;
  for (size_t i = 0; i < items.size(); ++i) s += (i > 0 ? ", " : "") + items[i];
  return s;
}

DemoTarget accuracy_target(const EvalResult& final_depth) {
  DemoTarget t;
  t.target = "synthetic Abs Rel of D_t at most " + format_fixed(kMaxAbsRel, 3);
  const double abs_rel = final_depth.all.abs_rel;
  t.measured = format_fixed(abs_rel, digits_apart(abs_rel, kMaxAbsRel));
  t.met = abs_rel <= kMaxAbsRel;
  return t;
}

DemoTarget dynamic_target(const EvalResult& final_depth, const EvalResult& prior) {
  DemoTarget t;
  t.target = "D_t better than D^pr on dynamic objects (Abs Rel)";
  if (final_depth.images_dynamic == 0 || prior.images_dynamic == 0) {
    t.measured = "no test image has ground truth on a dynamic object";
    return t;
  }
  const double ours = final_depth.dynamic.abs_rel, theirs = prior.dynamic.abs_rel;
  const int digits = digits_apart(ours, theirs);
  t.measured = format_fixed(ours, digits) + " against " + format_fixed(theirs, digits);
  t.met = ours < theirs;
  return t;
}

// Each of D_t and D^pr, on all pixels and (where there are any) on dynamic objects, at most
// kMaxShareOfBaseline of the baseline's Abs Rel; `measured` quotes the largest share.
DemoTarget baseline_target(const EvalResult& final_depth, const EvalResult& prior,
                           const EvalResult& baseline) {
  DemoTarget t;
  t.target = "D_t and D^pr far better than the constant baseline (Abs Rel at most " +
             format_fixed(kMaxShareOfBaseline, 3) +
             " times the baseline's, on all pixels and on dynamic objects)";
  struct Pair {
    const char* what;
    double ours, base;
  };
  std::vector<Pair> pairs = {{"D_t, all pixels", final_depth.all.abs_rel, baseline.all.abs_rel},
                             {"D^pr, all pixels", prior.all.abs_rel, baseline.all.abs_rel}};
  if (baseline.images_dynamic > 0) {
    pairs.push_back({"D_t, dynamic", final_depth.dynamic.abs_rel, baseline.dynamic.abs_rel});
    pairs.push_back({"D^pr, dynamic", prior.dynamic.abs_rel, baseline.dynamic.abs_rel});
  }
  const Pair* worst = nullptr;
  double worst_share = 0;
  for (const Pair& p : pairs) {
    // A baseline with no error cannot be beaten by a share of it: count that as share 1.
    const double share = p.base > 0 ? p.ours / p.base : 1.0;
    if (worst == nullptr || share > worst_share) {
      worst = &p;
      worst_share = share;
    }
  }
  t.measured = format_fixed(final_depth.all.abs_rel, 3) + " against " +
               format_fixed(baseline.all.abs_rel, 3) + "; largest share " +
               format_fixed(worst_share, 3) + " (" + worst->what + ")";
  t.met = worst_share <= kMaxShareOfBaseline;
  return t;
}

DemoTarget time_target(const DemoTiming& timing) {
  DemoTarget t;
  t.target = "the whole job within " + minutes(kMaxSeconds) + ", install and build included";
  if (!timing.reused.empty()) {
    t.measured = minutes(timing.seconds) + ", but this run reused " + joined(timing.reused) +
                 ": not the time of the whole job";
  } else if (!timing.from_job_start) {
    t.measured = minutes(timing.seconds) +
                 " for this program alone: the install and build are not counted (tools/run.sh "
                 "demo passes --started-at)";
  } else {
    t.measured = minutes(timing.seconds);
    if (timing.threads > 0) t.measured += " on " + std::to_string(timing.threads) + " threads";
    t.met = timing.seconds <= kMaxSeconds;
  }
  return t;
}

std::string met_word(const std::optional<bool>& met) {
  return met.has_value() ? (*met ? "yes" : "no") : "not judged";
}

}  // namespace

std::vector<DemoTarget> demo_targets(const EvalResult& final_depth, const EvalResult& prior,
                                     const EvalResult& baseline, const DemoTiming& timing) {
  return {accuracy_target(final_depth), dynamic_target(final_depth, prior),
          baseline_target(final_depth, prior, baseline), time_target(timing)};
}

std::string format_targets(const std::vector<DemoTarget>& targets, TableFormat format) {
  std::string s;
  if (format == TableFormat::Markdown) {
    s = "| target | measured | met |\n|---|---|---|\n";
    for (const DemoTarget& t : targets)
      s += "| " + t.target + " | " + t.measured + " | " + met_word(t.met) + " |\n";
    return s;
  }
  for (const DemoTarget& t : targets)
    s += "[" + met_word(t.met) + "] " + t.target + ": " + t.measured + "\n";
  return s;
}

std::string targets_json(const std::vector<DemoTarget>& targets) {
  nlohmann::ordered_json j = nlohmann::ordered_json::array();
  for (const DemoTarget& t : targets) {
    nlohmann::ordered_json o;
    o["target"] = t.target;
    o["measured"] = t.measured;
    o["met"] = t.met.has_value() ? nlohmann::ordered_json(*t.met) : nlohmann::ordered_json();
    j.push_back(o);
  }
  return j.dump(2);
}

}  // namespace dd::dynamicdepth
