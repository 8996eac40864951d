#!/usr/bin/env bash
# Install what avs needs on Debian 12, idempotently and quietly: OpenCV 4.6 with
# contrib (aruco, ximgproc), clang/libclang for the opencv crate's binding generator,
# Xvfb and xdotool for the window tests (a virtual display, clicks and keys), ViSP's
# sample images (real photographs the tests read), and Slurm with munge (the study's job
# arrays are tested on a single-node cluster: scripts/slurm/). Packages already present
# are not touched.
set -euo pipefail
packages=(libopencv-dev clang libclang-dev xvfb xdotool visp-images-data slurmctld slurmd slurm-client munge)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "setup: installing ${missing[*]} (about a minute)" >&2
  sudo=""
  [ "$(id -u)" -eq 0 ] || sudo="sudo"
  log=$(mktemp)
  if ! { $sudo apt-get update -qq && DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq \
      --no-install-recommends "${missing[@]}"; } >"$log" 2>&1; then
    cat "$log" >&2
    echo "setup: apt-get failed (see above)" >&2
    exit 1
  fi
  rm -f "$log"
fi
command -v cargo >/dev/null || { echo "setup: cargo not found; install Rust (rustup) first" >&2; exit 1; }
rustup component list --installed 2>/dev/null | grep -q clippy || rustup component add clippy rustfmt >/dev/null 2>&1 || true
# Every crate of Cargo.lock, for every platform: the architecture test reads the resolved
# graph with `cargo metadata --offline`, which a build alone (this platform's crates) does
# not make possible on a fresh machine. Quiet when all are there already.
cargo fetch --locked --quiet --manifest-path "$(dirname "$0")/../Cargo.toml"
