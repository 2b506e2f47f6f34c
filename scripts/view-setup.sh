#!/usr/bin/env bash
# Sets up the tests of the live 3D view (python -m cable.view): headless Chromium from
# Debian (installed as root with apt-get when missing), which loads the page and takes
# screenshots. viser and websocket-client come from PyPI with the package's extras
# (pip install "./crates/cable-py[test,view]"), which scripts/test.sh installs.
#
# Usage: bash scripts/view-setup.sh [--require]
#   --require  fail (exit 1) when Chromium cannot be installed (CI);
#              without it, say so and exit 0: the view tests then skip.
# Exit 0 with Chromium on PATH (or $CABLE_CHROMIUM) once done.
set -euo pipefail

PACKAGES="chromium"
require=0
[ "${1:-}" = "--require" ] && require=1

have() {
    if [ -n "${CABLE_CHROMIUM:-}" ]; then [ -x "$CABLE_CHROMIUM" ]; else
        command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1; fi
}

if have; then
    exit 0
fi
if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" -eq 0 ]; then
    echo "installing headless Chromium for the view tests: $PACKAGES"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $PACKAGES >/dev/null
    have
elif [ $require -eq 1 ]; then
    echo "error: the view tests need the Debian package $PACKAGES and this machine cannot install it" \
         "(no apt-get, or not root)" >&2
    exit 1
else
    echo "note: Chromium is not installed (sudo apt-get install -y $PACKAGES); the view tests will skip" >&2
fi
