"""Parity of the calibration families (issue 6), the Python half: for calibration files
of every family, the tips (and covariances) of ``cable.Robot`` equal those that
``cable-cli fk`` prints for the same file, to 1e-12 m (1e-15 m^2); the files written by
``cable.fit_section`` equal those of ``cable-cli fit``. The Rust half (``cable-cli fk``
against ``Robot::tip`` / ``Robot::tip_with_covariance`` of cable-core on the file as
cable-io loads it) is crates/cable-cli/tests/parity.rs."""

import json
import math
import subprocess

import numpy as np
import pytest

import cable
from cable import datasets
from conftest import REPO, find_cable_cli

TIP_TOL_M = 1e-12
COV_TOL_M2 = 1e-15
FAMILIES = ["thesis27", "poly3", "ridge27", "ridge3", "polar3", "kernel", "kernel_sqrt"]


def _counts(sections, rng, beyond=False):
    """Training counts of both appendices, a spread over their range, the zero
    configuration and, with ``beyond``, counts beyond the range (extrapolation: every
    family but thesis27 and poly27 clamps them; those two give no shape there); (N, 3 S)
    with N >= 64 so that ``robot.tip`` takes its batch path."""
    a, b = datasets.appendix_a()["counts"], datasets.appendix_b()["counts"]
    blocks = []
    for j in range(sections):
        src = a if j % 2 else b
        blocks.append(src[(np.arange(120) * (j + 3)) % len(src)])
    train = np.hstack(blocks)
    spread = rng.uniform(0, 45, size=(40, 3 * sections)).round(1)
    spread[::3, 2::3] = 0.0
    rows = [train, spread, np.zeros((1, 3 * sections))]
    if beyond:
        rows.append(np.tile([[150.0, 0.0, 0.0], [0.0, 160.0, 0.0], [0.0, 0.0, 170.0], [120.0, 130.0, 0.0]],
                            (1, sections)))
    return np.vstack(rows)


def _fk(cli, calib, counts, tmp_path):
    csv = tmp_path / "counts.csv"
    header = ",".join(f"sigma{c + 1}" for c in range(counts.shape[1]))
    np.savetxt(csv, counts, delimiter=",", header=header, comments="", fmt="%.17g")
    r = subprocess.run(
        [cli, "fk", "--calib", str(calib), str(csv), "--format", "json", "--cov"],
        capture_output=True, text=True, cwd=REPO,
    )
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


@pytest.fixture
def cli():
    """The cable-cli binary, or None: without it only the Python paths are compared."""
    return find_cable_cli()


def _statuses(cov):
    finite = np.isfinite(cov).all(axis=(1, 2))
    inf = np.isposinf(cov).all(axis=(1, 2))
    nan = np.isnan(cov).all(axis=(1, 2))
    assert (finite | inf | nan).all()  # a row is wholly bounded, unbounded or unavailable
    return {name for name, m in (("bounded", finite), ("unbounded", inf), ("unavailable", nan)) if m.any()}


def _check(robot, calib, counts, cli, tmp_path):
    """Python's tip (batch path, per-row path and return_cov) against each other and
    against cable-cli fk (when there is a binary); the statuses seen."""
    tips = robot.tip(counts)  # N >= 64: the cable-batch kernel where the models allow
    rows = np.vstack([robot.tip(counts[i : i + 32]) for i in range(0, len(counts), 32)])  # N < 64
    tc, cov = robot.tip(counts, return_cov=True)
    one = [robot.tip(counts[i], return_cov=True) for i in (0, len(counts) - 1)]
    for k, i in enumerate((0, len(counts) - 1)):
        np.testing.assert_array_equal(one[k][0], tc[i])
        np.testing.assert_array_equal(one[k][1], cov[i])
    for name, t in (("tip (N < 64)", rows), ("tip(return_cov=True)", tc)):
        worst = np.abs(t - tips).max()
        assert worst <= TIP_TOL_M, (calib.name, name, worst)
    if cli is None:
        return _statuses(cov)
    printed = _fk(cli, calib, counts, tmp_path)
    assert len(printed) == len(counts)
    fk_tips = np.array([p["tip_m"] for p in printed])
    for name, t in (("tip", tips), ("tip (N < 64)", rows), ("tip(return_cov=True)", tc)):
        worst = np.abs(t - fk_tips).max()
        assert worst <= TIP_TOL_M, (calib.name, name, worst)
    statuses = set()
    for i, p in enumerate(printed):
        statuses.add(p["uncertainty"])
        if p["uncertainty"] == "bounded":
            d = np.abs(np.array(p["tip_cov_m2"]) - cov[i]).max()
            assert d <= COV_TOL_M2, (calib.name, i, d)
        elif p["uncertainty"] == "unbounded":
            assert p["tip_cov_m2"] is None and np.isposinf(cov[i]).all()
        else:
            assert p["uncertainty"] == "unavailable"
            assert p["tip_cov_m2"] is None and np.isnan(cov[i]).all()
    assert statuses == _statuses(cov)
    return statuses


