#include <catch2/catch.hpp>

#include <chrono>
#include <thread>
#include <utility>

#include "core/ops.h"
#include "core/profile.h"

using namespace dd;

namespace {

const profile::Row* find_row(const std::vector<profile::Row>& rows, const std::string& name,
                             bool backward) {
  for (const profile::Row& r : rows)
    if (r.name == name && r.backward == backward) return &r;
  return nullptr;
}

// Turns profiling on for the test and off (with the rows dropped) afterwards.
struct Profiling {
  Profiling() {
    profile::reset();
    profile::set_enabled(true);
  }
  ~Profiling() {
    profile::set_enabled(false);
    profile::reset();
  }
};

// x [1, 2, 4, 4] and w [3, 2, 3, 3] of ones, both needing gradients.
std::pair<Tensor, Tensor> conv_operands() {
  Tensor x = Tensor::ones({1, 2, 4, 4});
  Tensor w = Tensor::ones({3, 2, 3, 3});
  x.set_requires_grad();
  w.set_requires_grad();
  return {x, w};
}

}  // namespace

TEST_CASE("profile is off by default and records nothing then", "[profile]") {
  profile::reset();
  CHECK_FALSE(profile::enabled());
  const Tensor x = Tensor::ones({1, 2, 4, 4});
  const Tensor w = Tensor::ones({3, 2, 3, 3});
  conv2d(x, w, Tensor(), 1, 1, 1);
  CHECK(profile::rows().empty());
}

TEST_CASE("profile counts a convolution's calls and FLOPs forward and backward", "[profile]") {
  Profiling on;
  const auto [x, w] = conv_operands();
  const Tensor y = conv2d(x, w, Tensor(), 1, 1, 1);  // [1, 3, 4, 4]
  sum(y).backward();
  const std::vector<profile::Row> rows = profile::rows();
  // 2 FLOPs x N 1 x Cout 3 x 4x4 outputs x Cin 2 x 3x3 taps = 1728 for the forward; backward
  // computes dx and dW, one product of that size each.
  const profile::Row* fwd = find_row(rows, "conv2d", false);
  const profile::Row* bwd = find_row(rows, "conv2d", true);
  REQUIRE(fwd != nullptr);
  REQUIRE(bwd != nullptr);
  CHECK(fwd->calls == 1);
  CHECK(fwd->flops == 1728.0);
  CHECK(bwd->calls == 1);
  CHECK(bwd->flops == 2 * 1728.0);
  // sum's forward and its backward closure are rows of their own.
  CHECK(find_row(rows, "sum", false) != nullptr);
  CHECK(find_row(rows, "sum", true) != nullptr);
}

