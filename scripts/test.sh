#!/usr/bin/env bash
# The whole test suite: the Rust workspace and the Python package.
# Usage: bash scripts/test.sh
set -euo pipefail
cd "$(dirname "$0")/.."

echo "== the thesis firmware in the loop (Debian packages when root, then the build)"
bash scripts/firmware-setup.sh
if [ -x target/firmware/cable-d9-harness ] && [ -f target/firmware/d9.elf ]; then
    # Built: the emulator tests must run, not skip.
    export CABLE_TEST_THESIS=1
fi

echo "== the live view's browser: headless Chromium (a Debian package when root)"
view_flag=""
[ "${CABLE_TEST_VIEW:-}" = "1" ] && view_flag="--require"
bash scripts/view-setup.sh $view_flag
if [ -n "${CABLE_CHROMIUM:-}" ] || command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1; then
    # Installed: the view tests must run, not skip.
    export CABLE_TEST_VIEW=1
fi

echo "== Rust: cargo test --workspace"
cargo test --workspace --locked

echo "== Python: build the package into .venv and run pytest"
python3 -m venv .venv
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet "./crates/cable-py[test,plot,view]"
.venv/bin/python -m pytest -q crates/cable-py/tests
