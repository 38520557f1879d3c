// Which of simd.h's paths this build's kernels take.
#include "core/kernels/simd.h"

namespace dd::simd {

const char* instruction_set() {
#if DD_SIMD_AVX512
  return "AVX-512";
#elif defined(__AVX2__) && defined(__FMA__)
  return "AVX2 + FMA";
#else
  return "generic vectors";
#endif
}

}  // namespace dd::simd
