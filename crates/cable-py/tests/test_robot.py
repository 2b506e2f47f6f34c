"""cable.Robot: kinematics against eq. 5.45/5.46 as numpy matrix products, shapes of
every output, files, construction, the GIL."""

import json
import os
import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import cable
import reference as ref
from cable import thesis

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))


@pytest.fixture(scope="module")
def two():
    return thesis.robot()


@pytest.fixture(scope="module")
def three():
    return thesis.three_section_robot()


@pytest.mark.parametrize("which", ["two", "three", "planar"])
def test_kinematics_equal_the_numpy_chain(which, two, three, rng):
    robot = {"two": two, "three": three, "planar": thesis.planar_robot()}[which]
    s = robot.n_sections
    counts = ref.random_counts(robot, 60, rng)
    counts[0] = 0  # the straight configuration
    want = ref.robot_frames(robot, counts)
    sp = robot.section_poses(counts)
    assert sp.shape == (60, s, 4, 4) and sp.dtype == np.float64
    np.testing.assert_allclose(sp, want, rtol=0, atol=1e-9)
    poses = robot.poses(counts)
    assert poses.shape == (60, 4, 4)
    np.testing.assert_array_equal(poses, sp[:, -1])
    tip = robot.tip(counts)
    assert tip.shape == (60, 3)
    np.testing.assert_array_equal(tip, poses[:, :3, 3])
    np.testing.assert_array_equal(poses[:, 3], np.tile([0.0, 0.0, 0.0, 1.0], (60, 1)))


def test_straight_cable_stands_on_z(two):
    # all counts zero: the models' outputs at zero counts, but x = y = 0 for a straight cable
    planar = thesis.planar_robot()
    np.testing.assert_allclose(
        planar.tip(np.zeros(6)), [0, 0, thesis.MIDDLE_LENGTH + thesis.DISTAL_LENGTH], atol=0
    )
    np.testing.assert_array_equal(planar.poses(np.zeros(6))[:3, :3], np.eye(3))


@pytest.mark.parametrize("k", [1, 2, 7])
def test_backbone_points(two, rng, k):
    counts = ref.random_counts(two, 20, rng)
    pts = two.backbone(counts, points_per_section=k)
    assert pts.shape == (20, 1 + 2 * k, 3)
    np.testing.assert_array_equal(pts[:, 0], 0.0)
    np.testing.assert_allclose(pts[:, -1], two.tip(counts), atol=1e-15)
    np.testing.assert_allclose(pts[:, k], two.section_poses(counts)[:, 0, :3, 3], atol=1e-15)
    # intermediate points: the same arcs cut at fraction j/k, chained in numpy
    sh = two.shapes(counts)
    for i in range(20):
        for j in range(2):
            for f in range(1, k + 1):
                phis = list(sh.phi[i, : j + 1])
                ss = list(sh.arc_length[i, : j + 1])
                phis[j] *= f / k
                ss[j] *= f / k
                want = ref.chain(phis, sh.theta[i, : j + 1], ss, two.section_offset)[-1][:3, 3]
                np.testing.assert_allclose(pts[i, 1 + j * k + f - 1], want, atol=1e-10)


def test_default_points_per_section(two):
    assert two.backbone(np.zeros((3, 6))).shape == (3, 21, 3)


def test_shapes_and_coverage(two, rng):
    counts = ref.random_counts(two, 30, rng)
    sh = two.shapes(counts)
    assert sh.shape == (30, 2)
    frames = cable.shape_poses(sh.phi, sh.theta, sh.arc_length, two.section_offset)
    np.testing.assert_allclose(frames, two.section_poses(counts), atol=1e-12)
    cov = two.coverage(counts)
    assert cov.shape == (30, 2) and cov.dtype == np.uint8
    assert np.all(cov == cable.COVERED)
    cov = two.coverage([[5, 5, 5, 0, 0, 1]])
    # all three middle tendons at once: a pattern Appendix B never has
    np.testing.assert_array_equal(cov, [[cable.UNSEEN_PATTERN, cable.COVERED]])


def test_one_configuration_drops_the_n_axis(two):
    c = [10, 0, 5, 0, 20, 3]
    assert two.tip(c).shape == (3,)
    assert two.poses(c).shape == (4, 4)
    assert two.section_poses(c).shape == (2, 4, 4)
    assert two.backbone(c, points_per_section=3).shape == (7, 3)
    assert two.shapes(c).shape == (2,)
    assert two.coverage(c).shape == (2,)
    np.testing.assert_array_equal(two.tip(c), two.tip([c])[0])


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(0, 50), min_size=9, max_size=9), st.integers(0, 2), st.integers(0, 2), st.integers(0, 2))
def test_rotations_are_orthonormal(counts, z0, z1, z2):
    r = thesis.three_section_robot()
    counts = list(counts)
    for j, z in enumerate((z0, z1, z2)):
        counts[3 * j + z] = 0.0  # two tendons per section at most, as in the data
    p = r.section_poses(counts)
    for t in p:
        rot = t[:3, :3]
        np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-12)
        assert np.linalg.det(rot) == pytest.approx(1.0, abs=1e-12)


