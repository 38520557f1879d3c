# Google Benchmark programs, one per kernel family. `tools/run.sh bench` runs them and
# bench/compare_torch.py, which times the same work in PyTorch and prints the ratio.
# Kernel benchmarks link dd_core only; bench_networks measures whole nn/ modules, bench_optim
# nn/'s Adam.
file(GLOB DD_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench_*.cpp)
foreach(src ${DD_BENCH_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE dd_core benchmark::benchmark dd_warnings)
endforeach()
target_link_libraries(bench_networks PRIVATE dd_nn)
target_link_libraries(bench_optim PRIVATE dd_nn)
