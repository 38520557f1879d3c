// Parity with PyTorch: every op of core/ops.h against the fixtures of
// tests/reference/gen_fixtures.py (format: tests/reference/FORMAT.md). For each fixture the inputs
// are loaded, the differentiable ones marked requires_grad, our op run, out.backward(gout) called,
// and then
//   forward:   |ours - torch| <= 1e-5 + 1e-4 * |torch|  elementwise,
//   gradients: |ours - torch| <= 1e-4 + 1e-3 * |torch|  elementwise.
// The reference is float64 arithmetic rounded once to float32 (exact to float32), so these bounds
// measure our float32 arithmetic alone: a few ulp for an elementwise op, sqrt(n) ulp for a sum of n
// terms. Integer outputs (indices, argmin/argmax) and 0/1 masks must match exactly.
// An op that needs more says why next to its test. Set DD_PARITY_VERBOSE=1 to print the worst
// element of every comparison.
#include <unistd.h>
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "bf16_build.h"
#include "core/autograd.h"
#include "core/ops.h"
#include "core/plane_sweep.h"
#include "fixture.h"

namespace {

using dd::Shape;
using dd::Tensor;
using dd::test::Fixture;
using json = nlohmann::json;

struct Tol {
  double atol, rtol;
};
constexpr Tol kForward{1e-5, 1e-4};
constexpr Tol kGrad{1e-4, 1e-3};
constexpr Tol kExact{0.0, 0.0};

bool verbose() {
  const char* v = std::getenv("DD_PARITY_VERBOSE");
  return v && *v && std::string(v) != "0";
}

std::string index_str(int64_t flat, const Shape& shape) {
  Shape idx(shape.size());
  for (size_t d = shape.size(); d-- > 0;) {
    idx[d] = flat % shape[d];
    flat /= shape[d];
  }
  return dd::shape_str(idx);
}

// Checks |got - want| <= atol + rtol * |want| elementwise (and equal shapes); on failure the
// message names the worst element (largest error relative to its bound), its index and both values.
void check_close(const Tensor& got, const Tensor& want, Tol tol, const std::string& what) {
  INFO(what);
  REQUIRE(got.defined());
  INFO("shape ours " << got.shape_str() << ", torch " << want.shape_str());
  REQUIRE(got.shape() == want.shape());
  const std::vector<float> g = got.to_vector(), w = want.to_vector();
  double worst_ratio = 0, worst_abs = 0;
  int64_t worst = -1, failing = 0;
  for (size_t i = 0; i < g.size(); ++i) {
    const double err = std::fabs(double(g[i]) - double(w[i]));
    const double bound = tol.atol + tol.rtol * std::fabs(double(w[i]));
    failing += !(err <= bound);  // NaN fails
    const double ratio = std::isnan(err) ? INFINITY
                         : bound > 0     ? err / bound
                                         : (err > 0 ? INFINITY : 0);
    if (worst < 0 || ratio > worst_ratio) worst_ratio = ratio, worst = int64_t(i);
    if (!std::isnan(worst_abs) && !(err <= worst_abs)) worst_abs = err;
  }
  std::ostringstream msg;
  msg << what << ": " << g.size() << " elements, " << failing << " outside atol " << tol.atol
      << " + rtol " << tol.rtol << "; max |err| " << worst_abs;
  if (worst >= 0)
    msg << "; worst " << index_str(worst, want.shape()) << " ours " << g[worst] << " torch "
        << w[worst] << " (err/bound " << worst_ratio << ")";
  if (verbose()) std::printf("parity %s\n", msg.str().c_str());
  INFO(msg.str());
  CHECK(failing == 0);
}

using Outputs = std::map<std::string, Tensor>;
// Runs our op on the fixture's inputs (in meta "inputs" order) with its params; returns the named
// outputs ("out" at least).
using OpFn = std::function<Outputs(const json& params, std::vector<Tensor>& inputs)>;

// Checks every fixture "<op>-*.bin" against our op: forward outputs, then the gradients of
// sum(out * gout).
void check_op(const std::string& op, const OpFn& fn, Tol fwd = kForward, Tol grad = kGrad) {
  const std::vector<Fixture> fixtures = dd::test::load_fixtures_of(op);
  for (const Fixture& f : fixtures) {
    INFO("fixture " << f.path);
    REQUIRE(f.meta.at("op").get<std::string>() == op);
    const json& params = f.meta.at("params");
    std::vector<std::string> names = f.meta.at("inputs").get<std::vector<std::string>>();
    std::vector<std::string> grads = f.meta.at("grads").get<std::vector<std::string>>();
    std::vector<std::string> int_outputs = f.meta.at("int_outputs").get<std::vector<std::string>>();
    std::vector<Tensor> inputs;
    std::map<std::string, size_t> index;
    for (const auto& n : names) {
      index[n] = inputs.size();
      inputs.push_back(f.tensor(n).clone());  // a fresh leaf: the fixture stays untouched
    }
    for (const auto& n : grads) inputs[index.at(n)].set_requires_grad(true);

    Outputs outs = fn(params, inputs);
    for (const auto& n : f.meta.at("outputs").get<std::vector<std::string>>()) {
      INFO("output " << n);
      REQUIRE(outs.count(n));
      const bool exact = std::find(int_outputs.begin(), int_outputs.end(), n) != int_outputs.end();
      check_close(outs.at(n), f.tensor(n), exact ? kExact : fwd, f.name() + " " + n);
    }
    if (grads.empty()) continue;
    outs.at("out").backward(f.tensor("gout"));
    for (const auto& n : grads) {
      const Tensor& x = inputs[index.at(n)];
      INFO("gradient of " << n);
      REQUIRE(x.grad().defined());
      check_close(x.grad(), f.tensor("grad_" + n), grad, f.name() + " grad_" + n);
    }
  }
}

Outputs one(const Tensor& t) {
  return {{"out", t}};
}
float pf(const json& p, const char* key) {
  return p.at(key).get<float>();
}
int pi(const json& p, const char* key) {
  return p.at(key).get<int>();
}
bool pb(const json& p, const char* key) {
  return p.at(key).get<bool>();
}

}  // namespace