@pytest.fixture(scope="module")
def distal_fits():
    """One file per family, fitted by cable.fit_section (no leave-one-out, one repeat)."""
    return {
        f: cable.fit_section(datasets.appendix_a(), model=f, loo=False, repeats=1, name="distal")
        for f in FAMILIES
    }


@pytest.mark.parametrize("family", FAMILIES + ["poly27"])
def test_family_parity_with_fk(family, distal_fits, cli, tmp_path):
    calib = tmp_path / f"{family}.json"
    if family == "poly27":
        d = datasets.appendix_a()
        model = cable.PolyModel.fit(d["counts"], d.targets())
        cable.Robot.from_sections([cable.Section(d.length, d.tendon_radius, model, name="distal")]).save(calib)
    else:
        distal_fits[family].save(calib)
    robot = cable.Robot.load(calib)
    m = json.loads(calib.read_text())["sections"][0]["model"]
    assert m["family"] == {"poly27": "poly27", "kernel": "kernel", "kernel_sqrt": "kernel"}.get(family, "polynomial")
    beyond = family not in ("thesis27", "poly27")
    statuses = _check(robot, calib, _counts(1, np.random.default_rng(1), beyond), cli, tmp_path)
    assert statuses == ({"unavailable"} if family == "poly27" else {"bounded"})


@pytest.mark.parametrize("family", ["poly3", "kernel_sqrt"])
def test_python_files_equal_cli_files(family, distal_fits, cable_cli, tmp_path):
    """cable.fit_section and cable-cli fit write the same model for the same data."""
    out = tmp_path / "cli.json"
    r = subprocess.run(
        [cable_cli, "fit", "data/appendix_a_distal.csv", "--length", "0.34", "--tendon-radius", "0.00213",
         "--model", family, "--no-loo", "--repeats", "1", "--name", "distal", "--out", str(out)],
        capture_output=True, text=True, cwd=REPO,
    )
    assert r.returncode == 0, r.stderr
    cli = json.loads(out.read_text())["sections"][0]
    ours = json.loads(distal_fits[family].to_json())["sections"][0]
    assert set(cli) == set(ours) and set(cli["model"]) == set(ours["model"])
    a, b = np.array(cli["model"]["weights"]), np.array(ours["model"]["weights"])
    np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-15)
    # and the two files evaluate to the same tips
    counts = datasets.appendix_a()["counts"]
    t1 = cable.Robot.load(out).tip(counts)
    t2 = distal_fits[family].robot().tip(counts)
    assert np.abs(t1 - t2).max() < 1e-9


def test_unbounded_parity(cli, tmp_path):
    f = cable.fit_section(datasets.appendix_b(), model="thesis27", thesis_rows=True, loo=False, repeats=1)
    calib = tmp_path / "middle_thesis27.json"
    f.save(calib)
    counts = np.vstack([_counts(1, np.random.default_rng(2)), [[30.0, 20.0, 10.0]]])
    statuses = _check(cable.Robot.load(calib), calib, counts, cli, tmp_path)
    assert statuses == {"bounded", "unbounded"}


def test_chain_parity(distal_fits, cli, tmp_path):
    middle = cable.fit_section(datasets.appendix_b(), model="polar3", thesis_rows=True, loo=False, repeats=1,
                               name="middle")
    robot = cable.Robot.from_sections([middle.section(), distal_fits["kernel_sqrt"].section()])
    assert math.isclose(robot.section_offset, -2 * math.pi / 9, rel_tol=1e-15)
    calib = tmp_path / "chain.json"
    robot.save(calib)
    counts = _counts(2, np.random.default_rng(3), beyond=True)
    all_three = (counts[:, :3] != 0).all(axis=1)
    counts[all_three, 2] = 0.0  # the middle section never pulled all three tendons
    statuses = _check(cable.Robot.load(calib), calib, counts, cli, tmp_path)
    assert statuses == {"bounded"}