TEST_CASE("profile charges nested scopes exclusively", "[profile]") {
  Profiling on;
  // Outer sleeps 10 ms, then opens inner, which sleeps 10 ms. Were the inner time charged to the
  // outer too, the rows would add up to about 30 ms in 20 ms of wall time.
  const auto start = std::chrono::steady_clock::now();
  {
    const profile::Scope outer("outer");
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
    const profile::Scope inner("inner");
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  const double wall =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  const std::vector<profile::Row> rows = profile::rows();
  REQUIRE(rows.size() == 2);
  double total = 0;
  for (const profile::Row& r : rows) {
    CHECK(r.calls == 1);
    CHECK(r.seconds >= 0.010);  // each slept at least 10 ms
    total += r.seconds;
  }
  CHECK(total <= wall);
}

TEST_CASE("profile records only the thread that turned it on", "[profile]") {
  Profiling on;
  std::thread other([] {
    const Tensor a = Tensor::ones({8});
    add(a, a);
  });
  other.join();
  CHECK(profile::rows().empty());
  add(Tensor::ones({8}), Tensor::ones({8}));
  const std::vector<profile::Row> rows = profile::rows();
  REQUIRE(rows.size() == 1);
  CHECK(rows[0].name == "add");
}

TEST_CASE("profile table gives each row per step and the time outside the ops", "[profile]") {
  std::vector<profile::Row> rows(2);
  rows[0].name = "conv2d";
  rows[0].calls = 40;
  rows[0].seconds = 0.5;
  rows[0].flops = 100e9;  // 100 GFLOP in 0.5 s: 200 GFLOP/s
  rows[1].name = "conv2d";
  rows[1].backward = true;
  rows[1].calls = 40;
  rows[1].seconds = 0.3;
  // 2 steps in 1 s of wall time: 20 calls and 250 ms a step for the forward, 50 % of the wall
  // time; 0.2 s outside the ops, 100 ms a step, 20 %.
  const std::string t = profile::markdown_table(rows, 1.0, 2);
  CHECK(t.find("| conv2d | 20.0 | 250.00 | 50.0 % | 200 |\n") != std::string::npos);
  CHECK(t.find("| conv2d (backward) | 20.0 | 150.00 | 30.0 % |  |\n") != std::string::npos);
  CHECK(t.find("| (outside every profiled op) | | 100.00 | 20.0 % | |\n") != std::string::npos);
}

TEST_CASE("profile details each convolution kernel call by its shape", "[profile]") {
  Profiling on;
  const auto [x, w] = conv_operands();
  sum(conv2d(x, w, Tensor(), 1, 1, 1)).backward();
  sum(conv2d(x.detach(), w, Tensor(), 2, 0, 1)).backward();  // only dW: x needs no gradient
  const std::vector<profile::DetailRow> rows = profile::detail_rows();
  auto find = [&](const std::string& kind, const std::string& detail) {
    for (const profile::DetailRow& r : rows)
      if (r.kind == kind && r.detail == detail) return &r;
    return static_cast<const profile::DetailRow*>(nullptr);
  };
  // Padding 1 is "same" for a 3x3 kernel and is not spelled out; padding 0 is.
  for (const char* kind : {"conv2d forward", "conv2d dx", "conv2d dW"}) {
    const profile::DetailRow* r = find(kind, "N1 C2 4x4 > 3 k3 s1");
    REQUIRE(r != nullptr);
    CHECK(r->calls == 1);
    CHECK(r->flops == 1728.0);  // as the op row's test above: 2 x 3 x 16 x 2 x 9
  }
  // Stride 2 without padding: one output, 2 x 3 x 1 x 2 x 9 = 108 FLOPs; no dx row.
  REQUIRE(find("conv2d forward", "N1 C2 4x4 > 3 k3 s2 p0") != nullptr);
  CHECK(find("conv2d forward", "N1 C2 4x4 > 3 k3 s2 p0")->flops == 108.0);
  CHECK(find("conv2d dW", "N1 C2 4x4 > 3 k3 s2 p0") != nullptr);
  CHECK(find("conv2d dx", "N1 C2 4x4 > 3 k3 s2 p0") == nullptr);
  CHECK(rows.size() == 5);
}

TEST_CASE("profile detail table keeps the largest rows and sums the rest", "[profile]") {
  std::vector<profile::DetailRow> rows(3);
  rows[0] = {"conv2d dx", "N4 C64 16x48 > 64 k3 s1", 8, 0.4, 80e9};  // 200 GFLOP/s
  rows[1] = {"conv2d dW", "N4 C16 66x194 > 1 k3 s1 p0", 4, 0.1, 1e9};
  rows[2] = {"conv2d forward", "N4 C16 66x194 > 1 k3 s1 p0", 4, 0.1, 1e9};
  // 2 steps in 1 s: the first row 4 calls and 200 ms a step, 40 %; the two others together 4
  // calls, 100 ms a step, 20 %, 2 GFLOP in 0.2 s = 10 GFLOP/s.
  const std::string t = profile::detail_markdown_table(rows, 1.0, 2, 1);
  CHECK(t.find("| conv2d dx | N4 C64 16x48 > 64 k3 s1 | 4.0 | 200.00 | 40.0 % | 200 |\n") !=
        std::string::npos);
  CHECK(t.find("| (the 2 other rows) |  | 4.0 | 100.00 | 20.0 % | 10 |\n") != std::string::npos);
  CHECK(t.find("C16") == std::string::npos);
}
