// Where a model's depth error is: Abs Rel by true-depth range, by band of image columns, and by
// static / dynamic pixels.
//
// The paper's tables average each metric per image; that says how good a model is but not which
// pixels make it so. Here every valid pixel of every image is pooled after the same alignment as
// the tables (align_prediction: disparity resize, median scaling per image, clamp). Each row gives
//   share      = its pixels / all valid pixels
//   abs_rel    = mean over its pixels of |pred - gt| / gt
//   log_ratio  = mean over its pixels of ln(pred / gt): < 0 too near, > 0 too far
//   contribution = share * abs_rel
// so that the contributions of a partition (the depth ranges; the column bands; static + dynamic)
// add up to the pooled Abs Rel of all pixels (the "all" row), and those of "dyn moving" +
// "dyn still" add up to the "dynamic" row's. The column bands say whether the error sits at the
// image's sides, where forward motion carries near scenery out of view (and where the street's
// parked cars are). The pooled Abs Rel differs from the tables' per-image mean.
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "dynamicdepth/metrics.h"
#include "dynamicdepth/report.h"

namespace dd::dynamicdepth {

// The default bands of image columns, as fractions of the width: left 30 %, middle 40 %, and
// right 30 %.
inline const std::vector<double> kDefaultColumnEdges = {0, 0.3, 0.7, 1};

struct BreakdownRow {
  // "all", "0-5 m", ..., "cols 0-30%", ..., "static", "dynamic", "dyn moving", "dyn still"
  std::string name;
  int64_t pixels = 0;
  double share = 0, abs_rel = 0, log_ratio = 0, contribution = 0;
};

// A named set of rows, e.g. {"final", D_t's rows}.
using NamedBreakdown = std::pair<std::string, std::vector<BreakdownRow>>;

class ErrorBreakdown {
 public:
  // depth_edges: increasing range bounds in metres; a pixel with edges[k] < gt <= edges[k+1] is in
  // range k. The defaults cover the evaluation's (1e-3, 80] m. column_edges: increasing fractions
  // of the width from 0 to 1; the pixel of column c (of W) is in band k when
  // edges[k] <= (c + 0.5) / W < edges[k+1]. The defaults: left 30 %, middle 40 %, right 30 %.
  explicit ErrorBreakdown(EvalOptions options = {},
                          std::vector<double> depth_edges = {0, 5, 10, 20, 40, 80},
                          std::vector<double> column_edges = kDefaultColumnEdges);

  // One image: pred_depth [1, h, w] > 0, gt_depth [1, H, W] (0 = none), dynamic_mask S_t at any
  // size or undefined (then its pixels count as neither static nor dynamic). moving_mask (any
  // size, optional; with S_t only) splits the dynamic pixels into moving and still ones (parked
  // cars, standing people: in S by their class, static in fact).
  void add(const Tensor& pred_depth, const Tensor& gt_depth, const Tensor& dynamic_mask = {},
           const Tensor& moving_mask = {});
  // Count only the pixels of the columns whose centre lies in [lo, hi) of the width (a cross-
  // tabulation: the rows within one band of the image). Each image is still aligned (median-scaled)
  // over all its pixels, as in the tables, so the rows of adjacent windows pool to the whole
  // image's; "share" is then of the window's valid pixels, and rows() has no column-band rows.
  // Call before add().
  void restrict_to_columns(double lo, double hi);

  // Every sample of a batch with depth, as Evaluator::add_batch; Batch::moving (synthetic data)
  // gives the moving mask. pred_depth [B, 1, h, w].
  void add_batch(const data::Batch& batch, const Tensor& pred_depth);

  // "all", then one row per depth range, one per column band, then "static" and "dynamic" (when any
  // image had a mask), then "dyn moving" and "dyn still" (when any had a moving mask too).
  std::vector<BreakdownRow> rows() const;

 private:
  struct Sum {
    int64_t n = 0;
    double abs_rel = 0, log_ratio = 0;
  };
  EvalOptions options_;
  std::vector<double> edges_, column_edges_;
  double window_lo_ = 0, window_hi_ = 1;  // restrict_to_columns
  Sum all_, static_, dynamic_, moving_, still_;
  std::vector<Sum> ranges_, columns_;
  bool any_mask_ = false, any_moving_ = false;
};

// The breakdown of both depths of a model, D_t ("final") and D^pr ("prior"), from the same batches,
// over the whole image or (restrict_to_columns) within one band of columns.
struct ModelBreakdown {
  ErrorBreakdown final_depth, prior;
  std::string scope;  // "" (whole image) or the band's name, e.g. "cols 70-100%"
  explicit ModelBreakdown(const EvalOptions& options) : final_depth(options), prior(options) {}
  void restrict_to_columns(double lo, double hi);  // both depths; sets scope
  // depth, depth_prior [B, 1, h, w] (Prediction::depth, Prediction::depth_prior).
  void add_batch(const data::Batch& batch, const Tensor& depth, const Tensor& depth_prior);
  std::string tables(TableFormat format) const;  // D_t's table, then D^pr's
  // {"final", rows}, {"prior", rows}; with a scope the keys are "final cols 70-100%", ...
  std::vector<NamedBreakdown> sets() const;
  std::string json() const;  // breakdown_json(sets())
};

// One ModelBreakdown per band of kDefaultColumnEdges, for `ddepth eval --by-column`.
std::vector<ModelBreakdown> column_band_breakdowns(const EvalOptions& options);

// A table with one row per BreakdownRow (four decimals), headed by `title`.
std::string format_breakdown(const std::string& title, const std::vector<BreakdownRow>& rows,
                             TableFormat format);
// Named sets of rows (e.g. "final" and "prior") as JSON text (indented by 2), one object per row:
//   {"final": {"all": {"pixels", "share", "abs_rel", "log_ratio", "contribution"},
//              "0-5 m": {...}, ...},
//    "prior": {...}}
std::string breakdown_json(const std::vector<NamedBreakdown>& sets);

}  // namespace dd::dynamicdepth
