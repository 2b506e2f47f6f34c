"""Error paths: one hierarchy rooted at cable.CableError, shapes, dtypes, NaN/inf with
the row, out-of-range values, empty arrays."""

import pickle

import numpy as np
import pytest

import cable
from cable import thesis

L0, R = 0.34, 0.00213


@pytest.fixture(scope="module")
def robot():
    return thesis.robot()


@pytest.fixture(scope="module")
def model():
    a = cable.datasets.appendix_a()
    return cable.PolyModel.fit(a["counts"], a.targets())


def test_hierarchy():
    e = cable.errors
    for cls, builtin in [
        (e.ShapeError, ValueError),
        (e.DtypeError, TypeError),
        (e.ArgumentTypeError, TypeError),
        (e.NonFiniteError, ValueError),
        (e.DomainError, ValueError),
        (e.GeometryError, ValueError),
        (e.CoverageError, ValueError),
        (e.FitError, ValueError),
        (e.CalibrationError, ValueError),
        (e.UnknownNameError, LookupError),
    ]:
        assert issubclass(cls, cable.CableError) and issubclass(cls, builtin), cls
    assert issubclass(e.GeometryError, e.DomainError) and issubclass(e.CoverageError, e.DomainError)
    assert not issubclass(cable.CableError, ValueError)
    x = cable.NonFiniteError("row 3: x", 3, 1)
    y = pickle.loads(pickle.dumps(x))
    assert (str(y), y.row, y.section) == ("row 3: x", 3, 1)


@pytest.mark.parametrize(
    "call",
    [
        lambda: cable.shape_from_lengths(np.zeros((4, 2)), L0, R),
        lambda: cable.shape_from_lengths(np.zeros(3), L0, R),
        lambda: cable.shape_from_lengths(np.zeros((2, 2, 3)), L0, R),
        lambda: cable.shape_from_lengths(np.zeros((4, 3)), L0, R, compression=np.zeros(3)),
        lambda: cable.shape_from_lengths(np.zeros((4, 3)), L0, R, compression=np.zeros((4, 1))),
        lambda: cable.shape_from_lengths(np.zeros((4, 3)), np.ones(2), R),
        lambda: cable.shape_from_lengths(np.zeros((4, 3)), L0, R, tendon_angles=[0, 1]),
        lambda: cable.lengths_from_shape(np.zeros(3), np.zeros(4), np.ones(3), L0, R),
        lambda: cable.lengths_from_shape(np.zeros((3, 2)), 0, 0.3, L0, R),
        lambda: cable.split_compression(np.zeros((3, 4))),
        lambda: cable.shape_poses(np.zeros((3, 9)), 0, 0.3),
        lambda: cable.shape_poses(np.zeros((3, 2)), np.zeros(3), 0.3),
        lambda: cable.PolyModel.fit(np.zeros((5, 3)), np.zeros((5, 3))),
        lambda: cable.PolyModel.fit(np.zeros((5, 3)), np.zeros((4, 4))),
        lambda: cable.fit_planar(np.zeros(3), np.zeros(4), np.ones(3), L0, R),
        lambda: thesis.robot().tip(np.zeros((5, 3))),
        lambda: thesis.robot().tip(np.zeros(5)),
        lambda: thesis.robot().backbone(np.zeros((5, 9))),
    ],
)
def test_wrong_shapes(call):
    with pytest.raises(cable.ShapeError) as e:
        call()
    assert isinstance(e.value, ValueError) and "shape" in str(e.value)


