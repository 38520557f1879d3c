// The per-thread tables behind profile.h: a stack of open scopes and the accumulated rows.
#include "core/profile.h"

#include <algorithm>
#include <cstdio>
#include <map>
#include <unordered_map>
#include <utility>

namespace dd::profile {
namespace {

using Clock = std::chrono::steady_clock;

struct Open {
  const char* name;
  bool backward;
  Clock::time_point start;
  double child_seconds = 0;  // time of the scopes nested in this one
  double flops = 0;
};

struct Key {
  const char* name;
  bool backward;
  bool operator==(const Key& o) const { return name == o.name && backward == o.backward; }
};
struct KeyHash {
  size_t operator()(const Key& k) const {
    return std::hash<const void*>()(k.name) ^ static_cast<size_t>(k.backward);
  }
};

thread_local bool t_enabled = false;
thread_local bool t_backward = false;
thread_local std::vector<Open> t_open;
// Keyed by the literal's address: the same name spelled in two files may have two addresses;
// rows() merges them by text.
thread_local std::unordered_map<Key, Row, KeyHash> t_rows;
thread_local std::map<std::pair<std::string, std::string>, DetailRow> t_details;

std::string format(const char* f, double v) {
  char b[64];
  std::snprintf(b, sizeof b, f, v);
  return std::string(b);
}

}  // namespace

void set_enabled(bool on) {
  t_enabled = on;
}
bool enabled() {
  return t_enabled;
}
void reset() {
  t_rows.clear();
  t_details.clear();
}

void Scope::open(const char* name) {
  t_open.push_back({name, t_backward, Clock::now()});
  open_ = true;
}

void Scope::close() {
  const Open o = t_open.back();
  t_open.pop_back();
  const double total = std::chrono::duration<double>(Clock::now() - o.start).count();
  Row& r = t_rows[{o.name, o.backward}];
  r.calls++;
  r.seconds += total - o.child_seconds;
  r.flops += o.flops;
  if (!t_open.empty()) t_open.back().child_seconds += total;
}

void add_flops(double flops) {
  if (!t_open.empty()) t_open.back().flops += flops;
}

void add_detail(const char* kind, const std::string& detail, double seconds, double flops) {
  if (!t_enabled) return;
  DetailRow& r = t_details[{kind, detail}];
  if (r.calls == 0) r.kind = kind, r.detail = detail;
  r.calls++;
  r.seconds += seconds;
  r.flops += flops;
}

std::vector<DetailRow> detail_rows() {
  std::vector<DetailRow> out;
  for (const auto& [key, row] : t_details) out.push_back(row);
  std::stable_sort(out.begin(), out.end(),
                   [](const DetailRow& a, const DetailRow& b) { return a.seconds > b.seconds; });
  return out;
}

BackwardPass::BackwardPass() : previous_(t_backward) {
  t_backward = true;
}
BackwardPass::~BackwardPass() {
  t_backward = previous_;
}

std::vector<Row> rows() {
  std::map<std::pair<std::string, bool>, Row> merged;
  for (const auto& [key, row] : t_rows) {
    Row& m = merged[{key.name, key.backward}];
    m.name = key.name;
    m.backward = key.backward;
    m.calls += row.calls;
    m.seconds += row.seconds;
    m.flops += row.flops;
  }
  std::vector<Row> out;
  for (auto& [key, row] : merged) out.push_back(std::move(row));
  std::stable_sort(out.begin(), out.end(),
                   [](const Row& a, const Row& b) { return a.seconds > b.seconds; });
  return out;
}

std::string markdown_table(const std::vector<Row>& rows, double wall_seconds, int64_t steps) {
  const double per = steps > 0 ? 1.0 / double(steps) : 0.0;
  const auto& fmt = format;
  std::string s = "| op | calls a step | ms a step | share | GFLOP/s |\n";
  s += "|---|---:|---:|---:|---:|\n";
  double inside = 0;
  for (const Row& r : rows) {
    inside += r.seconds;
    s += "| " + r.name + (r.backward ? " (backward)" : "") + " | " +
         fmt("%.1f", double(r.calls) * per) + " | " + fmt("%.2f", r.seconds * 1e3 * per) + " | " +
         fmt("%.1f %%", wall_seconds > 0 ? 100.0 * r.seconds / wall_seconds : 0.0) + " | " +
         (r.flops > 0 && r.seconds > 0 ? fmt("%.0f", r.flops / r.seconds * 1e-9) : "") + " |\n";
  }
  const double outside = wall_seconds - inside;
  s += "| (outside every profiled op) | | " + fmt("%.2f", outside * 1e3 * per) + " | " +
       fmt("%.1f %%", wall_seconds > 0 ? 100.0 * outside / wall_seconds : 0.0) + " | |\n";
  return s;
}

std::string detail_markdown_table(const std::vector<DetailRow>& rows, double wall_seconds,
                                  int64_t steps, size_t max_rows) {
  const double per = steps > 0 ? 1.0 / double(steps) : 0.0;
  auto line = [&](const std::string& kind, const std::string& detail, double calls, double seconds,
                  double flops) {
    return "| " + kind + " | " + detail + " | " + format("%.1f", calls * per) + " | " +
           format("%.2f", seconds * 1e3 * per) + " | " +
           format("%.1f %%", wall_seconds > 0 ? 100.0 * seconds / wall_seconds : 0.0) + " | " +
           (flops > 0 && seconds > 0 ? format("%.0f", flops / seconds * 1e-9) : "") + " |\n";
  };
  std::string s = "| kernel | detail | calls a step | ms a step | share | GFLOP/s |\n";
  s += "|---|---|---:|---:|---:|---:|\n";
  double rest_calls = 0, rest_seconds = 0, rest_flops = 0;
  for (size_t i = 0; i < rows.size(); ++i) {
    const DetailRow& r = rows[i];
    if (i < max_rows) {
      s += line(r.kind, r.detail, double(r.calls), r.seconds, r.flops);
    } else {
      rest_calls += double(r.calls), rest_seconds += r.seconds, rest_flops += r.flops;
    }
  }
  if (rows.size() > max_rows)
    s += line("(the " + std::to_string(rows.size() - max_rows) + " other rows)", "", rest_calls,
              rest_seconds, rest_flops);
  return s;
}

}  // namespace dd::profile
