#!/usr/bin/env bash
# How long `tools/run.sh deps` takes on a fresh machine: a bare Debian bookworm root is made with
# debootstrap, given only what a new machine of this kind already has (g++, cmake, make, Google
# Benchmark), and the project's own install step is timed inside it with chroot.
#   tools/fresh_install_time.sh [DIR]     (root, network to deb.debian.org; DIR default /tmp/dd_fresh_root)
# The root is removed at the end. It measures the download and unpacking of the packages the build
# lacks, which is what a fresh machine adds to the demo's time (README, "The demo").
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT_DIR=${1:-/tmp/dd_fresh_root}
MIRROR=http://deb.debian.org/debian
[ "$(id -u)" -eq 0 ] || { echo "fresh_install_time.sh: needs root (debootstrap, chroot)" >&2; exit 1; }
[ -e "$ROOT_DIR" ] && { echo "fresh_install_time.sh: $ROOT_DIR exists; give a new folder" >&2; exit 1; }
command -v debootstrap >/dev/null ||
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends debootstrap >/dev/null

cleanup() {
  # Never delete through a mounted /proc: leave the folder if the unmount fails.
  if mountpoint -q "$ROOT_DIR/proc" && ! umount "$ROOT_DIR/proc"; then
    echo "fresh_install_time.sh: could not unmount $ROOT_DIR/proc; $ROOT_DIR is left" >&2
    return
  fi
  rm -rf "$ROOT_DIR"
}
trap cleanup EXIT

echo "fresh_install_time.sh: debootstrap into $ROOT_DIR"
debootstrap --variant=minbase bookworm "$ROOT_DIR" "$MIRROR" >/dev/null
# The host's sources (the same mirror and suites) and name resolution.
cp /etc/apt/sources.list.d/*.sources "$ROOT_DIR/etc/apt/sources.list.d/" 2>/dev/null || true
cp /etc/resolv.conf "$ROOT_DIR/etc/"
mount -t proc proc "$ROOT_DIR/proc"
# What a new machine of this kind has before the project installs anything (the env skill's list,
# restricted to what the build's packages could share).
chroot "$ROOT_DIR" bash -c 'apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install \
  -y -qq --no-install-recommends g++ cmake make libbenchmark-dev >/dev/null'
mkdir -p "$ROOT_DIR/repo/tools"
cp tools/run.sh "$ROOT_DIR/repo/tools/"
start=$(date +%s.%N)
# apt's "Can not write log (Is /dev/pts mounted?)" is about its own log file, not the install.
if ! chroot "$ROOT_DIR" bash -c 'cd /repo && tools/run.sh deps' >"$ROOT_DIR/deps.log" 2>&1; then
  cat "$ROOT_DIR/deps.log" >&2
  echo "fresh_install_time.sh: tools/run.sh deps failed in the fresh root" >&2
  exit 1
fi
end=$(date +%s.%N)
grep -v "Can not write log" "$ROOT_DIR/deps.log" || true
awk -v a="$start" -v b="$end" \
  'BEGIN { printf "fresh_install_time.sh: tools/run.sh deps took %.1f s on a fresh bookworm root\n", b - a }'
