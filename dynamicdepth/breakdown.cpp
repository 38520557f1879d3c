#include "dynamicdepth/breakdown.h"

#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>

#include "core/error.h"
#include "core/format.h"

namespace dd::dynamicdepth {

namespace {

std::string range_name(double lo, double hi) {
  char buf[48];
  std::snprintf(buf, sizeof buf, "%g-%g m", lo, hi);
  return buf;
}

std::string band_name(double lo, double hi) {
  char buf[48];
  std::snprintf(buf, sizeof buf, "cols %g-%g%%", 100 * lo, 100 * hi);
  return buf;
}

}  // namespace

ErrorBreakdown::ErrorBreakdown(EvalOptions options, std::vector<double> depth_edges,
                               std::vector<double> column_edges)
    : options_(options), edges_(std::move(depth_edges)), column_edges_(std::move(column_edges)) {
  DD_CHECK(edges_.size() >= 2, "ErrorBreakdown: need at least two depth edges, got ",
           edges_.size());
  for (size_t k = 1; k < edges_.size(); ++k)
    DD_CHECK(edges_[k] > edges_[k - 1], "ErrorBreakdown: depth edges must increase, got ",
             edges_[k - 1], " then ", edges_[k]);
  ranges_.resize(edges_.size() - 1);
  DD_CHECK(column_edges_.size() >= 2 && column_edges_.front() == 0 && column_edges_.back() == 1,
           "ErrorBreakdown: column edges must run from 0 to 1 (fractions of the width)");
  for (size_t k = 1; k < column_edges_.size(); ++k)
    DD_CHECK(column_edges_[k] > column_edges_[k - 1],
             "ErrorBreakdown: column edges must increase, got ", column_edges_[k - 1], " then ",
             column_edges_[k]);
  columns_.resize(column_edges_.size() - 1);
}

void ErrorBreakdown::restrict_to_columns(double lo, double hi) {
  DD_CHECK(lo >= 0 && hi <= 1 && lo < hi,
           "ErrorBreakdown: a column window needs 0 <= lo < hi <= 1, got ", lo, " and ", hi);
  DD_CHECK(all_.n == 0, "ErrorBreakdown: restrict_to_columns must come before add()");
  window_lo_ = lo;
  window_hi_ = hi;
}

void ErrorBreakdown::add(const Tensor& pred_depth, const Tensor& gt_depth,
                         const Tensor& dynamic_mask, const Tensor& moving_mask) {
  const AlignedPrediction a = align_prediction(pred_depth, gt_depth, options_);
  const Tensor gt = gt_depth.contiguous();
  const int64_t H = a.depth.size(1), W = a.depth.size(2);
  const Tensor mask = dynamic_mask.defined() ? mask_at_size(dynamic_mask, H, W) : Tensor();
  any_mask_ = any_mask_ || mask.defined();
  const Tensor moving =
      mask.defined() && moving_mask.defined() ? mask_at_size(moving_mask, H, W) : Tensor();
  any_moving_ = any_moving_ || moving.defined();
  const float* pred = a.depth.data();
  const float* valid = a.valid.data();
  const float* g = gt.data();
  // The band of each column, from its centre's fraction of the width; whether it is in the window.
  std::vector<size_t> band(size_t(W), 0);
  std::vector<char> in_window(size_t(W), 0);
  for (int64_t c = 0; c < W; ++c) {
    const double f = (double(c) + 0.5) / double(W);
    while (band[c] + 2 < column_edges_.size() && f >= column_edges_[band[c] + 1]) ++band[c];
    in_window[c] = f >= window_lo_ && f < window_hi_;
  }
  for (int64_t i = 0; i < H * W; ++i) {
    if (valid[i] == 0.f || !in_window[size_t(i % W)]) continue;
    const double e = std::abs(double(pred[i]) - g[i]) / g[i];
    const double l = std::log(double(pred[i]) / g[i]);
    auto add_to = [&](Sum& s) {
      ++s.n;
      s.abs_rel += e;
      s.log_ratio += l;
    };
    add_to(all_);
    // Ranges are (lo, hi]; GT beyond the last edge (possible with a larger max_depth) is counted
    // in "all" only.
    for (size_t k = 0; k < ranges_.size(); ++k) {
      if (g[i] > edges_[k] && g[i] <= edges_[k + 1]) {
        add_to(ranges_[k]);
        break;
      }
    }
    add_to(columns_[band[size_t(i % W)]]);
    if (!mask.defined()) continue;
    const bool dynamic = mask.data()[i] > 0.5f;
    add_to(dynamic ? dynamic_ : static_);
    if (dynamic && moving.defined()) add_to(moving.data()[i] > 0.5f ? moving_ : still_);
  }
}

void ErrorBreakdown::add_batch(const data::Batch& batch, const Tensor& pred_depth) {
  for_each_sample_with_depth(
      batch, pred_depth, "ErrorBreakdown",
      [this, &batch](int64_t b, const Tensor& pred, const Tensor& gt, const Tensor& mask) {
        Tensor moving;
        if (batch.moving.defined() && batch.has_moving.defined() && batch.has_moving.at({b}) > 0.5f)
          moving = batch.moving.select(0, b).select(0, batch.target);  // [1, H, W]
        add(pred, gt, mask, moving);
      });
}

std::vector<BreakdownRow> ErrorBreakdown::rows() const {
  std::vector<BreakdownRow> out;
  auto row = [&](const std::string& name, const Sum& s) {
    BreakdownRow r;
    r.name = name;
    r.pixels = s.n;
    if (s.n > 0) {
      r.share = double(s.n) / double(all_.n);
      r.abs_rel = s.abs_rel / double(s.n);
      r.log_ratio = s.log_ratio / double(s.n);
      r.contribution = r.share * r.abs_rel;
    }
    out.push_back(r);
  };
  row("all", all_);
  for (size_t k = 0; k < ranges_.size(); ++k) row(range_name(edges_[k], edges_[k + 1]), ranges_[k]);
  // Within a column window the bands would only repeat "all" (and show empty ones): left out.
  const bool whole_width = window_lo_ == 0 && window_hi_ == 1;
  for (size_t k = 0; whole_width && k < columns_.size(); ++k)
    row(band_name(column_edges_[k], column_edges_[k + 1]), columns_[k]);
  if (any_mask_) {
    row("static", static_);
    row("dynamic", dynamic_);
  }
  if (any_moving_) {
    row("dyn moving", moving_);
    row("dyn still", still_);
  }
  return out;
}

void ModelBreakdown::restrict_to_columns(double lo, double hi) {
  final_depth.restrict_to_columns(lo, hi);
  prior.restrict_to_columns(lo, hi);
  scope = band_name(lo, hi);
}

void ModelBreakdown::add_batch(const data::Batch& batch, const Tensor& depth,
                               const Tensor& depth_prior) {
  final_depth.add_batch(batch, depth);
  prior.add_batch(batch, depth_prior);
}

std::string ModelBreakdown::tables(TableFormat format) const {
  const std::string where = scope.empty() ? "" : ", " + scope + " only";
  return format_breakdown("Where the error is, D_t" + where + " (pixels pooled over images):",
                          final_depth.rows(), format) +
         "\n" +
         format_breakdown("Where the error is, D^pr" + where + " (pixels pooled over images):",
                          prior.rows(), format);
}

std::vector<NamedBreakdown> ModelBreakdown::sets() const {
  const std::string suffix = scope.empty() ? "" : " " + scope;
  return {{"final" + suffix, final_depth.rows()}, {"prior" + suffix, prior.rows()}};
}

std::string ModelBreakdown::json() const {
  return breakdown_json(sets());
}

std::vector<ModelBreakdown> column_band_breakdowns(const EvalOptions& options) {
  const std::vector<double>& edges = kDefaultColumnEdges;
  std::vector<ModelBreakdown> out;
  for (size_t k = 0; k + 1 < edges.size(); ++k) {
    out.emplace_back(options);
    out.back().restrict_to_columns(edges[k], edges[k + 1]);
  }
  return out;
}

std::string format_breakdown(const std::string& title, const std::vector<BreakdownRow>& rows,
                             TableFormat format) {
  std::string out = title + "\n";
  const bool md = format == TableFormat::Markdown;
  out += md ? "\n| pixels | share | Abs Rel | contribution | mean ln(pred/gt) | count |\n"
              "|---|---:|---:|---:|---:|---:|\n"
            : "pixels       |  share | Abs Rel | contrib | ln(pred/gt) |    count\n"
              "---------------------------------------------------------------------\n";
  for (const BreakdownRow& r : rows) {
    char line[160];
    if (md) {
      std::snprintf(line, sizeof line, "| %s | %s | %s | %s | %+.4f | %lld |\n", r.name.c_str(),
                    format_fixed(r.share, 4).c_str(), format_fixed(r.abs_rel, 4).c_str(),
                    format_fixed(r.contribution, 4).c_str(), r.log_ratio,
                    static_cast<long long>(r.pixels));
    } else {
      std::snprintf(line, sizeof line, "%-12s | %6.4f | %7.4f | %7.4f | %+11.4f | %8lld\n",
                    r.name.c_str(), r.share, r.abs_rel, r.contribution, r.log_ratio,
                    static_cast<long long>(r.pixels));
    }
    out += line;
  }
  return out;
}

std::string breakdown_json(const std::vector<NamedBreakdown>& sets) {
  nlohmann::json j = nlohmann::json::object();
  for (const auto& [key, rows] : sets) {
    DD_CHECK(!key.empty() && !j.contains(key), "breakdown_json: keys must be unique and non-empty");
    nlohmann::json& set = j[key] = nlohmann::json::object();
    for (const BreakdownRow& r : rows) {
      set[r.name] = {{"pixels", r.pixels},
                     {"share", r.share},
                     {"abs_rel", r.abs_rel},
                     {"log_ratio", r.log_ratio},
                     {"contribution", r.contribution}};
    }
  }
  return j.dump(2) + "\n";
}

}  // namespace dd::dynamicdepth
