#!/usr/bin/env bash
# The main job: a demo on built-in simulated boards, then the thesis reproduction from
# the shipped data. No hardware needed.
# Usage: bash scripts/run.sh
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked -p cable-cli
./target/release/cable-cli demo
./target/release/cable-cli reproduce
