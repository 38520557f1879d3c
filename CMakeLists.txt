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
if(DD_MARCH)
  add_compile_options(-march=${DD_MARCH})
elseif(DD_NATIVE)
  add_compile_options(-march=native)
endif()
add_compile_options($<$<CONFIG:Release>:-O3>)
# No errno from the maths functions (we never read it): without this GCC keeps every std::sqrt in
# a loop scalar, for the errno of a negative argument, and Adam's update took five times as long
# (docs/BENCHMARKS.md section 5). Results are the same: sqrt is correctly rounded either way.
add_compile_options(-fno-math-errno)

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
