// The bf16 tests on a build without the bf16 kernels.
//
// A build for a CPU without AVX512-BF16 (-DDD_MARCH=x86-64-v3, or -march=native on such a CPU)
// has no bf16 kernels, and asking for them must fail with the reason rather than run float32
// under bf16's name. There each bf16 test checks that refusal instead, and says so (WARN). On a
// build with the kernels the CPU must run them (the project's machines do: docs/BENCHMARKS.md),
// so a missing extension fails the test instead of skipping it.
//
//   if (!dd_test::bf16_kernels_built()) return;  // refusal checked
#pragma once

#include <catch2/catch.hpp>

#include "core/kernels/gemm_bf16.h"
#include "core/ops.h"

namespace dd_test {

// What require_conv_precision says when bf16 cannot run (core/ops/conv.cpp).
constexpr const char* kBf16Refusal = "conv precision bf16: needs a CPU with AVX512-BF16";

inline bool bf16_kernels_built() {
#ifdef __AVX512BF16__
  REQUIRE(dd::bf16::available());
  return true;
#else
  WARN("this build has no bf16 kernels: checking that bf16 is refused instead");
  CHECK_FALSE(dd::bf16::available());
  CHECK_THROWS_WITH(dd::require_conv_precision(dd::ConvPrecision::bf16),
                    Catch::Contains(kBf16Refusal));
  return false;
#endif
}

}  // namespace dd_test
