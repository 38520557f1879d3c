// The compiler as this build runs it: blocks of constants must be stored as written. GCC 12.2 with
// AVX-512 stores {1, 0, 1, 0, 0, 0, 0, 0} as {1, 0, 1, 0, 1, 0, 1, 0} unless the SLP vectoriser is
// off; CMakeLists.txt probes for that at configure time (cmake/constant_store_probe.cpp) and turns
// it off. This test compiles the same cases with the flags of every test target, so that a build
// whose flags escaped the probe fails here instead of computing with wrong constants.
#include <catch2/catch.hpp>

#include "cmake/constant_store_cases.h"

TEST_CASE("constant tables are stored as written by the compiler", "[compiler]") {
  // 0 wrong values expected; with GCC 12.2, -O3 -march=native on an AVX-512 CPU and without
  // -fno-tree-slp-vectorize the count is 8 (2 + 4 + 2 in the three cases it breaks).
  CHECK(dd_probe::constant_store_errors() == 0);
}
