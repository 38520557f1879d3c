// The cases of cmake/constant_store_probe.cpp, shared with tests/core/test_compiler.cpp: blocks
// of constants that GCC 12.2 with AVX-512 stores wrongly unless -fno-tree-slp-vectorize is given.
#pragma once

#include <cstdio>
#include <vector>

namespace dd_probe {

// Each function is out of line so that the store happens here, at run time, not folded away.
__attribute__((noinline)) inline void copy_table(float* out) {
  const float table[8] = {1, 0, 1, 0, 0, 0, 0, 0};
  for (int i = 0; i < 8; ++i) out[i] = table[i];
}
__attribute__((noinline)) inline std::vector<float> float_list() {
  return std::vector<float>{1, 2, 1, 2, 0, 0, 0, 0};
}
__attribute__((noinline)) inline std::vector<double> double_list() {
  return std::vector<double>{3, 3, 0, 0};
}
__attribute__((noinline)) inline std::vector<int> int_list() {
  return std::vector<int>{7, 0, 7, 0, 0, 0, 0, 0};
}

template <typename T>
inline int count_wrong(const char* what, const T* got, const std::vector<double>& want) {
  int wrong = 0;
  for (size_t i = 0; i < want.size(); ++i) wrong += double(got[i]) != want[i];
  if (wrong > 0) std::printf("%s: %d of %zu values stored wrong\n", what, wrong, want.size());
  return wrong;
}

// The number of values stored wrongly over all the cases (0 when the compiler is right); each
// wrong case is printed.
inline int constant_store_errors() {
  float table[8];
  copy_table(table);
  int wrong = count_wrong("table copy", table, {1, 0, 1, 0, 0, 0, 0, 0});
  wrong += count_wrong("float list", float_list().data(), {1, 2, 1, 2, 0, 0, 0, 0});
  wrong += count_wrong("double list", double_list().data(), {3, 3, 0, 0});
  wrong += count_wrong("int list", int_list().data(), {7, 0, 7, 0, 0, 0, 0, 0});
  return wrong;
}

}  // namespace dd_probe