def test_shape_message_names_the_argument_and_shapes(robot):
    with pytest.raises(cable.ShapeError, match=r"counts: expected an array of shape \(N, 6\) or \(6,\), got shape \(5, 3\)"):
        robot.tip(np.zeros((5, 3)))
    with pytest.raises(cable.ShapeError, match=r"targets: expected shape \(5, 4\) to match counts, got shape \(4, 4\)"):
        cable.PolyModel.fit(np.zeros((5, 3)), np.zeros((4, 4)))


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros((2, 3), dtype=complex),
        np.array([["a", "b", "c"]]),
        np.zeros((2, 3), dtype=bool),
        np.zeros((2, 3), dtype=object),
        np.zeros((2, 3), dtype="datetime64[s]"),
    ],
    ids=["complex", "str", "bool", "object", "datetime"],
)
def test_wrong_dtypes(bad, robot):
    with pytest.raises(cable.DtypeError) as e:
        cable.shape_from_lengths(bad, L0, R)
    assert isinstance(e.value, TypeError) and "dtype" in str(e.value)
    with pytest.raises(cable.DtypeError):
        robot.tip(np.zeros((2, 6), dtype=complex))
    with pytest.raises(cable.DtypeError):
        cable.shape_from_lengths(np.zeros((2, 3)), "0.3", R)


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_rows_are_named(value, robot, model):
    def check(call, row, section=None, what=None):
        with pytest.raises(cable.NonFiniteError) as e:
            call()
        assert e.value.row == row and e.value.section == section
        assert str(e.value).startswith(f"row {row}")
        if what:
            assert what in str(e.value)

    l = np.zeros((6, 3))
    l[4, 1] = value
    check(lambda: cable.shape_from_lengths(l, L0, R), 4, what="tendon length change")
    check(lambda: cable.split_compression(l), 4)
    c = np.zeros(6)
    c[2] = value
    check(lambda: cable.shape_from_lengths(np.zeros((6, 3)), L0, R, compression=c), 2, what="compression")
    p = np.full(6, 0.1)
    p[5] = value
    check(lambda: cable.lengths_from_shape(p, 0.0, 0.3, L0, R), 5, what="bending angle")
    check(lambda: cable.lengths_from_shape(0.1, p, 0.3, L0, R), 5, what="plane angle")
    check(lambda: cable.lengths_from_shape(0.1, 0.0, np.where(np.isfinite(p), 0.3, value), L0, R), 5)
    counts = np.tile([1.0, 1.0, 0.0, 1.0, 1.0, 0.0], (7, 1))  # patterns seen in the data
    counts[3, 4] = value
    check(lambda: robot.tip(counts), 3, section=1, what="encoder count")
    check(lambda: robot.poses(counts), 3, section=1)
    check(lambda: robot.section_poses(counts, strict=True), 3, section=1)
    check(lambda: robot.backbone(counts), 3, section=1)
    check(lambda: robot.shapes(counts), 3, section=1)
    check(lambda: model.predict(counts[:, 3:]), 3)
    a = cable.datasets.appendix_a()
    cc, t = a["counts"].copy(), a.targets()
    cc[10, 0] = value
    check(lambda: cable.PolyModel.fit(cc, t), 10, what="sigma1")
    t[12, 2] = value
    check(lambda: cable.PolyModel.fit(a["counts"], t), 12, what="target l2")
    check(lambda: cable.fit_planar([0, 10, value], [0, 0.1, 0.2], [0.34, 0.33, 0.32], L0, R), 2)
    check(lambda: cable.shape_poses([0.1, value], 0.0, 0.3), 1)


def test_out_of_range_values(robot):
    with pytest.raises(cable.DomainError, match="row 1: length changes give a non-positive arc length"):
        cable.shape_from_lengths([[0, 0, 0], [-1, -1, -1]], L0, R)
    with pytest.raises(cable.DomainError, match="row 0: bending angle phi .* must not be negative") as e:
        cable.lengths_from_shape([-0.1], [0.0], [0.3], L0, R)
    assert e.value.row == 0
    with pytest.raises(cable.DomainError, match="row 1"):
        cable.lengths_from_shape([0.1, 0.1], [0.0, 0.0], [0.3, 0.0], L0, R)
    with pytest.raises(cable.DomainError, match="row 1: encoder count must not be negative"):
        cable.fit_planar([0, -1], [0, 0.1], [0.34, 0.33], L0, R)
    with pytest.raises(cable.DomainError, match="points_per_section"):
        robot.backbone(np.zeros(6), points_per_section=0)
    with pytest.raises(cable.DomainError, match="row 0"):
        cable.shape_poses([0.1], [0.0], [-0.3])


