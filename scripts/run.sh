#!/usr/bin/env bash
# The main job: a demo on built-in simulated boards, the thesis reproduction from the
# shipped data, then calibration beyond the thesis (every model family cross-validated
# on Appendices A and B, the best written). No hardware needed.
# Usage: bash scripts/run.sh
#   CABLE_CLI  a cable-cli binary already built to run instead (CI gives the one
#              scripts/test.sh built: the test profile, optimised as well); without it
#              the release build.
set -euo pipefail
cd "$(dirname "$0")/.."
cli=${CABLE_CLI:-}
if [ -z "$cli" ]; then
    cargo build --release --locked -p cable-cli
    cli=./target/release/cable-cli
fi
"$cli" demo
"$cli" reproduce
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
"$cli" fit data/appendix_a_distal.csv --length 0.34 --tendon-radius 0.00213 \
    --name distal --model auto --no-loo --out "$out/distal.json"
"$cli" fit data/appendix_b_middle.csv --length 0.45 --tendon-radius 0.00213 \
    --name middle --thesis-rows --model auto --no-loo --out "$out/middle.json"
