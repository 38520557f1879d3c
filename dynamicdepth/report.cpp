#include "dynamicdepth/report.h"

#include <algorithm>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <set>

#include "core/error.h"
#include "core/format.h"

namespace dd::dynamicdepth {

namespace {

const std::array<const char*, DepthMetrics::kCount> kTextColumns = {
    "Abs Rel", "Sq Rel", "RMSE", "RMSE log", "d<1.25", "d<1.25^2", "d<1.25^3"};
const std::array<const char*, DepthMetrics::kCount> kMarkdownColumns = {
    "Abs Rel", "Sq Rel", "RMSE", "RMSE log", "δ<1.25", "δ<1.25²", "δ<1.25³"};

std::string pad(const std::string& s, size_t width, bool right) {
  if (s.size() >= width) return s;
  const std::string fill(width - s.size(), ' ');
  return right ? fill + s : s + fill;
}

std::string heading(const ReportRow& first, bool dynamic) {
  const EvalResult& r = first.result;
  std::string h = dynamic ? "Dynamic objects (Table 2): " + std::to_string(r.images_dynamic) +
                                " images with dynamic ground truth"
                          : "All pixels (Table 1): " + std::to_string(r.images) + " images";
  h += ", median scaling ratio " + format_fixed(r.ratio_mean, 3) + " +- " +
       format_fixed(r.ratio_std, 3) + " (" + first.name + ")";
  if (r.images_without_gt > 0)
    h += ", " + std::to_string(r.images_without_gt) + " without valid ground truth skipped";
  return h;
}

}  // namespace

std::vector<ReportRow> standard_rows(const EvalResult& final_depth, const EvalResult& prior,
                                     const EvalResult& baseline) {
  return {{"final", "DynamicDepth (ours, D_t)", final_depth},
          {"prior", "depth prior D^pr", prior},
          {"baseline", "constant baseline", baseline}};
}

std::string format_table(const std::vector<ReportRow>& rows, bool dynamic, TableFormat format) {
  DD_CHECK(!rows.empty(), "format_table: no rows");
  if (dynamic && rows.front().result.images_dynamic == 0)
    // A table of zeros would read as a perfect score.
    return "Dynamic objects (Table 2): no image has ground truth on a dynamic object\n";
  std::string out = heading(rows.front(), dynamic) + "\n";
  if (format == TableFormat::Markdown) {
    out += "\n| Method |";
    for (const char* c : kMarkdownColumns) out += std::string(" ") + c + " |";
    out += "\n|---|";
    for (int i = 0; i < DepthMetrics::kCount; ++i) out += "---:|";
    out += "\n";
    for (const ReportRow& row : rows) {
      const DepthMetrics& m = dynamic ? row.result.dynamic : row.result.all;
      out += "| " + row.name + " |";
      for (double v : m.values()) out += " " + format_fixed(v, 3) + " |";
      out += "\n";
    }
    return out;
  }
  size_t name_width = 6;  // "Method"
  for (const ReportRow& row : rows) name_width = std::max(name_width, row.name.size());
  std::string header = pad("Method", name_width, false);
  for (const char* c : kTextColumns) header += " | " + pad(c, 8, true);
  out += header + "\n" + std::string(header.size(), '-') + "\n";
  for (const ReportRow& row : rows) {
    const DepthMetrics& m = dynamic ? row.result.dynamic : row.result.all;
    std::string line = pad(row.name, name_width, false);
    for (double v : m.values()) line += " | " + pad(format_fixed(v, 3), 8, true);
    out += line + "\n";
  }
  return out;
}

std::string format_report(const std::vector<ReportRow>& rows, TableFormat format) {
  return format_table(rows, false, format) + "\n" + format_table(rows, true, format);
}

std::string report_json(const std::vector<ReportRow>& rows) {
  nlohmann::ordered_json j = nlohmann::ordered_json::object();
  std::set<std::string> seen;
  for (const ReportRow& row : rows) {
    DD_CHECK(!row.key.empty(), "report_json: row \"", row.name, "\" has an empty key");
    DD_CHECK(seen.insert(row.key).second, "report_json: duplicate key \"", row.key, "\"");
    nlohmann::ordered_json o;
    const auto& keys = DepthMetrics::keys();
    const auto all = row.result.all.values(), dyn = row.result.dynamic.values();
    for (int i = 0; i < DepthMetrics::kCount; ++i) {
      o[keys[size_t(i)]] = all[size_t(i)];
      o[std::string(keys[size_t(i)]) + "_dynamic"] = dyn[size_t(i)];
    }
    o["ratio_mean"] = row.result.ratio_mean;
    o["ratio_std"] = row.result.ratio_std;
    o["ratio_median"] = row.result.ratio_median;
    o["ratio_std_rel"] = row.result.ratio_std_rel;
    o["images"] = row.result.images;
    o["images_dynamic"] = row.result.images_dynamic;
    o["images_without_gt"] = row.result.images_without_gt;
    o["name"] = row.name;
    j[row.key] = o;
  }
  return j.dump(2) + "\n";
}

}  // namespace dd::dynamicdepth
