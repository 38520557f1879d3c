// The main job's targets (issue 5), judged on the job's own results: `ddepth demo` prints them,
// writes them to tables.md and to metrics.json ("targets"), so that a run says by itself whether
// it met them instead of leaving the comparison to the reader.
//
// The targets, after the demo's training, on the synthetic test split:
//   1. Abs Rel of the final depth D_t over all pixels at most kMaxAbsRel (0.15);
//   2. D_t better than the depth prior D^pr on dynamic objects: a lower Abs Rel (Table 2);
//   3. all of it far better than the median-scaled constant-depth baseline, read here as at most
//      kMaxShareOfBaseline (half) of the baseline's Abs Rel, for D_t and D^pr, on all pixels and
//      on dynamic objects;
//   4. the whole job within kMaxSeconds (30 minutes), counted from before the packages were
//      installed and the program was built (tools/run.sh demo passes that moment as
//      --started-at). A run that reused earlier work, or that does not know when the job began,
//      cannot judge it and says why.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "dynamicdepth/metrics.h"
#include "dynamicdepth/report.h"

namespace dd::dynamicdepth {

constexpr double kMaxAbsRel = 0.15;
constexpr double kMaxShareOfBaseline = 0.5;
constexpr double kMaxSeconds = 30 * 60;

// How long the job took, and whether that figure covers all of it.
struct DemoTiming {
  double seconds = 0;           // from the job's start (or this program's, without --started-at)
  bool from_job_start = false;  // --started-at given: install and build are included
  std::vector<std::string> reused;  // earlier work this run kept (then the time is not the job's)
  int threads = 0;                  // the threads it ran on, quoted with the time (0: unknown)
};

struct DemoTarget {
  std::string target;       // what is wanted, e.g. "synthetic Abs Rel of D_t at most 0.150"
  std::string measured;     // what this run measured, with the numbers it compared
  std::optional<bool> met;  // empty: not judged (the reason is in `measured`)
};

// The four targets above, in that order.
std::vector<DemoTarget> demo_targets(const EvalResult& final_depth, const EvalResult& prior,
                                     const EvalResult& baseline, const DemoTiming& timing);

// A table | target | measured | met | (met: "yes", "no" or "not judged").
std::string format_targets(const std::vector<DemoTarget>& targets, TableFormat format);

// JSON text: an array of {"target": .., "measured": .., "met": true / false / null}.
std::string targets_json(const std::vector<DemoTarget>& targets);

}  // namespace dd::dynamicdepth
