"""cable.Robot.jacobian and cable.Robot.ik: the analytic Jacobian against central finite
differences of Robot.tip (straight configurations included), FK -> IK -> FK round trips
on targets made from measured counts, unreachable targets, determinism, limits."""

import inspect
import json

import numpy as np
import pytest

import cable
from cable import datasets, thesis


@pytest.fixture(scope="module")
def two():
    return thesis.robot()


@pytest.fixture(scope="module")
def three():
    return thesis.three_section_robot()


def measured_counts(robot, n, rng):
    """(n, 3 S) configurations made of measured rows: each section's counts are a random
    row of the data its model was fitted on (middle: the 124 Appendix B rows of the
    thesis fit; distal: Appendix A); the synthetic base draws from its box [0, 150]."""
    a = datasets.appendix_a()["counts"]
    b = datasets.appendix_b()
    b = b["counts"][b["in_thesis_fit"]]
    cols = []
    for sec in robot.sections:
        src = {"distal": a, "middle": b}.get(sec.name)
        if src is None:
            cols.append(rng.uniform(0.0, 150.0, (n, 3)))
        else:
            cols.append(src[rng.integers(0, len(src), n)])
    return np.hstack(cols)


def fd_jacobian(robot, counts, h=1e-3):
    """Central differences of Robot.tip, (N, 3, 3 S) m per count."""
    n, k = counts.shape
    out = np.empty((n, 3, k))
    for j in range(k):
        e = np.zeros(k)
        e[j] = h
        out[:, :, j] = (robot.tip(counts + e) - robot.tip(counts - e)) / (2 * h)
    return out


def assert_supported(robot, counts):
    """Counts >= 0, inside each 27-term model's count_range, and pulling a subset of a
    tendon combination seen in the fit data (a seen face's edges, e.g. all tendons slack,
    are reached continuously from inside it)."""
    assert np.all(np.isfinite(counts))
    assert np.all(counts >= 0)
    for j, sec in enumerate(robot.sections):
        if isinstance(sec.model, cable.PolyModel):
            r = sec.model.count_range
            c = counts[:, 3 * j : 3 * j + 3]
            assert np.all(c >= np.maximum(r[:, 0], 0.0)) and np.all(c <= r[:, 1]), sec.name
            seen = [set(s) for s in sec.model.active_channel_sets]
            for row in c:
                active = {i + 1 for i in range(3) if row[i] != 0}
                assert any(active <= s for s in seen), (sec.name, row)


# -- Jacobian --------------------------------------------------------------------------


@pytest.mark.parametrize("which", ["two", "three", "planar"])
def test_jacobian_matches_central_differences(which, two, three, rng):
    robot = {"two": two, "three": three, "planar": thesis.planar_robot()}[which]
    counts = measured_counts(robot, 40, rng) if which != "planar" else rng.uniform(0, 100, (40, 6))
    counts = counts + rng.uniform(-2.0, 2.0, counts.shape)
    counts = np.maximum(counts, 0.0)
    if which == "planar":
        counts[0] = 0.0  # straight: the planar models give exactly zero bending
        counts[1] = 0.0
        counts[1, 0] = 1e-7  # and next to it
    if which == "three":
        counts[0, :3] = 50.0  # equal base counts: a straight base section
        counts[1, :3] = [50.0, 50.0, 50.0 + 1e-7]
    j = robot.jacobian(counts)
    assert j.shape == (40, 3, robot.count_len) and j.dtype == np.float64
    fd = fd_jacobian(robot, counts)
    scale = np.abs(fd).max()
    np.testing.assert_allclose(j, fd, rtol=1e-6, atol=1e-9 * scale)
    # one configuration: the leading axis dropped
    np.testing.assert_array_equal(robot.jacobian(counts[3]), j[3])


def test_jacobian_at_straight_is_finite_and_exact(three):
    planar = thesis.planar_robot()
    j = planar.jacobian(np.zeros(6))
    assert j.shape == (3, 6) and np.all(np.isfinite(j))
    np.testing.assert_allclose(j, fd_jacobian(planar, np.zeros((1, 6)))[0], rtol=1e-7, atol=1e-12)
    # bending the straight cable: x/y move at first order, z only at second
    assert np.abs(j[:2]).max() > 1e-4
    # the synthetic base at equal counts is straight too
    c = np.array([[20.0, 20.0, 20.0, 0, 0, 0, 0, 0, 0]])
    np.testing.assert_allclose(three.jacobian(c), fd_jacobian(three, c), rtol=1e-6, atol=1e-11)


def test_jacobian_errors(two):
    with pytest.raises(cable.ShapeError):
        two.jacobian(np.zeros((3, 5)))
    c = np.zeros((4, 6))
    c[2, 4] = np.nan
    with pytest.raises(cable.NonFiniteError) as e:
        two.jacobian(c)
    assert e.value.row == 2 and e.value.section == 1


# -- inverse kinematics ----------------------------------------------------------------


@pytest.mark.parametrize("which", ["two", "three"])
def test_round_trip_on_targets_from_measured_counts(which, two, three, rng):
    robot = {"two": two, "three": three}[which]
    counts = measured_counts(robot, 200, rng)
    targets = robot.tip(counts)
    sol, residual, converged = robot.ik(targets)
    assert sol.shape == (200, robot.count_len) and sol.dtype == np.float64
    assert residual.shape == (200,) and converged.shape == (200,) and converged.dtype == np.bool_
    assert converged.mean() >= 0.99, converged.mean()
    assert np.all(residual[converged] < 1e-6)
    # FK of the solution gives the target back
    back = robot.tip(sol)
    err = np.linalg.norm(back - targets, axis=1)
    np.testing.assert_allclose(err, residual, rtol=1e-6, atol=1e-12)
    assert np.all(err[converged] < 1e-6)
    assert_supported(robot, sol)


