#!/usr/bin/env bash
# The project's one entry point on a fresh Debian bookworm machine (run as root, or with sudo available).
#   tools/run.sh demo        the main job: render, train, evaluate, fit KITTI (outputs/demo/)
#   tools/run.sh test        install what is missing, build, run every fast test (ends with ctest's summary)
#   tools/run.sh test-slow   the tests labelled "slow"
#   tools/run.sh test-portable  the fast tests on a build for CPUs without AVX-512 (x86-64-v3:
#                            AVX2 + FMA), in build-x86-64-v3: the kernels' portable path
#   tools/run.sh test-sanitize  the fast tests on a build with AddressSanitizer and
#                            UndefinedBehaviorSanitizer (build-sanitize): any report fails the test
#   tools/run.sh bench       Google Benchmark programs + the same work in PyTorch, ratio table
#   tools/run.sh build       install + configure + build only
#   tools/run.sh deps        install the Debian packages only
# Environment: BUILD_DIR (default build), JOBS (default: number of cores), DD_MARCH (a -march=
# target instead of this machine's CPU, e.g. x86-64-v3; default native).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
BUILD_DIR=${BUILD_DIR:-$ROOT/build}
JOBS=${JOBS:-$(nproc)}
EXTRA_CMAKE_ARGS=()
# Passive OpenMP waiting: spinning threads steal the second core from the data loader and from
# other processes (a training step measured 3x slower under load with the default). bench leaves
# the default so that both engines are timed as they ship.
[ "${1:-}" = bench ] || export OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-passive}

# What building and testing needs, by Debian package name.
BUILD_PACKAGES=(g++ cmake make libeigen3-dev catch2 nlohmann-json3-dev libstb-dev libcli11-dev
  libbenchmark-dev libopencv-core-dev libopencv-imgproc-dev libopencv-imgcodecs-dev
  libopencv-videoio-dev)
# What the PyTorch comparison needs (bench only): torch, torchvision (the network rows build their
# reference ResNet18 from it, tests/reference/nn_reference.py), and OpenBLAS so torch's BLAS is not
# the slow reference one (see ENGINE.md).
TORCH_PACKAGES=(python3-torch python3-torchvision libopenblas0-openmp)

ensure_packages() {
  local missing=()
  for p in "$@"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  [ ${#missing[@]} -eq 0 ] && return 0
  echo "run.sh: installing ${missing[*]}"
  local sudo=""
  [ "$(id -u)" -ne 0 ] && sudo="sudo"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
}

# Arguments go to `cmake --build` (e.g. --target ddepth); without them everything is built.
# DD_WERROR=ON (set by the test commands) makes a compiler warning fail the build, so that CI
# keeps the code warning-free under -Wall -Wextra. Unset, the build folder's setting is kept
# (changing it would rebuild everything).
configure_and_build() {
  ensure_packages "${BUILD_PACKAGES[@]}"
  local werror=()
  [ -n "${DD_WERROR:-}" ] && werror=(-DDD_WERROR="$DD_WERROR")
  cmake -S "$ROOT" -B "$BUILD_DIR" -DCMAKE_BUILD_TYPE="${BUILD_TYPE:-Release}" \
    -DDD_MARCH="${DD_MARCH:-}" "${werror[@]}" "${EXTRA_CMAKE_ARGS[@]}" >/dev/null
  cmake --build "$BUILD_DIR" -j "$JOBS" "$@"
}

cmd=${1:-help}
shift || true
case "$cmd" in
  deps) ensure_packages "${BUILD_PACKAGES[@]}" ;;
  build) configure_and_build ;;
  test)
    DD_WERROR=ON
    configure_and_build
    cd "$BUILD_DIR" && ctest --output-on-failure --no-label-summary -j "$JOBS" -LE slow "$@"
    ;;
  test-slow)
    configure_and_build
    cd "$BUILD_DIR" && ctest --output-on-failure --no-label-summary -L slow "$@"
    ;;
  test-portable)
    DD_WERROR=ON
    DD_MARCH=x86-64-v3
    BUILD_DIR=${PORTABLE_BUILD_DIR:-$ROOT/build-x86-64-v3}
    configure_and_build
    cd "$BUILD_DIR" && ctest --output-on-failure --no-label-summary -j "$JOBS" -LE slow "$@"
    ;;
  test-sanitize)
    # -O2 with the checks compiled in: what an optimised build does to the code is what they see.
    # AddressSanitizer (leaks included) fails a program at its first report by default;
    # halt_on_error does the same for undefined behaviour, so a test that hits either fails.
    DD_WERROR=ON
    BUILD_TYPE=RelWithDebInfo
    BUILD_DIR=${SANITIZE_BUILD_DIR:-$ROOT/build-sanitize}
    sanitize="-fsanitize=address,undefined -fno-omit-frame-pointer"
    EXTRA_CMAKE_ARGS=(-DCMAKE_CXX_FLAGS="$sanitize" -DCMAKE_EXE_LINKER_FLAGS="$sanitize")
    configure_and_build
    export UBSAN_OPTIONS=${UBSAN_OPTIONS:-halt_on_error=1:print_stacktrace=1}
    cd "$BUILD_DIR" && ctest --output-on-failure --no-label-summary -j "$JOBS" -LE slow "$@"
    ;;
  bench)
    configure_and_build
    ensure_packages "${TORCH_PACKAGES[@]}"
    /usr/bin/python3 "$ROOT/bench/compare_torch.py" --build "$BUILD_DIR" "$@"
    ;;
  demo)
    # The main job (tools/cmd_demo.cpp): render the synthetic street, train, evaluate, fit the real
    # KITTI frames, write outputs/demo/. A rerun reuses the data and resumes an unfinished training.
    # Only the program is built: the tests and benchmarks would take minutes of the demo's 30.
    # --started-at: the demo judges the 30-minute target from here, install and build included.
    started=$(date +%s.%N)
    configure_and_build --target ddepth
    "$BUILD_DIR/tools/ddepth" demo --started-at "$started" "$@"
    ;;
  *)
    sed -n '2,14p' "$0"
    exit 2
    ;;
esac
