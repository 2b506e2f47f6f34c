"""Issue 12: sizes checked before allocating, the physical domain of a shape, per-row
errors (``errors="nan"``, ``Robot.status``), and the smaller items (non-UTF-8 files,
masked arrays, one family name as a str)."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

import cable
from cable import thesis
from cable.errors import ArgumentTypeError, CalibrationError, DomainError, DtypeError

L0, R = 0.34, 0.00213
DATA = os.path.join(os.path.dirname(__file__), "..", "..", "..", "data")


@pytest.fixture(scope="module")
def robot():
    return thesis.robot()


def box_counts(n=3000, seed=12):
    """``n`` rows uniform within ``count_range`` of data/calibration/thesis_robot.json."""
    with open(os.path.join(DATA, "calibration", "thesis_robot.json")) as f:
        ranges = [r for s in json.load(f)["sections"] for r in s["model"]["count_range"]]
    lo, hi = np.array(ranges).T
    return np.random.default_rng(seed).uniform(lo, hi, size=(n, len(lo)))


# -- item 4: sizes -----------------------------------------------------------------------


def test_huge_backbone_is_a_memory_error_not_an_abort():
    # in a child process: on today's main it dies with SIGABRT (exit 134)
    code = (
        "import numpy as np, cable\n"
        "r = cable.thesis.robot()\n"
        "try:\n"
        "    r.backbone(np.zeros((1, 6)), points_per_section=10**9)\n"
        "except MemoryError as e:\n"
        "    print('MemoryError', e)\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, (p.returncode, p.stderr)
    assert p.stdout.startswith("MemoryError") and "bytes" in p.stdout, p.stdout


def test_absurd_sizes_are_refused_before_allocating(robot):
    with pytest.raises(cable.ShapeError, match="too large|too many"):
        robot.backbone(np.zeros((1, 6)), points_per_section=2**62)
    with pytest.raises(cable.ShapeError, match="too many"):
        robot.backbone(np.zeros((1, 6)), points_per_section=10**30)
    # a normal size still works
    assert robot.backbone(np.zeros((2, 6)), points_per_section=3).shape == (2, 7, 3)


# -- item 5: the physical domain of a shape ----------------------------------------------


def test_lengths_from_shape_refuses_a_radius_below_the_tendon_radius():
    with pytest.raises(DomainError, match="tendon radius") as e:
        cable.lengths_from_shape([0.1, 1000.0], [0.0, 0.0], [0.34, 0.34], L0, R)
    assert e.value.row == 1
    # the edge: lambda = r exactly is allowed, and tendon 1 then has zero length
    ok = cable.lengths_from_shape([0.34 / R], [0.0], [0.34], L0, R)
    assert abs(ok[0, 0] + L0) < 1e-12


def test_shape_from_lengths_refuses_changes_beyond_the_section():
    for bad in ([-1.0, 0.0, 0.0], [1e300, 0.0, 0.0]):
        with pytest.raises(DomainError, match="tendon 1") as e:
            cable.shape_from_lengths(np.array([[0.0, 0.0, 0.0], bad]), L0, R)
        assert e.value.row == 1
    s = cable.shape_from_lengths(np.array([[-0.004, 0.001, 0.0005]]), L0, R)
    assert np.all(s.radius >= R)


# -- item 6: per-row errors --------------------------------------------------------------


def test_errors_nan_keeps_the_good_rows_exactly(robot):
    c = box_counts()
    status = robot.status(c)
    assert status.dtype == np.uint8 and status.shape == (3000,)
    bad = status != 0
    n_bad = int(bad.sum())
    assert 100 < n_bad < 1000, n_bad
    assert set(np.unique(status)) <= {0, 5}
    with pytest.raises(DomainError) as e:
        robot.tip(c)
    assert e.value.row == int(np.argmax(bad))
    good = c[~bad]
    for method, extra in [
        ("tip", {}),
        ("poses", {}),
        ("section_poses", {}),
        ("backbone", {"points_per_section": 4}),
    ]:
        f = getattr(robot, method)
        out = f(c, errors="nan", **extra)
        strict = f(good, **extra)
        assert np.array_equal(out[~bad], strict), method
        assert np.isnan(out[bad]).all(), method
    shapes = robot.shapes(c, errors="nan")
    strict = robot.shapes(good)
    for name in ("curvature", "phi", "theta", "arc_length", "radius"):
        a = getattr(shapes, name)
        assert np.array_equal(a[~bad], getattr(strict, name)), name
        assert np.isnan(a[bad]).all(), name
    # each failing row fails alone too, and each good row gives its row alone
    i, j = int(np.argmax(bad)), int(np.argmax(~bad))
    with pytest.raises(DomainError):
        robot.tip(c[i])
    assert np.allclose(robot.tip(c[j]), robot.tip(c, errors="nan")[j], rtol=0, atol=1e-12)


def test_status_codes_strict_and_single_rows(robot):
    c = box_counts(500, seed=3)
    loose, strict = robot.status(c), robot.status(c, strict=True)
    # strict checks coverage first: a row without a shape is refused strictly too
    assert np.all(strict[loose != 0] != 0)
    assert np.all(np.isin(strict, [0, 2, 3, 4, 5]))
    assert (strict > 0).sum() > (loose > 0).sum()
    # strict errors="nan": exactly the rows strict=True refuses are NaN
    out = robot.tip(c, strict=True, errors="nan")
    assert np.array_equal(np.isnan(out).any(axis=1), strict != 0)
    nanrow = np.array([np.nan, 0, 0, 0, 0, 0])
    assert robot.status(nanrow) == 1 and robot.status(nanrow).shape == ()
    assert np.isnan(robot.tip(nanrow, errors="nan")).all()
    assert robot.status(np.zeros(6)) == 0


def test_errors_argument_is_checked(robot):
    for bad in ("ignore", None, 1):
        with pytest.raises(ArgumentTypeError, match="errors"):
            robot.tip(np.zeros((1, 6)), errors=bad)
    with pytest.raises(ArgumentTypeError, match="return_cov"):
        robot.tip(np.zeros((1, 6)), return_cov=True, errors="nan")


# -- item 12 (rest) ------------------------------------------------------------------------


def test_load_of_a_non_utf8_file_is_a_calibration_error(tmp_path):
    f = tmp_path / "latin1.json"
    f.write_bytes(b'{"format": "caf\xe9"}')
    with pytest.raises(CalibrationError, match="offset 15") as e:
        cable.Robot.load(f)
    assert str(f) in str(e.value)


def test_masked_arrays_are_refused(robot):
    m = np.ma.masked_array(np.zeros((2, 6)), mask=[[1, 0, 0, 0, 0, 0], [0] * 6])
    with pytest.raises(DtypeError, match="masked") as e:
        robot.tip(m)
    assert isinstance(e.value, TypeError)
    with pytest.raises(DtypeError, match="masked"):
        cable.shape_from_lengths(np.ma.masked_array(np.zeros((1, 3))), L0, R)


def test_one_family_name_as_a_str():
    data = cable.datasets.appendix_a()
    by_str = cable.fit_section(data, model="auto", families="poly1", repeats=1)
    by_list = cable.fit_section(data, model="auto", families=["poly1"], repeats=1)
    assert by_str.family == by_list.family == "poly1"
