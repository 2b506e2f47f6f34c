"""The Python part of the issue-12 fuzz suite: seeded numpy random loops throwing the
issue's cases and garbage (NaN, inf, huge, negative, tiny values; broken calibration
JSON) at the shape functions, the robot batches and the calibration reader.

Asserted: no exception outside ``cable.CableError``; no silent NaN (NaN only with
``errors="nan"`` in rows whose ``status`` is not 0); errors name the first bad row.
Each test prints how many cases it tried (``pytest -s``)."""

import json

import numpy as np
import pytest

import cable
from cable import thesis

L0, R = 0.34, 0.00213
CASES = 300


def garbage(rng, shape, scale):
    """Values at ``scale`` with NaN, inf, huge, zero and negative ones mixed in."""
    x = rng.uniform(-scale, scale, size=shape)
    pick = rng.random(size=shape)
    specials = np.array([np.nan, np.inf, -np.inf, 1e300, -1e300, 0.0, -scale * 3, 1e154])
    mask = pick < 0.08
    x[mask] = rng.choice(specials, size=int(mask.sum()))
    return x


def first_failing(f, rows):
    """Index of the first row ``f`` refuses alone, or None."""
    for i in range(len(rows)):
        try:
            f(rows[i : i + 1])
        except cable.CableError:
            return i
    return None


def test_shape_from_lengths_on_garbage():
    rng = np.random.default_rng(1201)
    for _ in range(CASES):
        n = int(rng.integers(1, 12))
        lengths = garbage(rng, (n, 3), 0.4)
        try:
            s = cable.shape_from_lengths(lengths, L0, R)
        except cable.CableError as e:
            assert e.row == first_failing(lambda r: cable.shape_from_lengths(r, L0, R), lengths)
            continue
        for a in (s.curvature, s.phi, s.theta, s.arc_length):
            assert np.isfinite(a).all()
        assert (s.radius >= R).all() and (s.arc_length > 0).all()
    print(f"robustness: shape_from_lengths: {CASES} cases")


def test_lengths_from_shape_on_garbage():
    rng = np.random.default_rng(1202)
    for _ in range(CASES):
        n = int(rng.integers(1, 12))
        phi, theta, s = garbage(rng, n, 40.0), garbage(rng, n, 4.0), garbage(rng, n, 1.0)
        try:
            out = cable.lengths_from_shape(phi, theta, s, L0, R)
        except cable.CableError as e:
            assert e.row is not None and 0 <= e.row < n
            first = first_failing(lambda r: cable.lengths_from_shape(*r.T, L0, R), np.column_stack((phi, theta, s)))
            assert e.row == first
            continue
        assert np.isfinite(out).all() and (np.abs(out) <= L0).all()
    print(f"robustness: lengths_from_shape: {CASES} cases")


@pytest.fixture(scope="module")
def robot():
    return thesis.robot()


def test_robot_batches_on_garbage(robot):
    rng = np.random.default_rng(1203)
    methods = [
        ("tip", {}),
        ("poses", {}),
        ("section_poses", {}),
        ("backbone", {"points_per_section": 3}),
    ]
    for _ in range(CASES):
        n = int(rng.integers(1, 40))
        c = rng.uniform(0, 110, size=(n, 6))
        if rng.random() < 0.5:
            c = np.where(rng.random(c.shape) < 0.05, garbage(rng, c.shape, 1e6), c)
        strict = bool(rng.random() < 0.3)
        status = robot.status(c, strict=strict)
        bad = status != 0
        for name, extra in methods:
            f = getattr(robot, name)
            out = f(c, strict=strict, errors="nan", **extra).reshape(n, -1)
            assert np.isnan(out[bad]).all(), name
            assert np.isfinite(out[~bad]).all(), f"{name}: silent NaN"
        shapes = robot.shapes(c, strict=strict, errors="nan")
        assert np.isnan(shapes.phi[bad]).all() and np.isfinite(shapes.phi[~bad]).all()
        try:
            tips = robot.tip(c, strict=strict)
        except cable.CableError as e:
            assert bad.any() and e.row == int(np.argmax(bad)), (e, status)
        else:
            assert not bad.any() and np.isfinite(tips).all()
    print(f"robustness: robot batches: {CASES} cases x 6 methods")


def test_calibration_json_on_garbage():
    base = thesis.robot().to_json()
    rng = np.random.default_rng(1204)
    inserts = ["", "null", "1e308", "-", '"', "NaN", "9" * 30, "[]", "{}", "\x00", "\u00e9"]
    for _ in range(CASES):
        text = base
        for _ in range(int(rng.integers(1, 4))):
            at = int(rng.integers(0, len(text)))
            cut = int(rng.integers(0, 30))
            text = text[:at] + inserts[int(rng.integers(0, len(inserts)))] + text[at + cut :]
        try:
            r = cable.Robot.from_json(text, source="fuzz.json")
        except cable.CableError as e:
            assert "fuzz.json" in str(e), e
            continue
        tips = r.tip(np.zeros((2, 3 * r.n_sections)), errors="nan")
        status = r.status(np.zeros((2, 3 * r.n_sections)))
        assert np.array_equal(np.isnan(tips).any(axis=1), status != 0)
    print(f"robustness: calibration JSON: {CASES} cases")


def test_issue_cases(robot):
    with pytest.raises(cable.DomainError) as e:
        cable.lengths_from_shape([1000.0], [0.0], [0.34], L0, R)
    assert e.value.row == 0
    for bad in ([-1.0, 0.0, 0.0], [1e300, 0.0, 0.0]):
        with pytest.raises(cable.DomainError):
            cable.shape_from_lengths([bad], L0, R)
    with pytest.raises(cable.DtypeError):
        robot.tip(np.ma.masked_array(np.zeros((1, 6)), mask=True))
    json.loads(robot.to_json())
