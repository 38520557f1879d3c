// Where the time goes: a per-op wall-clock profile of the engine, for one thread.
//
// Off by default; then a Scope costs one thread-local test. Turned on (on the calling thread only,
// so that data-loader threads running ops beside it are not mixed in), every op's entry point and
// every backward closure times itself. Times are *exclusive*: a scope nested in another (an op
// called by a backward closure, a copy inside an op) is charged to itself and subtracted from its
// parent, so the rows add up to the time spent inside profiled scopes, never more than the wall
// time. Rows are keyed by (name, pass): the pass is "backward" inside Tensor::backward (the
// closure's own work and the ops it calls), else "forward".
//
//   profile::set_enabled(true);
//   ... training steps ...
//   for (const profile::Row& r : profile::rows()) ...   // r.seconds, r.calls, r.flops
//
// FLOPs are counted where an op knows them (convolution, matrix products: 2 per multiply-add), so
// that a row can say how fast it ran; add_flops charges the innermost open scope.
#pragma once

#include <chrono>
#include <cstdint>
#include <string>
#include <vector>

namespace dd::profile {

void set_enabled(bool on);  // for the calling thread
bool enabled();
void reset();  // drops every row (of the calling thread)

struct Row {
  std::string name;
  bool backward = false;
  int64_t calls = 0;
  double seconds = 0;  // exclusive
  double flops = 0;    // 0 where the op does not count them
};
std::vector<Row> rows();  // largest time first

// The rows as a Markdown table per step: op ("NAME (backward)" for a backward row), calls, ms,
// share of `wall_seconds` (the time the `steps` took), GFLOP/s where counted; then the time
// outside every profiled scope.
std::string markdown_table(const std::vector<Row>& rows, double wall_seconds, int64_t steps);

// Times the enclosing block as `name` (a string literal: its pointer is kept).
class Scope {
 public:
  explicit Scope(const char* name) {
    if (enabled()) open(name);
  }
  ~Scope() {
    if (open_) close();
  }
  Scope(const Scope&) = delete;
  Scope& operator=(const Scope&) = delete;

 private:
  void open(const char* name);
  void close();
  bool open_ = false;
};

void add_flops(double flops);

// A finer table beside the op rows: single kernel calls, each timed whole (inclusive) under a kind
// ("conv2d forward") and a detail (the convolution's shape), so that a slow shape stands out of
// its op's row. Recorded only while the calling thread has profiling on; reset() clears it too.
struct DetailRow {
  std::string kind, detail;
  int64_t calls = 0;
  double seconds = 0;
  double flops = 0;
};
void add_detail(const char* kind, const std::string& detail, double seconds, double flops);
std::vector<DetailRow> detail_rows();  // largest time first

// The detail rows as a Markdown table per step: kind, detail, calls, ms, share of `wall_seconds`,
// GFLOP/s where counted. At most `max_rows` rows (the largest), then one row for the rest.
std::string detail_markdown_table(const std::vector<DetailRow>& rows, double wall_seconds,
                                  int64_t steps, size_t max_rows);

// Marks the calling thread as running a backward pass while alive (Tensor::backward).
class BackwardPass {
 public:
  BackwardPass();
  ~BackwardPass();
  BackwardPass(const BackwardPass&) = delete;
  BackwardPass& operator=(const BackwardPass&) = delete;

 private:
  bool previous_;
};

}  // namespace dd::profile
