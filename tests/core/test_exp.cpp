// The vectorisable exp and expm1 of core/kernels/exp.h against libm's.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>

#include "core/kernels/exp.h"

using namespace dd;

namespace {

// Distance in units in the last place between two finite floats of the same sign.
int64_t ulps(float a, float b) {
  int32_t ia, ib;
  std::memcpy(&ia, &a, 4);
  std::memcpy(&ib, &b, 4);
  return std::abs(int64_t(ia) - int64_t(ib));
}

}  // namespace

TEST_CASE("exp_f32 is within 2 ulp of std::exp over the normal range", "[exp]") {
  // Every 1e-3 from -87 to 88 (175,000 points): results span 1.6e-38 to 1.7e38.
  int64_t worst = 0;
  float worst_x = 0;
  for (int64_t i = -87000; i <= 88000; ++i) {
    const float x = float(i) * 1e-3f;
    const int64_t u = ulps(exp_f32(x), std::exp(x));
    if (u > worst) worst = u, worst_x = x;
  }
  INFO("worst at x = " << worst_x);
  CHECK(worst <= 2);
  // Exact where the series is: exp(0) = 1, and the reduction is exact at multiples of ln 2
  // (n * ln 2 with n = 1: 2 up to the rounding of ln 2 itself).
  CHECK(exp_f32(0.f) == 1.f);
  CHECK(ulps(exp_f32(0.6931472f), 2.f) <= 1);
  // The last finite values: x = 88.7 (n = 128, past a float's largest exponent).
  CHECK(std::isfinite(exp_f32(88.7f)));
  CHECK(ulps(exp_f32(88.7f), std::exp(88.7f)) <= 2);
}

TEST_CASE("exp_f32 and expm1_f32 at the edges", "[exp]") {
  const float inf = std::numeric_limits<float>::infinity();
  const float nan = std::numeric_limits<float>::quiet_NaN();
  CHECK(exp_f32(89.f) == inf);
  CHECK(exp_f32(inf) == inf);
  CHECK(exp_f32(-88.f) == 0.f);  // std::exp gives a subnormal 6e-39 there
  CHECK(exp_f32(-inf) == 0.f);
  CHECK(std::isnan(exp_f32(nan)));
  CHECK(expm1_f32(89.f) == inf);
  CHECK(expm1_f32(-100.f) == -1.f);
  CHECK(expm1_f32(-inf) == -1.f);
  CHECK(std::isnan(expm1_f32(nan)));
}

TEST_CASE("expm1_f32 keeps the digits of small arguments", "[exp]") {
  // exp(x) - 1 in float has no correct digit at x = 1e-8 (exp rounds to 1); expm1 is x there.
  CHECK(expm1_f32(1e-8f) == 1e-8f);
  CHECK(expm1_f32(-1e-8f) == -1e-8f);
  CHECK(expm1_f32(0.f) == 0.f);
  // Relative error at most 2 ulp against std::expm1 from -87 to 10 (every 1e-3) and over
  // 1e-7 .. 1e-1 in both signs.
  int64_t worst = 0;
  for (int64_t i = -87000; i <= 10000; ++i) {
    const float x = float(i) * 1e-3f;
    worst = std::max(worst, ulps(expm1_f32(x), std::expm1(x)));
  }
  for (float x = 1e-7f; x < 0.1f; x *= 1.01f) {
    worst = std::max(worst, ulps(expm1_f32(x), std::expm1(x)));
    worst = std::max(worst, ulps(expm1_f32(-x), std::expm1(-x)));
  }
  CHECK(worst <= 2);
}
