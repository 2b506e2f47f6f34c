"""cable.fit_robot: a plant whose geometry differs from the shipped model (built here
from the calibration JSON by hand), recovered from tracked tips."""

import json
import math
import os

import numpy as np
import pytest

import cable
from cable import thesis
from conftest import REPO


def _plant():
    """The thesis robot with its middle section 4 mm longer and its tendon radius 4%
    larger, the middle pattern turned by 3 deg, the offset by 2 deg, and the distal
    encoder gains (1.08, 0.93, 1.05) folded into its 27-term coefficients."""
    f = json.loads(thesis.robot().to_json())
    mid, dist = f["sections"]
    mid["length_m"] += 0.004
    mid["tendon_radius_m"] *= 1.04
    mid["tendon_angles_rad"] = [a + math.radians(3) for a in mid["tendon_angles_rad"]]
    f["section_offset_rad"] += math.radians(2)
    g = np.array([1.08, 0.93, 1.05])
    m = dist["model"]
    for k, row in enumerate(m["coefficients_m"]):
        p = np.array([k // 9, (k // 3) % 3, k % 3])
        m["coefficients_m"][k] = [c * float(np.prod(g**p)) for c in row]
    m["count_range"] = [[lo / gi, hi / gi] for (lo, hi), gi in zip(m["count_range"], g)]
    m["training_counts"] = [[v / gi for v, gi in zip(r, g)] for r in m["training_counts"]]
    return cable.Robot.from_json(json.dumps(f))


def _configurations(robot, n, rng):
    """Counts near each section's training rows (inside the models' coverage)."""
    f = json.loads(robot.to_json())
    out = []
    for s in f["sections"]:
        rows = np.array(s["model"]["training_counts"])
        pick = rows[rng.integers(0, len(rows), n)]
        moved = np.maximum(pick + rng.integers(-3, 4, pick.shape), 1.0)
        out.append(np.where(pick == 0, 0.0, moved))
    return np.hstack(out)


def test_fit_robot_recovers_a_perturbed_plant():
    model, plant = thesis.robot(), _plant()
    rng = np.random.default_rng(16)
    counts = _configurations(model, 200, rng)
    tips = plant.tip(counts) + rng.normal(0, 0.5e-3, (200, 3))
    fit = cable.fit_robot(model, counts, tips)
    assert isinstance(fit.robot, cable.Robot)
    h = fit.held_out
    assert h["folds"] == 5 and h["start_tip_rms_m"] > 0.005 and h["refined_tip_rms_m"] < 2e-3, h
    test = _configurations(model, 100, rng)
    err = np.linalg.norm(fit.robot.tip(test) - plant.tip(test), axis=1)
    assert np.sqrt(np.mean(err**2)) < 2e-3
    est = {(e["section"], e["parameter"]): e for e in fit.estimates}
    want = {
        ("middle", "length_m"): 0.004,
        ("middle", "tendon_radius_scale"): 1.04,
        ("middle", "pattern_rotation_rad"): math.radians(3),
        ("distal", "gain1"): 1.08,
        ("distal", "gain2"): 0.93,
        ("distal", "gain3"): 1.05,
        (None, "section_offset_rad"): math.radians(2),
        ("distal", "length_m"): 0.0,
    }
    for key, value in want.items():
        e = est[key]
        assert abs(e["value"] - value) <= 3 * e["sd"], (key, e, value)
    assert [f["parameter"] for f in fit.report["fixed"]] == ["pattern_rotation_rad"]


def test_fit_robot_refuses_bad_input():
    model = thesis.robot()
    rng = np.random.default_rng(1)
    counts = _configurations(model, 20, rng)
    tips = model.tip(counts)
    with pytest.raises(cable.ShapeError):
        cable.fit_robot(model, counts[:, :3], tips)
    with pytest.raises(cable.ShapeError):
        cable.fit_robot(model, counts, tips[:5])
    with pytest.raises(cable.ArgumentTypeError):
        cable.fit_robot(model, counts, tips, folds=1)
    with pytest.raises(cable.ArgumentTypeError):
        cable.fit_robot("robot.json", counts, tips)
    with pytest.raises(cable.FitError, match="too few"):
        cable.fit_robot(model, counts[:2], tips[:2], folds=0)
    bad = tips.copy()
    bad[3, 1] = np.nan
    with pytest.raises(cable.NonFiniteError):
        cable.fit_robot(model, counts, bad)
    cov = np.tile(np.eye(3) * 1e-6, (20, 1, 1))
    cov[4, 0, 1] = 5e-6
    with pytest.raises(cable.DomainError):
        cable.fit_robot(model, counts, tips, cov)
    cov[4, 0, 1] = 0.0
    fit = cable.fit_robot(model, counts, tips, cov, folds=0)
    assert fit.held_out is None and fit.report["training_tip_rms_m"] < 1e-6


def test_fit_robot_model_correction_kernel():
    """model_correction="kernel" (``--model-correction kernel``): the plant's count models
    differ in shape from the model's (thesis_robot_selected.json against the 27-term
    thesis_robot.json); from 200 tracked tips the corrected robot, an ordinary Robot,
    misses other configurations by about half the start's error, the geometry alone not
    at all."""
    path = os.path.join(REPO, "data", "calibration", "thesis_robot_selected.json")
    if not os.path.exists(path):
        pytest.skip("data/calibration/thesis_robot_selected.json not shipped")
    model, plant = thesis.robot(), cable.Robot.load(path)
    rng = np.random.default_rng(7)
    counts = _configurations(model, 200, rng)
    tips = plant.tip(counts) + rng.normal(0, 0.5e-3, (200, 3))
    test = _configurations(model, 300, rng)

    def rms(robot):
        return float(np.sqrt(np.mean(np.sum((robot.tip(test) - plant.tip(test)) ** 2, axis=1))))

    geometry = cable.fit_robot(model, counts, tips, folds=0)
    fit = cable.fit_robot(model, counts, tips, folds=0, model_correction="kernel")
    assert geometry.report["model_correction"] is None
    c = fit.report["model_correction"]
    assert len(c["families"]) == 2 and c["covariance_scale"] > 0, c
    start, g, k = rms(model), rms(geometry.robot), rms(fit.robot)
    print(f"start {start * 1e3:.2f} mm, geometry {g * 1e3:.2f} mm, kernel {k * 1e3:.2f} mm")
    assert start > 0.018 and g > 0.018, (start, g)
    assert k < 0.7 * start, (start, g, k)
    # the refined robot carries a predictive covariance (every section a basis family)
    _, cov = fit.robot.tip(test[:5], return_cov=True)
    assert np.all(np.isfinite(cov)) and np.all(np.linalg.eigvalsh(cov) > 0)
    with pytest.raises(cable.DomainError):
        cable.fit_robot(model, counts, tips, folds=0, model_correction="gp")
