// Evaluation results as the paper's Tables 1 (all pixels) and 2 (dynamic objects): plain text,
// markdown, and JSON for the tools that compare runs.
//
// Table layout (one row per method, three decimals as in the paper):
//   Method | Abs Rel | Sq Rel | RMSE | RMSE log | d<1.25 | d<1.25^2 | d<1.25^3
// The first four are errors (lower is better), the last three accuracies (higher is better).
//
// JSON: one object per row under the row's key, every metric under its DepthMetrics::keys() name
// and again with "_dynamic" for Table 2, plus the scale ratios and image counts:
//   {"final": {"abs_rel": .., "abs_rel_dynamic": .., "sq_rel": .., ..., "a3_dynamic": ..,
//              "ratio_mean": .., "ratio_std": .., "ratio_median": .., "ratio_std_rel": ..,
//              "images": .., "images_dynamic": .., "images_without_gt": .., "name": ".."},
//    "prior": {...}, "baseline": {...}}
#pragma once

#include <string>
#include <vector>

#include "dynamicdepth/metrics.h"

namespace dd::dynamicdepth {

struct ReportRow {
  std::string key;   // JSON key: "final", "prior", "baseline"
  std::string name;  // table label: "DynamicDepth (ours, D_t)", "depth prior D^pr", ...
  EvalResult result;
};

// The rows the evaluator reports: D_t, D^pr and the median-scaled constant-depth baseline.
std::vector<ReportRow> standard_rows(const EvalResult& final_depth, const EvalResult& prior,
                                     const EvalResult& baseline);

enum class TableFormat { Text, Markdown };

// One table: all pixels (dynamic = false, Table 1) or dynamic-object pixels (Table 2), with a
// heading line that gives the image counts and the scale ratios of the first row.
std::string format_table(const std::vector<ReportRow>& rows, bool dynamic, TableFormat format);
// Both tables, all pixels first.
std::string format_report(const std::vector<ReportRow>& rows, TableFormat format);

// The JSON text (indented by 2); keys must be unique and non-empty. `ddepth eval` and `ddepth
// demo` write it with what produced the rows beside them (the config; eval also the checkpoint,
// the split and the masks of the dynamic-object rows).
std::string report_json(const std::vector<ReportRow>& rows);

}  // namespace dd::dynamicdepth
