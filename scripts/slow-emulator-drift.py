#!/usr/bin/env python3
"""The thesis firmware in simavr, slowed below real time, against separate `cable-cli send`
invocations with reversals: after each, the position the session saved against the
harness's truth (the net pulses since the last '7'), and the drift between them.

An emulated Uno falls behind real time on a loaded machine (the harness paces emulated
time to the wall clock only by sleeping when it is ahead; this one runs at about half of
real time flat out, less when it shares a core). This script slows it on purpose without
burning CPU: it stops and continues the harness process (SIGSTOP, SIGCONT) so that it runs
RUN_FRACTION of every 50 ms. With a reversal allowed after 10 quiet lines (before
REVERSAL_SETTLE_LINES became 18), `zaza` at 0.3 drifted 2 counts in 3 of 24 invocations
(two runs); with 18, none in 24.

Usage: python3 scripts/slow-emulator-drift.py [RUN_FRACTION] [INVOCATIONS] [reset|noreset]
  (defaults 0.3, 12, reset). Needs `bash scripts/build-firmware.sh` (or CABLE_D9_HARNESS
  and CABLE_D9_FIRMWARE) and a built cable-cli (CABLE_CLI, default target/debug/cable-cli).
  Exit status 1 when any invocation drifted. Each invocation's warnings are printed
  under it (a settle that timed out names the board, and the next invocation notes
  that the saved session was written while it moved); CABLE_SETTLE_TIMEOUT_S sets the
  commands' --settle-timeout.
"""
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLI = os.environ.get("CABLE_CLI", os.path.join(ROOT, "target/debug/cable-cli"))
COMMANDS = ["zzzaaa", "aazz", "xxxccc", "zaza", "ddcc", "zzz", "aaa", "sdsd"]
PERIOD_S = 0.05


def main():
    run_fraction = float(sys.argv[1]) if len(sys.argv) > 1 else 0.3
    invocations = int(sys.argv[2]) if len(sys.argv) > 2 else 12
    reset = (sys.argv[3] if len(sys.argv) > 3 else "reset") == "reset"
    work = tempfile.mkdtemp(prefix="cable-slow-emulator-")
    env = dict(os.environ, CABLE_STATE_DIR=os.path.join(work, "state"), CABLE_SILENCE_TIMEOUT_S="10")
    args = [CLI, "sim", "--firmware", "thesis", "--truth", os.path.join(work, "truth")]
    sim = subprocess.Popen(args + ([] if reset else ["--no-reset-on-open"]), env=env,
                           stdout=subprocess.PIPE, text=True)
    done = threading.Event()
    try:
        port = sim.stdout.readline().split()[2]
        time.sleep(0.5)
        harness = int(subprocess.check_output(["pgrep", "-P", str(sim.pid)]).split()[0])

        def duty():
            while not done.is_set():
                if run_fraction < 1:
                    os.kill(harness, signal.SIGSTOP)
                    time.sleep(PERIOD_S * (1 - run_fraction))
                    os.kill(harness, signal.SIGCONT)
                time.sleep(PERIOD_S * run_fraction)
            os.kill(harness, signal.SIGCONT)

        threading.Thread(target=duty, daemon=True).start()
        truth_file = os.path.join(work, "truth", "board0.txt")
        state_dir = os.path.join(work, "state")
        worst = 0
        for k in range(invocations):
            command = COMMANDS[k % len(COMMANDS)]
            t0 = time.time()
            r = subprocess.run([CLI, "send", "--port", port, command], env=env, capture_output=True, text=True)
            wall = time.time() - t0
            truth = at_rest(truth_file)
            saved = json.load(open(os.path.join(state_dir, os.listdir(state_dir)[0])))["position"]
            since_zero = [truth[i] - truth[4 + i] for i in range(3)]
            drift = sum(abs(saved[i] - since_zero[i]) for i in range(3))
            worst = max(worst, drift)
            print(f"#{k} send {command}: status {r.returncode}, {wall:.1f} s; saved {saved}, truth "
                  f"{since_zero}, drift {drift}", flush=True)
            if r.returncode:
                print("   " + r.stderr.strip().replace("\n", "\n   "))
            else:
                # the warnings (a settle that timed out, pulses with no move in flight)
                # and the note that the saved session was written while a board moved
                for line in r.stderr.splitlines():
                    if line.startswith("warning") or "saved session was written while" in line:
                        print("   " + line)
        print(f"run fraction {run_fraction}, {'reset' if reset else 'no reset'} on open: largest drift {worst}")
        return 1 if worst else 0
    finally:
        done.set()
        time.sleep(2 * PERIOD_S)
        sim.send_signal(signal.SIGINT)
        try:
            sim.wait(timeout=10)
        except subprocess.TimeoutExpired:
            sim.kill()
        shutil.rmtree(work, ignore_errors=True)


def at_rest(path):
    """The truth once two reads 0.5 s apart agree and say nothing moves."""
    last = None
    while True:
        time.sleep(0.5)
        with open(path) as f:
            v = [int(x) for x in f.read().split()]
        if v == last and v[3] == 0:
            return v
        last = v


if __name__ == "__main__":
    sys.exit(main())
