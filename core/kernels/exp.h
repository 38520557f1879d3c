// exp and expm1 in float that the compiler can vectorise: std::exp stays a scalar call to libm
// in our loops (glibc offers vector variants only under -ffast-math), which keeps the whole loop
// of exp, ELU and sigmoid scalar (ELU: 8.4 ms of the demo's step; 3.4 ms with these and its
// select written so that GCC if-converts it, docs/BENCHMARKS.md section 5).
//
// Method: exp(x) = 2^n exp(r) with n = round(x / ln 2) and r = x - n ln 2 in [-ln2/2, ln2/2],
// ln 2 split in two parts (the first with few mantissa bits, so n * part is exact) to keep r
// exact; exp(r) by its Taylor series to r^7/7!, whose truncation error there is below
// 0.35^8 / 8! = 5e-9, a tenth of float's half ulp at 1; 2^n built in the exponent bits.
// Measured against std::exp over [-87, 88]: at most 2 ulp (tests/core/test_exp.cpp).
// Edges: NaN gives NaN, x > 88.72 gives +inf, x < -87.33 gives 0 (std::exp would give a
// subnormal below 1.2e-38 there).
// Every select between computed values is written as a bit blend (select_bits): from `c ? a : b`
// GCC 12 moves the arithmetic of a and b under the condition and then, under the default
// trapping math, will not vectorise the loop without AVX-512's masked operations (AVX2: ELU 15 ms
// a step instead of 3). The values are the same either way.
#pragma once

#include <cmath>
#include <cstdint>
#include <limits>

namespace dd {

// c ? a : b, with both a and b computed (see above).
inline float select_bits(bool c, float a, float b) {
  const int32_t m = -static_cast<int32_t>(c);
  return __builtin_bit_cast(
      float, (__builtin_bit_cast(int32_t, a) & m) | (__builtin_bit_cast(int32_t, b) & ~m));
}

namespace exp_detail {

constexpr float kLog2e = 1.44269504088896341f;
constexpr float kLn2Hi = 0.693359375f;     // 8 significant bits: n * kLn2Hi is exact for |n| < 2^15
constexpr float kLn2Lo = -2.12194440e-4f;  // ln 2 - kLn2Hi
constexpr float kMaxArg = 88.7228394f;     // above: +inf (ln of float's largest value)
constexpr float kMinArg = -87.3365479f;    // below: 0 (ln of float's smallest normal value)

// 2^n for an integer-valued n in [-126, 127], from the exponent bits.
inline float pow2(float n) {
  const int32_t bits = (static_cast<int32_t>(n) + 127) << 23;
  // A bit cast, not memcpy: GCC 12 does not vectorise a loop around a memcpy to a local.
  return __builtin_bit_cast(float, bits);
}

// round(v) to the nearest integer (ties to even) for |v| < 2^22: adding 1.5 * 2^23 leaves no
// fraction bits. std::floor and std::fmin / fmax would keep the loop scalar (GCC 12 vectorises
// neither without relaxed floating-point flags); these are plain arithmetic and compares.
inline float round_small(float v) {
  constexpr float kShifter = 12582912.f;  // 1.5 * 2^23
  return (v + kShifter) - kShifter;
}
// x into [kMinArg, kMaxArg], and a NaN to 0: the callers return the NaN itself at the end, and
// with 0 pow2's float-to-int conversion and shift stay defined (a NaN converts to INT_MIN on x86,
// and shifting that left is undefined behaviour, which -fsanitize=undefined reports).
inline float clamp_arg(float x) {
  return select_bits(x != x, 0.f,
                     select_bits(x < kMinArg, kMinArg, select_bits(x > kMaxArg, kMaxArg, x)));
}

// m * 2^n for n in [-126, 128]: n = 128 (x just below kMaxArg) is not a float's exponent, so a
// positive n is applied as 2^(n-1) * 2.
inline float scale_pow2(float m, float n) {
  const bool high = n > 0.f;
  return m * pow2(n - select_bits(high, 1.f, 0.f)) * select_bits(high, 2.f, 1.f);
}

// r + r^2 (1/2! + r/3! + ... + r^5/7!): exp(r) - 1 without the cancellation of subtracting 1.
inline float expm1_reduced(float r) {
  float p = 1.f / 5040.f;
  p = p * r + 1.f / 720.f;
  p = p * r + 1.f / 120.f;
  p = p * r + 1.f / 24.f;
  p = p * r + 1.f / 6.f;
  p = p * r + 0.5f;
  return r + r * r * p;
}

}  // namespace exp_detail

inline float exp_f32(float x) {
  using namespace exp_detail;
  const float xc = clamp_arg(x);
  const float n = round_small(xc * kLog2e);
  const float r = (xc - n * kLn2Hi) - n * kLn2Lo;
  float y = scale_pow2(1.f + expm1_reduced(r), n);
  y = select_bits(x > kMaxArg, std::numeric_limits<float>::infinity(), y);
  y = select_bits(x < kMinArg, 0.f, y);
  return select_bits(x != x, x, y);
}

// exp(x) - 1, accurate near 0 (where exp(x) - 1 in float loses the digits of x).
inline float expm1_f32(float x) {
  using namespace exp_detail;
  const float xc = clamp_arg(x);
  const float n = round_small(xc * kLog2e);
  const float r = (xc - n * kLn2Hi) - n * kLn2Lo;
  const float e = expm1_reduced(r);
  // 2^n e + (2^n - 1): 2^n - 1 is exact for the n that matter (|n| < 24), so only the one
  // rounding of the sum is left; (1 + e) 2^n - 1 would round 1 + e first and lose up to 3 ulp.
  const float t = pow2(select_bits(n < 127.f, n, 127.f));
  const float scaled = t * e + (t - 1.f), large = scale_pow2(1.f + e, n) - 1.f;
  float y = select_bits(n == 0.f, e, select_bits(n < 128.f, scaled, large));
  y = select_bits(x > kMaxArg, std::numeric_limits<float>::infinity(), y);
  y = select_bits(x < kMinArg, -1.f, y);
  return select_bits(x != x, x, y);
}

}  // namespace dd