@pytest.mark.parametrize(
    "length, radius, angles",
    [(0.0, R, None), (-0.3, R, None), (np.nan, R, None), (L0, 0.0, None), (L0, np.inf, None), (L0, R, [0, 0, 2])],
)
def test_invalid_geometry(length, radius, angles):
    with pytest.raises(cable.GeometryError) as e:
        cable.shape_from_lengths(np.zeros((1, 3)), length, radius, tendon_angles=angles)
    assert "section geometry" in str(e.value)
    with pytest.raises(cable.GeometryError):
        cable.lengths_from_shape([0.1], [0.0], [0.3], length, radius, tendon_angles=angles)


def test_fit_failures():
    with pytest.raises(cable.FitError, match="no data rows"):
        cable.PolyModel.fit(np.zeros((0, 3)), np.zeros((0, 4)))
    with pytest.raises(cable.FitError, match="no data rows"):
        cable.fit_planar([], [], [], L0, R)
    with pytest.raises(cable.FitError, match="no non-zero counts"):
        cable.fit_planar([0, 0], [0, 0], [0.34, 0.34], L0, R)


def test_empty_batches_return_empty_arrays(robot, model):
    e3 = np.zeros((0, 3))
    s = cable.shape_from_lengths(e3, L0, R, compression=np.zeros(0))
    assert all(getattr(s, k).shape == (0,) for k in ("curvature", "phi", "theta", "arc_length", "radius"))
    assert cable.lengths_from_shape([], [], [], L0, R).shape == (0, 3)
    c, m = cable.split_compression(e3)
    assert c.shape == (0,) and m.shape == (0, 3)
    assert cable.shape_poses(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2))).shape == (0, 2, 4, 4)
    assert cable.shape_poses([], [], []).shape == (0, 4, 4)
    e6 = np.zeros((0, 6))
    assert robot.tip(e6).shape == (0, 3)
    assert robot.poses(e6).shape == (0, 4, 4)
    assert robot.section_poses(e6).shape == (0, 2, 4, 4)
    assert robot.backbone(e6, points_per_section=5).shape == (0, 11, 3)
    assert robot.shapes(e6).shape == (0, 2)
    assert robot.coverage(e6).shape == (0, 2)
    assert model.predict(e3).shape == (0, 4)
    assert model.leverage(e3).shape == (0,)
    assert model.loo_predict(e3, np.zeros((0, 4))).shape == (0, 4)
    assert model.coverage(e3).shape == (0,)
    for a in (robot.tip(e6), model.predict(e3), c):
        assert a.dtype == np.float64


def test_file_errors_are_oserrors(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.json"):
        cable.Robot.load(tmp_path / "nope.json")
    with pytest.raises(OSError):
        thesis.robot().save(tmp_path / "missing-dir" / "x.json")


def test_arguments_of_the_wrong_kind_are_cable_errors(robot):
    """The plain TypeErrors that used to escape the hierarchy: each is an
    ArgumentTypeError, still a TypeError for code written against the built-ins."""
    d = cable.datasets.appendix_a()
    calls = [
        lambda: cable.fit_section(d, model="poly1", folds=2.5),
        lambda: cable.fit_section(d, model="poly1", repeats="3"),
        lambda: robot.backbone(np.zeros(robot.count_len), points_per_section=2.5),
        lambda: robot.ik(np.array([0.0, 0.0, 0.7]), threads=1.5),
        lambda: cable.Section(0.3, 0.002, "not a model"),
        lambda: cable.Robot.from_sections(["not a section"]),
        lambda: cable.Robot(None),
        lambda: cable.BasisModel({"family": "kernel"}),
    ]
    for call in calls:
        with pytest.raises(cable.ArgumentTypeError) as e:
            call()
        assert isinstance(e.value, TypeError) and isinstance(e.value, cable.CableError)


def test_an_invalid_thread_count_in_the_environment_is_reported(robot, monkeypatch):
    target = robot.tip(np.zeros(robot.count_len))
    monkeypatch.setenv("CABLE_NUM_THREADS", "two")
    with pytest.raises(cable.DomainError, match="CABLE_NUM_THREADS"):
        robot.ik(target)
    monkeypatch.setenv("CABLE_NUM_THREADS", "1")
    counts, residual, converged = robot.ik(target)
    assert bool(converged) and float(residual) < 1e-6