def test_round_trip_planar(rng):
    planar = thesis.planar_robot()
    counts = rng.uniform(0, 60, (50, 6))
    targets = planar.tip(counts)
    sol, residual, converged = planar.ik(targets)
    assert converged.all()
    np.testing.assert_allclose(planar.tip(sol), targets, atol=1e-6)
    assert np.all(sol >= 0)


def test_unreachable_targets_give_the_closest_supported_configuration(two, rng):
    targets = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 2.0], [0.0, 0.0, -0.5], [0.3, 0.3, 0.3]])
    reachable = two.tip(measured_counts(two, 2, rng))
    sol, residual, converged = two.ik(np.vstack([targets, reachable]))
    assert not converged[:4].any()
    assert converged[4:].all(), "unreachable rows do not disturb the others"
    assert np.all(np.isfinite(sol)) and np.all(np.isfinite(residual))
    assert np.all(residual[:4] > 0.05)
    tip = two.tip(sol[:4])
    np.testing.assert_allclose(np.linalg.norm(tip - targets, axis=1), residual[:4], rtol=1e-9)
    assert_supported(two, sol)


def test_limits_are_respected_for_random_targets(three, rng):
    # targets anywhere in a box around the workspace, reachable or not
    targets = rng.uniform([-0.8, -0.8, -0.2], [0.8, 0.8, 1.4], (150, 3))
    sol, residual, converged = three.ik(targets)
    assert_supported(three, sol)
    assert np.all(residual >= 0) and np.all(np.isfinite(residual))
    assert np.all(residual[converged] < 1e-6)


def test_deterministic_and_independent_of_threads_and_batching(two, rng):
    counts = measured_counts(two, 30, rng)
    targets = two.tip(counts)
    targets[7] = [0.5, 0.5, 0.1]  # one unreachable
    a = two.ik(targets)
    b = two.ik(targets)
    c = two.ik(targets, threads=1)
    d = two.ik(targets, threads=2)
    for x, y, z, w in zip(a, b, c, d):
        np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(x, z)
        np.testing.assert_array_equal(x, w)
    # rows are independent: a permuted batch gives the permuted answers
    p = rng.permutation(30)
    e = two.ik(targets[p])
    for x, y in zip(a, e):
        np.testing.assert_array_equal(x[p], y)
    # and a fresh robot from the same file answers the same
    again = cable.Robot.from_json(two.to_json())
    for x, y in zip(a, again.ik(targets)):
        np.testing.assert_array_equal(x, y)


def test_initial_counts_resolve_the_redundancy(two, rng):
    c0 = measured_counts(two, 5, rng)
    targets = two.tip(c0)
    sol, residual, converged = two.ik(targets, initial=c0)
    assert converged.all()
    # the initial configuration reaches the target: the solver stays there
    np.testing.assert_allclose(sol, c0, atol=1e-6)
    # one initial row for every target
    s1, _, _ = two.ik(targets[:2], initial=c0[0])
    np.testing.assert_allclose(s1[0], c0[0], atol=1e-6)
    # a small move from a configuration stays near it
    moved = targets[1] + [0.002, -0.001, 0.0]
    near, r, ok = two.ik(moved, initial=c0[1])
    assert near.shape == (6,) and r.shape == () and ok.shape == ()
    assert bool(ok) and float(r) < 1e-6
    assert np.abs(near - c0[1]).max() < 15.0


def test_ik_shapes_and_errors(two):
    with pytest.raises(cable.ShapeError):
        two.ik(np.zeros((4, 2)))
    with pytest.raises(cable.ShapeError):
        two.ik(np.zeros((4, 3)), initial=np.zeros((3, 6)))
    with pytest.raises(cable.ShapeError):
        two.ik(np.zeros((4, 3)), initial=np.zeros(5))
    t = np.tile([0.0, 0.0, 0.75], (5, 1))
    t[3, 1] = np.inf
    with pytest.raises(cable.NonFiniteError) as e:
        two.ik(t)
    assert e.value.row == 3
    init = np.zeros((5, 6))
    init[1, 2] = np.nan
    with pytest.raises(cable.NonFiniteError) as e:
        two.ik(np.tile([0.0, 0.0, 0.75], (5, 1)), initial=init)
    assert e.value.row == 1
    with pytest.raises(cable.DomainError):
        two.ik(t[:1], threads=0)
    # empty batches and integer input
    c, r, ok = two.ik(np.zeros((0, 3)))
    assert c.shape == (0, 6) and r.shape == (0,) and ok.shape == (0,)
    c, r, ok = two.ik([[0, 0, 1]])
    assert c.shape == (1, 6) and not ok[0]


def test_training_counts_survive_the_python_round_trip(two):
    f = json.loads(two.to_json())
    assert all("training_counts" in s["model"] for s in f["sections"])
    rebuilt = cable.Robot.from_sections(two.sections, two.section_offset)
    g = json.loads(rebuilt.to_json())
    for s, t in zip(f["sections"], g["sections"]):
        assert s["model"]["training_counts"] == t["model"]["training_counts"]
    # a model fitted in Python stores its rows too
    a = datasets.appendix_a()
    m = cable.PolyModel.fit(a["counts"], a.targets())
    assert m._core.training_rows == len(a["counts"])


@pytest.mark.parametrize(
    "func, needles",
    [
        (cable.Robot.jacobian, ["(N, 3, 3 S)", "m per count", "(3 S,)"]),
        (cable.Robot.ik, ["(N, 3)", "(N, 3 S)", "(N,)", "(m)", "converged", "initial"]),
    ],
)
def test_docstrings_give_units_and_shapes(func, needles):
    doc = inspect.getdoc(func)
    for n in needles:
        assert n in doc, (func, n)
