// The AVX-512 lane mask both convolution files use for row tails.
#pragma once

#include <immintrin.h>

#include <algorithm>
#include <cstdint>

namespace dd {

// The first n lanes of a 16-float vector (n clamped to [0, 16]).
inline __mmask16 lanes(int64_t n) {
  return static_cast<__mmask16>(
      _bzhi_u32(0xFFFF, static_cast<unsigned>(std::clamp<int64_t>(n, 0, 16))));
}

}  // namespace dd
