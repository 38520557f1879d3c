# DynamicDepth in C++ on its own CPU engine. One library per layer:
#   dd_core (tensor, autograd, kernels) <- dd_nn, dd_geometry <- dd_dynamicdepth <- tools
# docs/ARCHITECTURE.md says what each layer may include.
cmake_minimum_required(VERSION 3.20)
project(dynamicdepth LANGUAGES CXX)

if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(DD_NATIVE "Compile for this machine's CPU (-march=native)" ON)
# Another CPU than this one: e.g. x86-64-v3 (AVX2 + FMA, no AVX-512) or x86-64 (SSE2 only). The
# kernels take AVX-512 where the target has it and portable vectors otherwise (core/kernels/simd.h).
set(DD_MARCH "" CACHE STRING "Compile for this -march= target instead of native (empty: see DD_NATIVE)")
option(DD_WERROR "Treat warnings as errors" OFF)

find_package(OpenMP REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)

# Warnings for our own targets only (third-party headers are included as SYSTEM).
add_library(dd_warnings INTERFACE)
# -Wno-psabi: without AVX-512 GCC notes that passing a 64-byte vector by value has an ABI that
# depends on the ISA (core/kernels/simd.h's portable path). It matters only for objects built
# with different flags and linked together, which this project never does.
target_compile_options(dd_warnings INTERFACE -Wall -Wextra -Wno-psabi)
if(DD_WERROR)
  target_compile_options(dd_warnings INTERFACE -Werror)
endif()
set(DD_MARCH_FLAG "")
if(DD_MARCH)
  set(DD_MARCH_FLAG -march=${DD_MARCH})
elseif(DD_NATIVE)
  set(DD_MARCH_FLAG -march=native)
endif()
add_compile_options(${DD_MARCH_FLAG})
add_compile_options($<$<CONFIG:Release>:-O3>)
# No errno from the maths functions (we never read it): without this GCC keeps every std::sqrt in
# a loop scalar, for the errno of a negative argument, and Adam's update took five times as long
# (docs/BENCHMARKS.md section 5). Results are the same: sqrt is correctly rounded either way.
add_compile_options(-fno-math-errno)

# GCC 12.2 with AVX-512 stores some blocks of constants wrongly (cmake/constant_store_probe.cpp says
# which). The probe is built with this project's flags and run; if it fails, the SLP vectoriser
# that makes those stores is turned off for every target, and the probe must pass with that.
# (-O3, the Release level: the wrong stores need -O2 or more.)
set(DD_PROBE_FLAGS -O3 -fno-math-errno ${DD_MARCH_FLAG})
function(dd_probe_constant_stores result extra_flags)
  # Names of their own per call: try_run keeps its results in the cache.
  try_run(run_status_${result} compiled_${result} ${CMAKE_BINARY_DIR}/probes
          ${CMAKE_SOURCE_DIR}/cmake/constant_store_probe.cpp
          COMPILE_DEFINITIONS ${DD_PROBE_FLAGS} ${extra_flags}
          CXX_STANDARD 17
          COMPILE_OUTPUT_VARIABLE compile_output RUN_OUTPUT_VARIABLE run_output)
  if(NOT compiled_${result})
    message(FATAL_ERROR "cmake/constant_store_probe.cpp did not compile:\n${compile_output}")
  endif()
  if(run_status_${result} EQUAL 0)
    set(${result} TRUE PARENT_SCOPE)
  else()
    set(${result} FALSE PARENT_SCOPE)
    string(JOIN " " flags ${DD_PROBE_FLAGS} ${extra_flags})
    string(STRIP "${run_output}" run_output)
    message(STATUS "constant store probe with ${flags}: ${run_output}")
  endif()
endfunction()
dd_probe_constant_stores(DD_CONSTANT_STORES_OK "")
if(NOT DD_CONSTANT_STORES_OK)
  dd_probe_constant_stores(DD_CONSTANT_STORES_OK_NO_SLP -fno-tree-slp-vectorize)
  if(NOT DD_CONSTANT_STORES_OK_NO_SLP)
    message(FATAL_ERROR "This compiler (${CMAKE_CXX_COMPILER_ID} ${CMAKE_CXX_COMPILER_VERSION}) "
                        "stores constant tables wrongly even with -fno-tree-slp-vectorize; "
                        "configure with -DDD_MARCH=x86-64-v3 (no AVX-512) or another compiler")
  endif()
  message(STATUS "${CMAKE_CXX_COMPILER_ID} ${CMAKE_CXX_COMPILER_VERSION} stores some constant "
                 "blocks wrongly with these flags (cmake/constant_store_probe.cpp): building "
                 "with -fno-tree-slp-vectorize")
  add_compile_options(-fno-tree-slp-vectorize)
endif()

add_subdirectory(core)
add_subdirectory(geometry)
add_subdirectory(nn)
add_subdirectory(dynamicdepth)
add_subdirectory(tools)

include(CTest)
if(BUILD_TESTING)
  add_subdirectory(tests)
endif()

find_package(benchmark QUIET)
if(benchmark_FOUND)
  add_subdirectory(bench)
endif()
