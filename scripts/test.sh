#!/usr/bin/env bash
# The whole test suite on a fresh machine: installs what the tests need, then checks
# formatting, lints and runs every test. Run as root (or with sudo available) on Debian.
set -euo pipefail
cd "$(dirname "$0")/.."

need_apt=()
command -v cc >/dev/null 2>&1 || need_apt+=(gcc)
# Lavapipe, Mesa's software Vulkan driver: the GPU tests run on it where no GPU exists
# (and fail, not skip, in CI when no adapter is found).
ls /usr/share/vulkan/icd.d/lvp_icd*.json >/dev/null 2>&1 || need_apt+=(mesa-vulkan-drivers)
if [ ${#need_apt[@]} -gt 0 ]; then
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -q
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q "${need_apt[@]}"
fi

cargo fmt --all -- --check
cargo clippy --all-targets -- -D warnings
cargo test --all-targets