// ---- the reader itself ----

TEST_CASE("fixture reader: loads a fixture and rejects bad files", "[parity][fixture]") {
  namespace fs = std::filesystem;
  const std::string good = dd::test::fixture_path("conv2d-k3_s2_p1_d1_bias");
  const Fixture f = dd::test::load_fixture(good);
  // The case as gen_fixtures.py writes it: x [2, 3, 9, 11], weight [4, 3, 3, 3] and bias [4], so
  // out is [2, 4, 5, 6] ((9 + 2 - 3) / 2 + 1 = 5, (11 + 2 - 3) / 2 + 1 = 6).
  CHECK(f.meta["op"] == "conv2d");
  CHECK(f.meta["params"]["stride"] == 2);
  CHECK(f.tensor("x").shape() == Shape{2, 3, 9, 11});
  CHECK(f.tensor("out").shape() == Shape{2, 4, 5, 6});
  CHECK(f.tensor("grad_weight").shape() == Shape{4, 3, 3, 3});
  CHECK_THROWS_WITH(f.tensor("nope"), Catch::Contains("no tensor \"nope\""));

  std::ifstream in(good, std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const fs::path dir =
      fs::temp_directory_path() / ("dd_fixture_test_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const std::string bad = (dir / "bad.bin").string();
  auto write = [&](const std::string& content) {
    std::ofstream out(bad, std::ios::binary | std::ios::trunc);
    out << content;
  };
  // Every prefix of the file is truncated somewhere: in the header, the meta, a name, a shape or
  // the data. Each must throw naming the file and "truncated".
  for (size_t len : {size_t(0), size_t(3), size_t(4), size_t(7), size_t(11), size_t(40),
                     bytes.size() / 2, bytes.size() - 1}) {
    INFO("prefix of " << len << " bytes");
    write(bytes.substr(0, len));
    CHECK_THROWS_WITH(dd::test::load_fixture(bad),
                      Catch::Contains(bad) && Catch::Contains("truncated"));
  }
  write("DDFY" + bytes.substr(4));
  CHECK_THROWS_WITH(dd::test::load_fixture(bad), Catch::Contains(bad) && Catch::Contains("magic"));
  write(bytes.substr(0, 4) + std::string("\x02\0\0\0", 4) + bytes.substr(8));
  CHECK_THROWS_WITH(dd::test::load_fixture(bad), Catch::Contains("version 2"));
  write(bytes + "x");
  CHECK_THROWS_WITH(dd::test::load_fixture(bad), Catch::Contains("1 trailing bytes"));
  std::string broken = bytes;
  broken[12] = '#';  // the first byte of the JSON
  write(broken);
  CHECK_THROWS_WITH(dd::test::load_fixture(bad), Catch::Contains("not valid JSON"));
  CHECK_THROWS_WITH(dd::test::load_fixture((dir / "missing.bin").string()),
                    Catch::Contains("missing.bin") && Catch::Contains("cannot open"));
  fs::remove_all(dir);
}

// ---- elementwise ----

TEST_CASE("parity: elementwise ops match PyTorch", "[parity]") {
  auto binary = [](Tensor (*f)(const Tensor&, const Tensor&)) {
    return [f](const json&, std::vector<Tensor>& in) { return one(f(in[0], in[1])); };
  };
  auto unary = [](Tensor (*f)(const Tensor&)) {
    return [f](const json&, std::vector<Tensor>& in) { return one(f(in[0])); };
  };
  using Bin = Tensor (*)(const Tensor&, const Tensor&);
  using Un = Tensor (*)(const Tensor&);
  check_op("add", binary(static_cast<Bin>(dd::add)));
  check_op("sub", binary(static_cast<Bin>(dd::sub)));
  check_op("mul", binary(static_cast<Bin>(dd::mul)));
  check_op("div", binary(static_cast<Bin>(dd::div)));
  check_op("minimum", binary(dd::minimum));
  check_op("maximum", binary(dd::maximum));
  check_op("gt", binary(static_cast<Bin>(dd::gt)), kExact);
  check_op("lt", binary(static_cast<Bin>(dd::lt)), kExact);
  check_op("neg", unary(static_cast<Un>(dd::neg)));
  check_op("exp", unary(static_cast<Un>(dd::exp)));
  check_op("log", unary(static_cast<Un>(dd::log)));
  check_op("abs", unary(static_cast<Un>(dd::abs)));
  check_op("sqrt", unary(static_cast<Un>(dd::sqrt)));
  check_op("relu", unary(static_cast<Un>(dd::relu)));
  check_op("sigmoid", unary(static_cast<Un>(dd::sigmoid)));
  check_op("pow", [](const json& p, std::vector<Tensor>& in) {
    return one(dd::pow(in[0], pf(p, "exponent")));
  });
  check_op("add_scalar", [](const json& p, std::vector<Tensor>& in) {
    return one(dd::add(in[0], pf(p, "scalar")));
  });
  check_op("mul_scalar", [](const json& p, std::vector<Tensor>& in) {
    return one(dd::mul(in[0], pf(p, "scalar")));
  });
  check_op(
      "gt_scalar",
      [](const json& p, std::vector<Tensor>& in) { return one(dd::gt(in[0], pf(p, "scalar"))); },
      kExact);
  check_op(
      "lt_scalar",
      [](const json& p, std::vector<Tensor>& in) { return one(dd::lt(in[0], pf(p, "scalar"))); },
      kExact);
  check_op("clamp", [](const json& p, std::vector<Tensor>& in) {
    return one(dd::clamp(in[0], pf(p, "lo"), pf(p, "hi")));
  });
  check_op("elu", [](const json& p, std::vector<Tensor>& in) {
    return one(dd::elu(in[0], pf(p, "alpha")));
  });
  check_op("where", [](const json&, std::vector<Tensor>& in) {
    return one(dd::where(in[0], in[1], in[2]));
  });
  check_op("sum_to", [](const json& p, std::vector<Tensor>& in) {
    return one(dd::sum_to(in[0], p.at("shape").get<Shape>()));
  });
}

// ---- reductions ----

TEST_CASE("parity: reductions match PyTorch", "[parity]") {
  for (const char* op : {"sum", "mean"}) {
    const bool is_sum = std::string(op) == "sum";
    check_op(op, [is_sum](const json& p, std::vector<Tensor>& in) {
      if (p.at("dims").is_null()) return one(is_sum ? dd::sum(in[0]) : dd::mean(in[0]));
      const Shape dims = p.at("dims").get<Shape>();
      const bool keep = pb(p, "keepdim");
      return one(is_sum ? dd::sum(in[0], dims, keep) : dd::mean(in[0], dims, keep));
    });
  }
  for (const char* op : {"min", "max"}) {
    const bool is_min = std::string(op) == "min";
    check_op(op, [is_min](const json& p, std::vector<Tensor>& in) {
      auto [values, indices] = is_min ? dd::min(in[0], pi(p, "dim"), pb(p, "keepdim"))
                                      : dd::max(in[0], pi(p, "dim"), pb(p, "keepdim"));
      return Outputs{{"out", values}, {"indices", indices}};
    });
  }
  check_op("argmin", [](const json& p, std::vector<Tensor>& in) {
    return one(dd::argmin(in[0], pi(p, "dim"), pb(p, "keepdim")));
  });
  check_op("argmax", [](const json& p, std::vector<Tensor>& in) {
    return one(dd::argmax(in[0], pi(p, "dim"), pb(p, "keepdim")));
  });
}

// ---- matmul ----

TEST_CASE("parity: matmul matches PyTorch", "[parity]") {
  check_op("matmul",
           [](const json&, std::vector<Tensor>& in) { return one(dd::matmul(in[0], in[1])); });
}

// ---- joining and indexing ----

TEST_CASE("parity: concat, stack and masked_select match PyTorch", "[parity]") {
  check_op("concat", [](const json& p, std::vector<Tensor>& in) {
    return one(dd::concat(in, pi(p, "dim")));
  });
  check_op("stack",
           [](const json& p, std::vector<Tensor>& in) { return one(dd::stack(in, pi(p, "dim"))); });
  check_op("masked_select", [](const json&, std::vector<Tensor>& in) {
    return one(dd::masked_select(in[0], in[1]));
  });
}

// ---- resampling ----

TEST_CASE("parity: upsample and grid_sample match PyTorch", "[parity]") {
  check_op("upsample_nearest2d", [](const json& p, std::vector<Tensor>& in) {
    return one(dd::upsample_nearest2d(in[0], pi(p, "scale")));
  });
  check_op("upsample_bilinear2d", [](const json& p, std::vector<Tensor>& in) {
    return one(
        dd::upsample_bilinear2d(in[0], pi(p, "out_h"), pi(p, "out_w"), pb(p, "align_corners")));
  });
  check_op("grid_sample", [](const json& p, std::vector<Tensor>& in) {
    const std::string padding = p.at("padding").get<std::string>();
    REQUIRE((padding == "zeros" || padding == "border"));
    return one(dd::grid_sample(in[0], in[1],
                               padding == "zeros" ? dd::Padding::Zeros : dd::Padding::Border,
                               pb(p, "align_corners")));
  });
}

// ---- the plane-sweep cost ----

TEST_CASE("parity: plane_sweep_cost matches PyTorch grid_sample then abs and mean", "[parity]") {
  // The reference samples f_s with grid_sample (zeros, align_corners) once per plane; ours fuses
  // the P planes into one kernel. The sums are over C = 4 channels: the default bounds hold.
  check_op("plane_sweep_cost", [](const json&, std::vector<Tensor>& in) {
    return one(dd::plane_sweep_cost(in[0], in[1], in[2]));
  });
}

// ---- batch norm ----

TEST_CASE("parity: batch_norm2d and batch_norm2d_relu match PyTorch", "[parity]") {
  for (const char* op : {"batch_norm2d", "batch_norm2d_relu"}) {
    const bool relu = std::string(op) == "batch_norm2d_relu";
    check_op(op, [relu](const json& p, std::vector<Tensor>& in) {
      Tensor running_mean = in[3], running_var = in[4];  // updated in place in training
      const auto bn = relu ? dd::batch_norm2d_relu : dd::batch_norm2d;
      Tensor y = bn(in[0], in[1], in[2], running_mean, running_var, pb(p, "training"),
                    pf(p, "momentum"), pf(p, "eps"));
      return Outputs{
          {"out", y}, {"running_mean_out", running_mean}, {"running_var_out", running_var}};
    });
  }
}

// ---- SSIM ----

TEST_CASE("parity: ssim_loss matches Monodepth2's SSIM in PyTorch", "[parity]") {
  check_op("ssim_loss",
           [](const json&, std::vector<Tensor>& in) { return one(dd::ssim_loss(in[0], in[1])); });
}

// ---- pooling and padding ----

TEST_CASE("parity: max_pool2d, avg_pool2d and reflection_pad2d match PyTorch", "[parity]") {
  check_op("max_pool2d", [](const json& p, std::vector<Tensor>& in) {
    return one(dd::max_pool2d(in[0], pi(p, "kernel"), pi(p, "stride"), pi(p, "padding")));
  });
  check_op("avg_pool2d", [](const json& p, std::vector<Tensor>& in) {
    return one(dd::avg_pool2d(in[0], pi(p, "kernel"), pi(p, "stride"), pi(p, "padding")));
  });
  check_op("reflection_pad2d", [](const json& p, std::vector<Tensor>& in) {
    return one(dd::reflection_pad2d(in[0], pi(p, "pad")));
  });
}

// ---- convolution ----

TEST_CASE("parity: conv2d matches PyTorch", "[parity]") {
  check_op("conv2d", [](const json& p, std::vector<Tensor>& in) {
    const Tensor bias = pb(p, "bias") ? in.at(2) : Tensor();
    return one(
        dd::conv2d(in[0], in[1], bias, pi(p, "stride"), pi(p, "padding"), pi(p, "dilation")));
  });
}

// bf16 products: the fixture's x, weight and gout are exact in bfloat16, so the products are exact
// in float32 and the usual bounds hold (that bf16 is taken on this shape at all is checked in
// test_conv.cpp, "conv2d takes bf16 only where it pays").
TEST_CASE("parity: conv2d with bf16 products matches PyTorch", "[parity]") {
  if (!dd_test::bf16_kernels_built()) return;
  check_op("conv2d_bf16", [](const json& p, std::vector<Tensor>& in) {
    const dd::ConvPrecisionGuard precision(dd::ConvPrecision::bf16);
    return one(
        dd::conv2d(in[0], in[1], in.at(2), pi(p, "stride"), pi(p, "padding"), pi(p, "dilation")));
  });
}
