"""Benchmark (not a test): 3-section tip kinematics, cable vs straightforward numpy.

    python crates/cable-py/benchmarks/bench_tip.py [--sizes 1e3 1e4 1e5 1e6] [--repeats 5]

The robot is the three-section cable of ``cable.thesis.three_section_robot()`` (a
synthetic base, then the thesis' middle and distal 27-term fits), or
``data/calibration/three_section_synthetic_base.json`` when that file exists. The
numpy implementation is vectorised over N with one array expression per equation:
the 27 monomials (eq. 5.38) and a matrix product for the model, eqs. 5.2-5.4 for the
shape, eq. 5.45 for each section's rotation and position, eq. 5.46 (R_z offset) for
the chain. Both compute in float64 on the same C-contiguous (N, 9) counts; the numpy
result is checked against cable's before timing.

Python-layer overhead: at the largest N, ``cable.Robot.tip`` (input checks, dtype and
shape validation, output array) is timed against ``cable._cable.time_robot_tip``,
which times the same Rust batch kernel from inside Rust (``std::time::Instant`` around
the kernel with the GIL released, no Python in the timed region) on the same array. The
per-call overhead is also measured at N = 1. All times are the minimum over repeats.

``--clock cpu`` measures process CPU time (``time.process_time``) instead of wall time,
for a machine shared with other work: time the process spends preempted is not counted.
The Rust helper is then timed by process CPU time around a one-repeat call (its own
wall-clock figure is printed as well).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numpy as np

import cable
from cable import _cable

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.abspath(os.path.join(HERE, "..", "..", ".."))


def load_robot():
    path = os.path.join(REPO, "data", "calibration", "three_section_synthetic_base.json")
    if os.path.exists(path):
        return cable.Robot.load(path), os.path.relpath(path, REPO)
    return cable.thesis.three_section_robot(), "cable.thesis.three_section_robot()"


def random_counts(robot, n, seed=1):
    """Counts inside each model's fitted range, at most two tendons of a section pulled
    at once (as in the thesis' data, where the models give physical shapes)."""
    g = np.random.default_rng(seed)
    cols = []
    for sec in robot.sections:
        lo, hi = sec.model.count_range[:, 0], sec.model.count_range[:, 1]
        c = lo + (hi - lo) * g.random((n, 3))
        c[np.arange(n), g.integers(0, 3, n)] = 0.0
        cols.append(c)
    return np.ascontiguousarray(np.hstack(cols))


class NumpyTip:
    """The same kinematics in plain vectorised numpy."""

    def __init__(self, robot):
        self.sections = []
        for sec in robot.sections:
            self.sections.append((sec.model.coefficients.copy(), sec.length, sec.tendon_radius))
            assert np.allclose(sec.tendon_angles, [0, 2 * np.pi / 3, 4 * np.pi / 3])
        a = robot.section_offset
        self.rz = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])

    def __call__(self, counts):
        n = counts.shape[0]
        rot = np.broadcast_to(np.eye(3), (n, 3, 3))
        pos = np.zeros((n, 3))
        for j, (coef, length, r) in enumerate(self.sections):
            s1, s2, s3 = counts[:, 3 * j], counts[:, 3 * j + 1], counts[:, 3 * j + 2]
            # eq. 5.38: 27 monomials sigma1^p1 sigma2^p2 sigma3^p3, k = 9 p1 + 3 p2 + p3
            q1 = np.stack((np.ones(n), s1, s1 * s1), axis=1)
            q2 = np.stack((np.ones(n), s2, s2 * s2), axis=1)
            q3 = np.stack((np.ones(n), s3, s3 * s3), axis=1)
            x = (q1[:, :, None, None] * q2[:, None, :, None] * q3[:, None, None, :]).reshape(n, 27)
            y = x @ coef
            # observed changes = modeled + compression (eqs. 5.23-5.25)
            l1, l2, l3 = y[:, 1] + y[:, 0], y[:, 2] + y[:, 0], y[:, 3] + y[:, 0]
            # eqs. 5.2-5.4 (atan2 as listing D.6)
            phi = 2 * np.sqrt(np.maximum(l1 * l1 + l2 * l2 + l3 * l3 - l1 * l2 - l2 * l3 - l1 * l3, 0)) / (3 * r)
            theta = np.arctan2(np.sqrt(3) * (l3 - l2), l2 + l3 - 2 * l1)
            s = length + (l1 + l2 + l3) / 3
            # eq. 5.45: rotation and position of the section tip; lambda = s / phi
            cp, sp, ct, st = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta)
            v = 1 - cp
            with np.errstate(divide="ignore", invalid="ignore"):
                lam = np.where(phi > 0, s / np.where(phi > 0, phi, 1), 0)
            t_rot = np.stack(
                (
                    np.stack((1 - v * ct * ct, -v * ct * st, ct * sp), axis=-1),
                    np.stack((-v * ct * st, 1 - v * st * st, st * sp), axis=-1),
                    np.stack((-ct * sp, -st * sp, cp), axis=-1),
                ),
                axis=1,
            )
            t_pos = np.stack((lam * v * ct, lam * v * st, np.where(phi > 0, lam * sp, s)), axis=1)
            # eq. 5.46: T = T1 Rz T2 Rz T3
            if j > 0:
                rot = rot @ self.rz
            pos = pos + np.einsum("nij,nj->ni", rot, t_pos)
            rot = rot @ t_rot
        return pos


