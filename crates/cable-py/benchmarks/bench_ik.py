"""Batch inverse kinematics from Python on one core (issue 14's throughput goal).

The targets are the in-coverage tips of the Rust benchmark (`examples/ik_goals.rs`: counts
within 3 counts of training rows, every activity pattern of the data), written with

    IK_GOALS_WRITE=/tmp/ik IK_GOALS_ONLY=2 cargo run --release --example ik_goals

then

    CABLE_NUM_THREADS=1 .venv/bin/python crates/cable-py/benchmarks/bench_ik.py /tmp/ik/ik_targets_2.csv

solves them from the zero configuration with `robot.ik(..., threads=1)` and prints solves
per CPU second (the one core's throughput, whatever else the machine runs) and per wall
second, best of `--repeats` runs by CPU time, with the share reached within 0.1 mm.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import cable

REPO = Path(__file__).resolve().parents[3]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("targets", type=Path, help="CSV with columns x_m,y_m,z_m")
    ap.add_argument(
        "--calib",
        type=Path,
        default=REPO / "data/calibration/thesis_robot.json",
        help="calibration file of the robot the targets were made for",
    )
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    robot = cable.Robot.load(args.calib)
    tips = np.loadtxt(args.targets, delimiter=",", skiprows=1, ndmin=2)
    robot.ik(tips[:10], threads=1)  # builds the solver and its seed table once
    best = None
    for _ in range(args.repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        _, residual, _ = robot.ik(tips, threads=1)
        cpu, wall = time.process_time() - c0, time.perf_counter() - w0
        if best is None or cpu < best[0]:
            best = (cpu, wall, residual)
    assert best is not None
    cpu, wall, residual = best
    n = len(tips)
    reached = float(np.mean(residual <= 1e-4)) * 100
    print(
        f"robot.ik, {robot.n_sections} sections, {n} targets, threads=1: "
        f"{n / cpu:,.0f} solves per CPU second, {n / wall:,.0f} per wall second "
        f"(best of {args.repeats} by CPU time); within 0.1 mm: {reached:.2f}%"
    )


if __name__ == "__main__":
    main()
