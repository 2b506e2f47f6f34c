#!/usr/bin/env bash
# Sets up the thesis firmware in the loop: installs the Debian packages it needs (as root,
# with apt-get, when they are missing) and builds firmware/d9 and its simavr harness into
# target/firmware/ (scripts/build-firmware.sh).
#
# Usage: bash scripts/firmware-setup.sh [--require]
#   --require  fail (exit 1) when the packages cannot be installed (CI);
#              without it, say so and exit 0: the thesis-firmware tests then skip.
set -euo pipefail
cd "$(dirname "$0")/.."

PACKAGES="gcc-avr avr-libc arduino-core-avr simavr libsimavr-dev"
require=0
[ "${1:-}" = "--require" ] && require=1

status=0
bash scripts/build-firmware.sh 2>/dev/null || status=$?
if [ $status -ne 0 ] && [ $status -ne 2 ]; then
    # Not a missing package (exit 2): a build error, shown in full.
    bash scripts/build-firmware.sh
fi
if [ $status -eq 2 ]; then
    if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" -eq 0 ]; then
        echo "installing the Debian packages of the thesis firmware: $PACKAGES"
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $PACKAGES >/dev/null
        bash scripts/build-firmware.sh
    elif [ $require -eq 1 ]; then
        echo "error: the thesis firmware needs the Debian packages $PACKAGES and this machine" \
             "cannot install them (no apt-get, or not root)" >&2
        exit 1
    else
        echo "note: the thesis firmware is not built (needs the Debian packages $PACKAGES:" \
             "sudo apt-get install -y $PACKAGES); its emulator tests will skip" >&2
        exit 0
    fi
fi