def test_strict_refuses_extrapolation(two):
    hi = two.sections[1].model.count_range[:, 1]
    c = np.array([[10, 0, 5, hi[0] + 5, 0, 0]])
    two.tip(c)  # extrapolates by default
    with pytest.raises(cable.CoverageError) as e:
        two.tip(c, strict=True)
    assert e.value.row == 0 and e.value.section == 1
    assert "sigma1" in str(e.value) and "outside the range" in str(e.value)
    with pytest.raises(cable.CoverageError, match="combination of tendons"):
        two.tip([[10, 10, 10, 0, 0, 0]], strict=True)


def test_save_load_round_trip(two, tmp_path, rng):
    path = tmp_path / "robot.json"
    two.save(path)
    doc = json.loads(path.read_text())
    assert doc["format"] == "cable-calibration" and doc["version"] == 1
    assert [s["name"] for s in doc["sections"]] == ["middle", "distal"]
    back = cable.Robot.load(str(path))
    counts = ref.random_counts(two, 10, rng)
    np.testing.assert_array_equal(back.tip(counts), two.tip(counts))
    assert back.name == two.name and back.description == two.description
    assert cable.Robot.from_json(two.to_json()).to_json() == two.to_json()


def test_load_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        cable.Robot.load(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "cable-calibration", "version": 2, "sections": []}')
    with pytest.raises(cable.CalibrationError, match="bad.json: version: 2 is not supported"):
        cable.Robot.load(bad)
    with pytest.raises(cable.CalibrationError, match="line 1"):
        cable.Robot.from_json("{")


def test_from_sections(two, rng):
    counts = ref.random_counts(two, 10, rng)
    again = cable.Robot.from_sections(two.sections, name="copy")
    np.testing.assert_array_equal(again.tip(counts), two.tip(counts))
    assert again.name == "copy"
    # a fresh fit, a planar model, custom tendon angles
    a = cable.datasets.appendix_a()
    fitted = cable.PolyModel.fit(a["counts"], a.targets())
    secs = [
        cable.Section(0.45, 0.00213, cable.PlanarModel(-1.329e-5, -2.36e-4), name="m"),
        cable.Section(0.34, 0.00213, fitted, tendon_angles=[0.0, 2.0, 4.0], name="d"),
    ]
    r = cable.Robot.from_sections(secs, section_offset=0.3)
    assert r.section_offset == 0.3 and len(r) == 2 and r.count_len == 6
    c = ref.random_counts(r, 15, rng)
    np.testing.assert_allclose(r.section_poses(c), ref.robot_frames(r, c), atol=1e-9)
    assert r.sections[1].tendon_angles == (0.0, 2.0, 4.0)
    np.testing.assert_array_equal(r.sections[1].model.coefficients, fitted.coefficients)
    assert r.sections[1].model.rank == 27


def test_from_sections_validates():
    m = cable.PlanarModel(-1e-5, -1e-4)
    with pytest.raises(cable.CalibrationError, match="sections"):
        cable.Robot.from_sections([])
    with pytest.raises(cable.CalibrationError, match="section `bad`: geometry"):
        cable.Robot.from_sections([cable.Section(-0.3, 0.002, m, name="bad")])
    with pytest.raises(cable.CalibrationError, match="geometry"):
        cable.Robot.from_sections([cable.Section(0.3, 0.002, m, tendon_angles=[0, 0, 1])])
    with pytest.raises(cable.CalibrationError, match="1 to 8 sections"):
        cable.Robot.from_sections([cable.Section(0.3, 0.002, m)] * 9)
    with pytest.raises(TypeError):
        cable.Section(0.3, 0.002, "not a model")


def test_shipped_calibration_file_if_present(three, rng):
    path = os.path.join(REPO, "data", "calibration", "three_section_synthetic_base.json")
    if not os.path.exists(path):
        pytest.skip("data/calibration/three_section_synthetic_base.json is not in this checkout")
    r = cable.Robot.load(path)
    c = ref.random_counts(three, 20, rng)
    np.testing.assert_allclose(r.tip(c), three.tip(c), atol=1e-12)


def test_batch_releases_the_gil(three, rng):
    """While a batch runs in another thread, the main thread keeps running Python.

    The main thread counts ticks (a short sleep each); the worker notes the count just
    before and just after each call. A call that held the GIL would let at most one tick
    through (a tick already past its sleep when the call began); a call that releases it
    lets the ticks run throughout. No time is asserted: the worker repeats calls until one
    of them saw several ticks, and fails only if none of 40 did.
    """
    counts = ref.random_counts(three, 300_000, rng)
    state = {"ticks": 0, "during": []}
    started = threading.Event()
    done = threading.Event()

    def worker():
        started.wait()
        for _ in range(40):
            before = state["ticks"]
            three.tip(counts)
            state["during"].append(state["ticks"] - before)
            if state["during"][-1] >= 5:
                break
        done.set()

    th = threading.Thread(target=worker)
    th.start()
    started.set()
    while not done.is_set():
        state["ticks"] += 1
        time.sleep(0.0002)
    th.join()
    assert max(state["during"]) >= 5, state["during"]


def test_huge_batch_is_correct(three, rng):
    """N = 10**6 rows (not timed): spot rows agree with the one-row (scalar) path to 1e-12 m."""
    counts = ref.random_counts(three, 1_000_000, rng)
    tip = three.tip(counts)
    assert tip.shape == (1_000_000, 3)
    for i in rng.integers(0, 1_000_000, 20):
        np.testing.assert_allclose(tip[i], three.tip(counts[i]), rtol=0, atol=1e-12)
