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
# Xvfb: the viewer's smoke test opens a real window on a virtual X server.
command -v Xvfb >/dev/null 2>&1 || need_apt+=(xvfb)
# Python 3 with venv: the Python bindings' tests (pytest in a virtual environment).
command -v python3 >/dev/null 2>&1 || need_apt+=(python3)
python3 -c "import venv, ensurepip" >/dev/null 2>&1 || need_apt+=(python3-venv)
if [ ${#need_apt[@]} -gt 0 ]; then
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -q
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q "${need_apt[@]}"
fi

cargo fmt --all -- --check
cargo clippy --workspace --all-targets -- -D warnings
# The criterion benches once each in test mode (a smoke test that they still run).
cargo test --benches
# Every unit and integration test; the closing line sums them up.
# Tests that skip a part (no GPU adapter, no Xvfb, outside CI) record themselves there.
skipped_list=target/tmp/skipped.txt
rm -f "$skipped_list"
log=$(mktemp)
set +e
cargo test --lib --bins --tests --no-fail-fast 2>&1 | tee "$log"
status=${PIPESTATUS[0]}
# The embedding example (examples/embed.rs): opens the default scene through the front
# door, steps it, reads a force and sets a tool pose; it fails if the force does not grow.
cargo run --profile test --example embed 2>&1 | tee -a "$log"
[ "${PIPESTATUS[0]}" -eq 0 ] || status=1
set -e
skipped=0
[ -f "$skipped_list" ] && skipped=$(sort -u "$skipped_list" | wc -l)
# The Python bindings: `pip install ./python` (maturin builds the extension in this
# workspace's target directory) into a virtual environment, then pytest. They compare
# against the binary cargo just built. Here the extension is built in the dev profile
# (MATURIN_PEP517_ARGS), whose dependencies are the test build's, already compiled,
# instead of compiling the tree again in release (not `--profile test`: cargo builds a
# library in that profile as a test executable, which Python cannot load); a user's
# `pip install ./python` builds release.
set +e
venv=target/python-venv
{ [ -x "$venv/bin/python" ] || python3 -m venv "$venv"; } &&
  MATURIN_PEP517_ARGS="--profile dev" \
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check ./python pytest &&
  RHEOTOUCH_BIN="$PWD/target/debug/rheotouch" "$venv/bin/python" -m pytest python/tests -q 2>&1 | tee -a "$log"
py_status=${PIPESTATUS[0]}
set -e
[ "$py_status" -eq 0 ] || status=1
awk -v s="$skipped" '/^test result:/ { for (i = 1; i <= NF; i++) { if ($i ~ /^passed/) p += $(i-1); if ($i ~ /^failed/) f += $(i-1) } }
     /^[0-9]+ (passed|failed|errors?)/ { for (i = 1; i <= NF; i++) { if ($i ~ /^passed/) p += $(i-1); if ($i ~ /^(failed|error)/) f += $(i-1) } }
     END { printf "tests: %d passed, %d failed, %d skipped\n", p - s, f, s }' "$log"
rm -f "$log"
exit "$status"
