#!/usr/bin/env bash
# Builds the vendored libcamera (../shared/vendor/libcamera-*.tar.gz) for one
# architecture into a prefix cached outside the work tree and prints that
# prefix on stdout:
#   scripts/libcamera.sh x86_64   this machine, `virtual` pipeline (the tests' camera)
#   scripts/libcamera.sh aarch64  the Pi Zero 2 W, rpi/vc4 pipeline (what patterntrackd
#                                 links against; the Pi brings the same libcamera 0.7)
# Only the library is built: no IPA modules, cam/qcam, gstreamer, V4L2 compat,
# Python bindings, docs or tests. The prefix is
#   ${XDG_CACHE_HOME:-$HOME/.cache}/patterntrack/libcamera-<version>-<arch>
# and is rebuilt only when the tarball's SHA-256, the options or the cross file
# change (its .pt-build-key holds them). Exit 3 with a message on stderr when no
# vendored tarball is there (a clone without ../shared/vendor).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
arch=${1:-}
vendor=${PT_VENDOR_DIR:-$root/../shared/vendor}
tarball=$(ls "$vendor"/libcamera-*.tar.gz 2>/dev/null | head -n 1 || true)
if [ -z "$tarball" ]; then
  echo "libcamera.sh: no vendored libcamera in $vendor (libcamera-*.tar.gz): skipped" >&2
  exit 3
fi
version=$(basename "$tarball" .tar.gz)
version=${version#libcamera-}
version=${version%%+*}

options=(
  -Dbuildtype=release -Dwrap_mode=nodownload -Dlibdir=lib
  -Dwerror=false # GCC 12 -Wrestrict false positive in libcamera's src/apps/common
  -Dcam=disabled -Dqcam=disabled -Dlc-compliance=disabled -Dgstreamer=disabled
  -Dv4l2=disabled -Dpycamera=disabled -Ddocumentation=disabled -Dtest=false
  -Dandroid=disabled -Dtracing=disabled -Dudev=disabled -Dlibdw=disabled
  -Dlibunwind=disabled -Dsoftisp-gpu=disabled -Drpi-awb-nn=disabled -Dipas=
)
cross=()
extra=() # files installed into the prefix after the build
case "$arch" in
  x86_64)
    options+=(-Dpipelines=virtual)
    extra=("$root/cmake/libcamera-virtual.yaml")
    ;;
  aarch64)
    options+=(-Dpipelines=rpi/vc4)
    cross=(--cross-file "$root/cmake/meson-cross-aarch64.ini")
    ;;
  *) echo "usage: scripts/libcamera.sh x86_64|aarch64" >&2; exit 2 ;;
esac

cache=${XDG_CACHE_HOME:-$HOME/.cache}/patterntrack
prefix=$cache/libcamera-$version-$arch
key=$(
  sha256sum "$tarball" | cut -d' ' -f1
  printf '%s\n' "${options[@]}"
  for f in "${cross[@]:1}" "${extra[@]}"; do sha256sum <"$f" | cut -d' ' -f1; done
)
mkdir -p "$cache"
exec 9>"$cache/.libcamera-$arch.lock"
flock 9 # one build per architecture at a time (parallel tests, several clones)
if [ -f "$prefix/.pt-build-key" ] && [ "$(cat "$prefix/.pt-build-key")" = "$key" ]; then
  echo "$prefix"
  exit 0
fi

# meson, ninja and the code generators' Python modules (jinja2, ply, yaml) come
# from the project's virtual environment (pyproject.toml, scripts/setup.sh).
export PATH="$root/.venv/bin:$PATH"
for tool in meson ninja; do
  command -v "$tool" >/dev/null || { echo "libcamera.sh: $tool missing: run scripts/setup.sh" >&2; exit 1; }
done
work=$(mktemp -d "$cache/.libcamera-$arch.XXXXXX")
trap 'rm -rf "$work"' EXIT
log=$cache/libcamera-$version-$arch.log
echo "libcamera.sh: building libcamera $version for $arch into $prefix (log: $log)" >&2
start=$(date +%s)
tar -xzf "$tarball" -C "$work"
src=$(find "$work" -mindepth 1 -maxdepth 1 -type d | head -n 1)
rm -rf "$prefix"
if ! {
  meson setup "$work/build" "$src" --prefix "$prefix" "${cross[@]}" "${options[@]}" &&
    ninja -C "$work/build" -j "$(nproc)" &&
    meson install -C "$work/build" --no-rebuild
} >"$log" 2>&1; then
  tail -n 30 "$log" >&2
  echo "libcamera.sh: build failed (log: $log)" >&2
  exit 1
fi
if [ "$arch" = x86_64 ]; then # the virtual pipeline reads only this file name
  install -m 644 "${extra[0]}" "$prefix/share/libcamera/pipeline/virtual/virtual.yaml"
fi
printf '%s\n' "$key" >"$prefix/.pt-build-key"
echo "libcamera.sh: built in $(($(date +%s) - start)) s" >&2
echo "$prefix"
