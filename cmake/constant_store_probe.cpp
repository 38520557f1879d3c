// Does this compiler store constant tables as written? GCC 12.2 (Debian bookworm) with AVX-512
// enabled (-march=native on an AVX-512 CPU, or x86-64-v4) at -O2/-O3 does not always: when the
// vectoriser turns a 32-byte block of constants into one store, and the block's low 16 bytes repeat
// an 8-byte pattern while its high 16 bytes are zero ({1, 0, 1, 0, 0, 0, 0, 0} as floats), the
// store is emitted as a broadcast of the 8 bytes over all 32: the zeros become 1, 0, 1, 0 (found
// through an expected vector in a test). Intrinsics are not affected; -fno-tree-slp-vectorize
// avoids it. CMakeLists.txt runs this with the project's flags and adds that flag when it fails.
// Exit status 0: every table came out as written.
#include "constant_store_cases.h"

int main() {
  return dd_probe::constant_store_errors() == 0 ? 0 : 1;
}
