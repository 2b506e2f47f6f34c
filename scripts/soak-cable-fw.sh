#!/usr/bin/env bash
# The soak of issue 15: our firmware (firmware/cable-fw) in the simavr harness with its
# coasting tendon plant, and the thesis firmware (D.9) on the same targets beside it.
#
# Usage: bash scripts/soak-cable-fw.sh [TARGETS] [D9_TARGETS] [LIMIT]
#   TARGETS     random targets for cable-fw (default 1000; CI runs fewer; 0 skips it)
#   D9_TARGETS  how many of the same targets D.9 gets (default 20: a D.9 goto takes
#               10 s or more of 200 ms pulses; 0 skips it)
#   LIMIT       targets in [-LIMIT, LIMIT] counts on every tendon (default 100)
#
# cable-fw: examples/cable_fw_soak.rs (exactness against the target and the plant's true
# travel, 100-count move times, then the faults: stall, host silent mid-move, line noise
# at 1e-3 per byte, reset mid-move). D.9: `cable-cli sim --firmware thesis` and
# `cable-cli goto --port` per target, the error taken from the harness's true travel.
# Needs the Debian packages of scripts/build-firmware.sh. One emulated Uno at a time.
set -euo pipefail
cd "$(dirname "$0")/.."
N=${1:-1000}
D9_N=${2:-20}
LIMIT=${3:-100}

bash scripts/build-firmware.sh >/dev/null
# The test profile (optimised, debug assertions on) of the whole workspace, as
# scripts/test.sh builds it: after that nothing is compiled again.
cargo build -q --locked --workspace --profile test --example cable_fw_soak --bin cable-cli
SOAK=target/debug/examples/cable_fw_soak
CLI=target/debug/cable-cli
WORK=$(mktemp -d)
trap 'kill "${SIM_PID:-}" 2>/dev/null || true; rm -rf "$WORK"' EXIT

if [ "$N" -gt 0 ]; then
    echo "== cable-fw: $N random targets in [-$LIMIT, $LIMIT]"
    "$SOAK" --targets "$N" --limit "$LIMIT"
fi

[ "$D9_N" -gt 0 ] || exit 0
echo "== D.9 (the thesis firmware in the emulator): the first $D9_N of the same targets"
"$SOAK" --print-targets --targets "$D9_N" --limit "$LIMIT" >"$WORK/targets.txt"
export CABLE_STATE_DIR="$WORK/state"
# The emulated Uno runs slower than real time on a loaded machine.
export CABLE_SILENCE_TIMEOUT_S=5
"$CLI" sim --firmware thesis --truth "$WORK/truth" >"$WORK/sim.out" 2>"$WORK/sim.err" &
SIM_PID=$!
for _ in $(seq 50); do
    grep -q '^board 0 ' "$WORK/sim.out" 2>/dev/null && break
    sleep 0.2
done
PORT=$(awk '/^board 0 /{print $3}' "$WORK/sim.out")
[ -n "$PORT" ] || { echo "error: cable-cli sim --firmware thesis printed no port" >&2; cat "$WORK/sim.err" >&2; exit 1; }
: >"$WORK/d9.jsonl"
while IFS= read -r target; do
    start=$(date +%s.%N)
    # No time limit that a slow emulator could hit first: the error is the move size's.
    out=$("$CLI" goto --port "$PORT" --target "$target" --timeout 600 --format json 2>/dev/null || true)
    end=$(date +%s.%N)
    sleep 0.3 # the truth file is rewritten every 20 ms of board time
    truth=$(cat "$WORK/truth/board0.txt")
    echo "{\"target\":\"$target\",\"seconds\":$(echo "$end - $start" | bc),\"truth\":\"$truth\",\"goto\":${out:-null}}" >>"$WORK/d9.jsonl"
done <"$WORK/targets.txt"
python3 - "$WORK/d9.jsonl" <<'EOF'
import json, statistics, sys
errs, host_errs, secs, per_count, reached, kinds = [], [], [], [], 0, {}
prev = [0, 0, 0]
for line in open(sys.argv[1]):
    r = json.loads(line)
    target = [int(x) for x in r["target"].split(",")]
    t = [int(x) for x in r["truth"].split()]
    true_pos = [t[i] - t[4 + i] for i in range(3)]  # net edges since the last '7'
    errs += [abs(true_pos[i] - target[i]) for i in range(3)]
    g = r["goto"] or {}
    if g.get("position"):
        host_errs += [abs(g["position"][i] - true_pos[i]) for i in range(3)]
    reached += bool(g.get("reached"))
    kind = (g.get("outcome") or {}).get("kind", "no output")
    kinds[kind] = kinds.get(kind, 0) + 1
    print(f"D.9 target {target}: true {true_pos}, host {g.get('position')}, {kind}, "
          f"{r['seconds']:.1f} s", file=sys.stderr)
    secs.append(r["seconds"])
    dist = max(abs(target[i] - prev[i]) for i in range(3))
    if dist >= 20:
        per_count.append(r["seconds"] / dist * 1000)
    prev = true_pos
n = len(secs)
errs.sort()
print(f"D.9: {n} targets: counts off target (true travel) median {statistics.median(errs)}, "
      f"95th percentile {errs[int(0.95 * (len(errs) - 1))]}, worst {errs[-1]}; "
      f"'reached' (within its tolerance) {reached}/{n}; the host's position vs the true one, "
      f"worst {max(host_errs) if host_errs else 'n/a'}; goto median {statistics.median(secs):.1f} s wall, "
      f"{statistics.median(per_count) if per_count else float('nan'):.0f} ms per count of the longest distance; "
      f"outcomes {kinds}")
EOF
