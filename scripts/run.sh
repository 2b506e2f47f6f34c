#!/usr/bin/env bash
# The main job: a demo on built-in simulated boards, the thesis reproduction from the
# shipped data, then calibration beyond the thesis (every model family cross-validated
# on Appendices A and B, the best written). No hardware needed.
# Usage: bash scripts/run.sh
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked -p cable-cli
./target/release/cable-cli demo
./target/release/cable-cli reproduce
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
./target/release/cable-cli fit data/appendix_a_distal.csv --length 0.34 --tendon-radius 0.00213 \
    --name distal --model auto --no-loo --out "$out/distal.json"
./target/release/cable-cli fit data/appendix_b_middle.csv --length 0.45 --tendon-radius 0.00213 \
    --name middle --thesis-rows --model auto --no-loo --out "$out/middle.json"
