#!/usr/bin/env bash
# Builds the C++ configurations named on the command line into build/<name>:
#   release  optimised SDK + firmware + benchmarks (what the demo runs)
#   check    tests under AddressSanitizer + UBSan, warnings as errors
#   fuzz     libFuzzer target of the wire codec (clang), run by the check build's ctest
#   aarch64  the Pi's patterntrackd: cross-built, dynamically linked against the vendored
#            libcamera 0.7 (scripts/libcamera.sh aarch64; the Pi brings the same library)
#   aarch64-sim  static aarch64 patterntrackd without camera (file/sim sources, qemu tests)
#   camera   this machine's patterntrackd against the vendored libcamera and its virtual
#            camera (scripts/libcamera.sh x86_64), for the libcamera source's tests
# aarch64 and camera are skipped with a message where ../shared/vendor is absent.
set -euo pipefail
cd "$(dirname "$0")/.."
jobs=$(nproc)
configure() { # name, cmake args...
  local dir=build/$1; shift
  cmake -S . -B "$dir" -G Ninja -DPT_WERROR=ON "$@" >"build/.configure-$(basename "$dir").log" ||
    { cat "build/.configure-$(basename "$dir").log"; exit 1; }
  cmake --build "$dir" -j "$jobs"
}
# Sets prefix to the cached libcamera of an architecture (built when missing);
# false after a message where the vendored tarball is absent; exits on a failed build.
libcamera_prefix() {
  local rc=0
  prefix=$(scripts/libcamera.sh "$1") || rc=$?
  case $rc in
    0) return 0 ;;
    3) echo "build.sh: $config skipped (no vendored libcamera); aarch64-sim still builds" >&2
       return 1 ;;
    *) exit $rc ;;
  esac
}
mkdir -p build
for config in "${@:-release}"; do
  case "$config" in
    release) configure release -DCMAKE_BUILD_TYPE=Release -DPT_BUILD_BENCH=ON ;;
    check) configure check -DCMAKE_BUILD_TYPE=RelWithDebInfo -DPT_BUILD_TESTS=ON -DPT_SANITIZE=ON ;;
    fuzz) # clang libFuzzer build of the wire codec only (the check build's ctest runs it)
      CXX=clang++ cmake -S . -B build/fuzz -G Ninja -DPT_WERROR=ON -DCMAKE_BUILD_TYPE=RelWithDebInfo \
        -DPT_BUILD_FIRMWARE=OFF -DPT_BUILD_FUZZ=ON -DPT_SANITIZE=ON >build/.configure-fuzz.log ||
        { cat build/.configure-fuzz.log; exit 1; }
      cmake --build build/fuzz -j "$jobs" --target fuzz_wire ;;
    aarch64) # the camera daemon for the Pi Zero 2 W
      if libcamera_prefix aarch64; then
        cmake -S . -B build/aarch64 -G Ninja -DPT_WERROR=ON -DCMAKE_BUILD_TYPE=Release \
          -DCMAKE_TOOLCHAIN_FILE=cmake/toolchain-aarch64.cmake -DPT_WITH_LIBCAMERA=ON \
          -DPT_LIBCAMERA_PREFIX="$prefix" -DCMAKE_SKIP_RPATH=ON \
          >build/.configure-aarch64.log || { cat build/.configure-aarch64.log; exit 1; }
        cmake --build build/aarch64 -j "$jobs" --target patterntrackd
      fi ;;
    aarch64-sim) # static aarch64 patterntrackd, file and sim sources only
      cmake -S . -B build/aarch64-sim -G Ninja -DPT_WERROR=ON -DCMAKE_BUILD_TYPE=Release \
        -DCMAKE_TOOLCHAIN_FILE=cmake/toolchain-aarch64.cmake -DPT_FIRMWARE_STATIC=ON \
        -DPT_WITH_LIBCAMERA=OFF -DPT_WITH_GPIOD=OFF \
        >build/.configure-aarch64-sim.log || { cat build/.configure-aarch64-sim.log; exit 1; }
      cmake --build build/aarch64-sim -j "$jobs" --target patterntrackd ;;
    camera) # native patterntrackd against the vendored libcamera (virtual camera tests)
      if libcamera_prefix x86_64; then
        cmake -S . -B build/camera -G Ninja -DPT_WERROR=ON -DCMAKE_BUILD_TYPE=RelWithDebInfo \
          -DPT_WITH_LIBCAMERA=ON -DPT_LIBCAMERA_PREFIX="$prefix" \
          >build/.configure-camera.log || { cat build/.configure-camera.log; exit 1; }
        cmake --build build/camera -j "$jobs" --target patterntrackd
      fi ;;
    *) echo "build.sh: unknown configuration '$config'" >&2; exit 2 ;;
  esac
done