CLOCK = time.perf_counter


def best(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = CLOCK()
        fn()
        times.append(CLOCK() - t0)
    return min(times)


def rust_time(core, counts, allocate):
    """One run of the Rust kernel: its own Instant reading (wall) and, for --clock cpu,
    the process CPU time around the call."""
    t0 = CLOCK()
    wall = _cable.time_robot_tip(core, counts, 1, allocate)[0]
    outer = CLOCK() - t0
    return (outer if CLOCK is time.process_time else wall), wall


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", nargs="+", type=float, default=[1e3, 1e4, 1e5, 1e6])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--clock", choices=["wall", "cpu"], default="wall")
    args = p.parse_args(argv)
    global CLOCK
    CLOCK = time.process_time if args.clock == "cpu" else time.perf_counter

    robot, source = load_robot()
    ref = NumpyTip(robot)
    print(f"robot: {source}, {robot.n_sections} sections; cable {cable.__version__}, numpy {np.__version__}, "
          f"Python {platform.python_version()}, {platform.machine()}, {os.cpu_count()} CPUs")
    print("env: OPENBLAS_CORETYPE=" + os.environ.get("OPENBLAS_CORETYPE", "(unset)") + f"; clock: {args.clock}")
    check = random_counts(robot, 2000, seed=7)
    err = np.abs(ref(check) - robot.tip(check)).max()
    print(f"numpy vs cable, max |difference| over 2000 rows: {err:.2e} m")
    assert err < 1e-9, err

    print()
    print("| N | cable Robot.tip (ms) | numpy (ms) | numpy / cable | cable (Mrows/s) |")
    print("|---:|---:|---:|---:|---:|")
    for n in (int(x) for x in args.sizes):
        counts = random_counts(robot, n)
        reps = args.repeats if n < 10**6 else max(3, args.repeats // 2)
        tc = best(lambda: robot.tip(counts), reps)
        tn = best(lambda: ref(counts), reps)
        print(f"| {n:.0e} | {tc * 1e3:.2f} | {tn * 1e3:.1f} | {tn / tc:.1f} | {n / tc / 1e6:.2f} |")

    n = int(max(args.sizes))
    counts = random_counts(robot, n)
    reps = max(7, args.repeats)
    # interleaved, so that load from other processes hits all four alike; min of each
    t_py = t_core = t_rust = t_rust_noalloc = t_rust_wall = float("inf")
    for _ in range(reps):
        t_py = min(t_py, best(lambda: robot.tip(counts), 1))
        t_core = min(t_core, best(lambda: robot._core.tip(counts, False), 1))
        t, w = rust_time(robot._core, counts, True)
        t_rust, t_rust_wall = min(t_rust, t), min(t_rust_wall, w)
        t_rust_noalloc = min(t_rust_noalloc, rust_time(robot._core, counts, False)[0])
    one = counts[:1]
    t1_py = best(lambda: robot.tip(one), 2000)
    t1_core = best(lambda: robot._core.tip(one, False), 2000)
    t1_rust = min(_cable.time_robot_tip(robot._core, one, 2000, True))
    print()
    print(f"Python-layer overhead at N = {n:.0e} (C-contiguous float64 input, min of {reps}):")
    print(f"  cable.Robot.tip (public call)        {t_py * 1e3:9.2f} ms")
    print(f"  cable._cable.RobotCore.tip (pyo3)    {t_core * 1e3:9.2f} ms")
    print(f"  Rust kernel, output allocated        {t_rust * 1e3:9.2f} ms (Instant inside Rust: {t_rust_wall * 1e3:.2f} ms)")
    print(f"  Rust kernel, preallocated output     {t_rust_noalloc * 1e3:9.2f} ms")
    print(f"  overhead of the Python call          {(t_py - t_rust) * 1e3:9.3f} ms "
          f"({(t_py / t_rust - 1) * 100:+.2f}%)")
    print(f"Per-call cost at N = 1: public {t1_py * 1e6:.1f} us, pyo3 {t1_core * 1e6:.1f} us, "
          f"Rust kernel {t1_rust * 1e6:.2f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
