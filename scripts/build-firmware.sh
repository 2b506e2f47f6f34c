#!/usr/bin/env bash
# Builds the thesis firmware (firmware/d9: our D.9-compatible sketch for the Arduino Uno),
# our own firmware (firmware/cable-fw) and their simavr harness into target/firmware/,
# where `cable-cli sim --firmware thesis` looks for them (CABLE_D9_HARNESS and CABLE_D9_FIRMWARE override the paths).
#
# Needs the Debian packages gcc-avr avr-libc arduino-core-avr simavr libsimavr-dev
# (`.ci/run` installs them); without them it says which are missing and exits 2.
set -euo pipefail
cd "$(dirname "$0")/.."

PACKAGES="gcc-avr avr-libc arduino-core-avr simavr libsimavr-dev"
missing=()
command -v avr-gcc >/dev/null || missing+=(gcc-avr)
command -v avr-g++ >/dev/null || missing+=(gcc-avr)
[ -f /usr/lib/avr/include/avr/io.h ] || missing+=(avr-libc)
[ -d /usr/share/arduino/hardware/arduino/avr/cores/arduino ] || missing+=(arduino-core-avr)
[ -f /usr/include/simavr/sim_avr.h ] || missing+=(libsimavr-dev)
command -v cc >/dev/null || missing+=(gcc)
if [ ${#missing[@]} -gt 0 ]; then
    echo "error: the thesis firmware needs the Debian packages $PACKAGES;" \
         "missing here: $(printf '%s\n' "${missing[@]}" | sort -u | tr '\n' ' ')" \
         "(sudo apt-get install -y $PACKAGES)" >&2
    exit 2
fi
make -s -C firmware BUILD="$PWD/target/firmware"
echo "built target/firmware/d9.elf, target/firmware/cable-fw.elf and target/firmware/cable-d9-harness"
