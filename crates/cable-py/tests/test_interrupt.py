"""Ctrl-C during long calls: each call below runs in a child interpreter, once to the
end (its own duration, the yardstick) and once with SIGINT sent from this process soon
after it starts. The interrupted call must raise KeyboardInterrupt well before it would
have finished, return nothing, and leave the interpreter usable."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

CHILD = r"""
import sys, time
import numpy as np
import cable
from cable import datasets

robot = cable.thesis.robot()
rng = np.random.default_rng(7)
which = sys.argv[1]
if which == "ik":
    targets = robot.tip(rng.uniform(0, 20, size=(20_000, 6)))
    call = lambda: robot.ik(targets)
elif which == "tip_cov":
    counts = rng.uniform(0, 20, size=(600_000, 6))
    call = lambda: robot.tip(counts, return_cov=True)
elif which == "fit_section":
    data = datasets.appendix_a()
    call = lambda: cable.fit_section(data, model="kernel", repeats=2, loo=False)
else:
    raise SystemExit(f"unknown call {which}")

t0 = time.perf_counter()
call()
print("full", time.perf_counter() - t0, flush=True)
print("start", flush=True)
t0 = time.perf_counter()
result = None
try:
    result = call()
    print("finished", time.perf_counter() - t0, flush=True)
except KeyboardInterrupt:
    print("interrupted", time.perf_counter() - t0, flush=True)
print("result", result is None, flush=True)
# the interpreter still works, the extension included
tip = robot.tip(np.zeros((1, 6)))
print("after", float(tip[0, 2]), flush=True)
"""


def _run(which: str) -> tuple[float, float, float, list[str]]:
    """(uninterrupted duration, seconds to the signal, seconds to the exception,
    output lines) of `which`."""
    p = subprocess.Popen(
        [sys.executable, "-c", CHILD, which],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert p.stdout is not None
    lines = []
    full = None
    delay = 0.0
    for line in p.stdout:
        lines.append(line.strip())
        if line.startswith("full"):
            full = float(line.split()[1])
        if line.startswith("start"):
            assert full is not None
            # a fifth of the way in, and at least 0.1 s in
            delay = max(0.2 * full, 0.1)
            time.sleep(delay)
            p.send_signal(signal.SIGINT)
    p.wait(timeout=120)
    assert p.returncode == 0, (lines, p.stderr.read() if p.stderr else "")
    stopped = [float(x.split()[1]) for x in lines if x.startswith("interrupted")]
    assert stopped, f"{which}: the call ran to the end: {lines}"
    assert full is not None
    return full, delay, stopped[0], lines


@pytest.mark.parametrize("which", ["ik", "tip_cov", "fit_section"])
def test_ctrl_c_stops_a_long_call_promptly(which: str) -> None:
    full, delay, stopped, lines = _run(which)
    # well before the call would have finished: within 0.4 of its own duration after
    # the signal (promptly is ~0.05 s; the bound is loose for a loaded machine)
    assert stopped < delay + 0.4 * full, (which, full, delay, stopped)
    assert "result True" in lines  # nothing partial came back
    after = [x for x in lines if x.startswith("after")]
    assert after and float(after[0].split()[1]) > 0.5, lines  # the straight tip, z > 0.5 m
