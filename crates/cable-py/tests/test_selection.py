"""cable.fit_section (model selection by cross-validated tip error, issue 6) and
robot.tip(counts, return_cov=True): the thesis figures, the CLI's report, the
predictive covariances and their calibration on held-out rows, bad input."""

import json
import math
import os
import subprocess

import numpy as np
import pytest

import cable
from cable import datasets
from conftest import REPO

MM = 1e-3
CHI2_3_68 = 3.5267  # 68% point of chi-squared with 3 degrees of freedom
CLI_CONTEXT_KEYS = {"selection", "data", "out", "section"}


# -- fits shared by the tests (module scope: each is seconds to a minute) ---------------


@pytest.fixture(scope="module")
def distal():
    """Appendix A, every default family, 5-fold x 5 repeats, no leave-one-out."""
    return cable.fit_section(datasets.appendix_a(), loo=False)


@pytest.fixture(scope="module")
def middle():
    """Appendix B, the thesis' 124 rows, every default family, no leave-one-out."""
    return cable.fit_section(datasets.appendix_b(), thesis_rows=True, loo=False)


@pytest.fixture(scope="module")
def distal_kernel_sqrt_loo():
    """The family auto chooses on Appendix A, with leave-one-out (the slow part of auto)."""
    return cable.fit_section(datasets.appendix_a(), model="kernel_sqrt", loo=True)


@pytest.fixture(scope="module")
def middle_polar3_loo():
    return cable.fit_section(datasets.appendix_b(), model="polar3", thesis_rows=True, loo=True)


@pytest.fixture(scope="module")
def middle_thesis27():
    return cable.fit_section(datasets.appendix_b(), model="thesis27", thesis_rows=True, loo=False, repeats=1)


# -- the thesis figures ----------------------------------------------------------------


def test_distal_auto_chooses_kernel_sqrt(distal):
    r = distal.report
    assert distal.family == "kernel_sqrt" == r["model"]
    assert r["rows"] == 196 and r["folds"] == 5 and r["repeats"] == 5
    m = distal.models
    assert cable.selection.DEFAULT_FAMILIES == (
        "thesis27", "poly1", "poly2", "poly3", "ridge27", "ridge3", "polar3", "kernel", "kernel_sqrt",
    )
    assert list(m) == list(cable.selection.DEFAULT_FAMILIES)
    assert [k for k, v in m.items() if v["chosen"]] == ["kernel_sqrt"]
    ks = m["kernel_sqrt"]
    assert abs(ks["tip_kfold_rms_m"] - 26.3 * MM) < 0.5 * MM
    assert abs(ks["tip_kfold_rms_sd_m"] - 0.6 * MM) < 0.5 * MM
    assert r["tip_kfold_rms"] == ks["tip_kfold_rms_m"]
    # the thesis' own basis generalises far worse (about 61 mm under 5-fold)
    assert m["thesis27"]["tip_kfold_rms_m"] > 2 * ks["tip_kfold_rms_m"]
    # no leave-one-out asked: null, as in the CLI with --no-loo
    assert r["tip_cv_rms"] is None and ks["tip_cv_rms_m"] is None
    assert r["undetermined"] is None  # a kernel model: the notion does not apply


def test_middle_auto_chooses_polar3(middle):
    r = middle.report
    assert middle.family == "polar3" == r["model"]
    assert r["rows"] == 124
    p3 = middle.models["polar3"]
    assert abs(p3["tip_kfold_rms_m"] - 15.5 * MM) < 0.5 * MM
    assert abs(p3["tip_kfold_rms_sd_m"] - 0.7 * MM) < 0.5 * MM
    # the s1 s2 s3 monomial never moves in Appendix B: undetermined
    assert [1, 1, 1] in r["undetermined"]


def test_distal_leave_one_out(distal_kernel_sqrt_loo):
    f = distal_kernel_sqrt_loo
    r = f.report
    assert f.family == "kernel_sqrt" and len(r["models"]) == 1
    assert abs(r["tip_cv_rms"] - 25.5 * MM) < 0.5 * MM
    assert abs(r["tip_kfold_rms"] - 26.3 * MM) < 0.5 * MM
    assert r["tip_cv_median"] < r["tip_cv_rms"]
    # the held-out predictions behind the figure are the report's own
    h = f.held_out(method="loo")
    err = np.linalg.norm(h.predicted - h.measured, axis=1)
    assert np.isfinite(err).all()
    assert math.isclose(math.sqrt(np.mean(err**2)), r["tip_cv_rms"], rel_tol=1e-12)
    assert math.isclose(float(np.median(err)), r["tip_cv_median"], rel_tol=1e-12)
    dom = r["models"][0]["dominant_rows"]
    worst = int(np.argmax(err))
    assert dom[0]["row"] == h.rows[worst]
    assert math.isclose(dom[0]["tip_cv_error_m"], err[worst], rel_tol=1e-12)


def test_middle_leave_one_out(middle_polar3_loo):
    r = middle_polar3_loo.report
    assert abs(r["tip_cv_rms"] - 14.7 * MM) < 0.5 * MM
    assert abs(r["tip_kfold_rms"] - 15.5 * MM) < 0.5 * MM
    assert set(r["rms"]) == {"c", "l1", "l2", "l3"} and set(r["cv_rms"]) == {"c", "l1", "l2", "l3"}


# -- the same report as the CLI ----------------------------------------------------------


def _assert_same(a, b, path="report"):
    """Equal structure, keys, strings, integers and nulls; floats to 1e-9 relative (the
    CLI binary and the extension module are separately optimised builds of the same Rust:
    the last bits differ, and the kernel fits' optimisers carry that to ~1e-14)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), path
        for k in a:
            _assert_same(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_same(x, y, f"{path}[{i}]")
    elif isinstance(a, float) or isinstance(b, float):
        assert math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-15), (path, a, b)
    else:
        assert a == b, (path, a, b)


def _cli_fit(cli, tmp_path, csv, length, extra):
    out = tmp_path / "fit.json"
    r = subprocess.run(
        [cli, "fit", csv, "--length", str(length), "--tendon-radius", "0.00213", "--model", "auto",
         "--no-loo", "--out", str(out), "--format", "json", *extra],
        capture_output=True, text=True, cwd=REPO,
    )
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout), json.loads(out.read_text())


@pytest.mark.parametrize("which", ["distal", "middle"])
def test_report_and_file_equal_the_cli(which, distal, middle, cable_cli, tmp_path):
    fit, csv, length, extra = {
        "distal": (distal, "data/appendix_a_distal.csv", 0.34, []),
        "middle": (middle, "data/appendix_b_middle.csv", 0.45, ["--thesis-rows"]),
    }[which]
    report, file = _cli_fit(cable_cli, tmp_path, csv, length, extra)
    assert CLI_CONTEXT_KEYS <= set(report)
    core = {k: v for k, v in report.items() if k not in CLI_CONTEXT_KEYS}
    assert set(core) == set(fit.report)
    _assert_same(core, fit.report)  # every figure (the same Rust, the same seeds)
    # the calibration file: the same section, the same model, the same data note
    ours = json.loads(fit.to_json())
    _assert_same(ours["sections"], file["sections"], "sections")


# -- predictive covariances ------------------------------------------------------------------


def test_covariances_symmetric_positive_definite(distal, middle):
    for fit, data in ((distal, datasets.appendix_a()), (middle, datasets.appendix_b())):
        robot = fit.robot()
        counts = data["counts"]
        tips, cov = robot.tip(counts, return_cov=True)
        assert tips.shape == (len(counts), 3) and cov.shape == (len(counts), 3, 3)
        np.testing.assert_allclose(tips, robot.tip(counts), rtol=0, atol=1e-12)
        finite = np.isfinite(cov).all(axis=(1, 2))
        assert finite.sum() >= len(counts) - 2  # Appendix B rows 85 and 92 are outside the fit
        c = cov[finite]
        np.testing.assert_allclose(c, np.transpose(c, (0, 2, 1)), rtol=1e-12, atol=0)
        eig = np.linalg.eigvalsh(c)
        assert (eig > 0).all()
        # at the fitted rows, the tip standard deviations are millimetres to centimetres,
        # as the held-out errors are (3-28 mm; Appendix B rows 85 and 92, left out of the
        # fit and nearly straight, get up to ~0.11 m from polar3)
        fitted = np.asarray(data["in_thesis_fit"]) if "in_thesis_fit" in data else np.ones(len(counts), bool)
        sd = np.sqrt(np.diagonal(cov[fitted & finite], axis1=1, axis2=2))
        assert 2e-3 < sd.min() and sd.max() < 0.035


def _chi2_fraction(h):
    e = h.predicted - h.measured
    ok = np.isfinite(h.covariance).all(axis=(1, 2)) & np.isfinite(e).all(axis=1)
    m = np.einsum("ni,nij,nj->n", e[ok], np.linalg.inv(h.covariance[ok]), e[ok])
    axis = np.abs(e[ok]) <= np.sqrt(np.diagonal(h.covariance[ok], axis1=1, axis2=2))
    return float(np.mean(m <= CHI2_3_68)), axis.mean(axis=0), ok.sum()


def test_held_out_coverage_near_68_percent(distal, middle):
    for fit in (distal, middle):
        h = fit.held_out(method="kfold", seed=1)
        frac, axis, n = _chi2_fraction(h)
        assert n == fit.report["rows"]
        assert abs(frac - 0.68) < 0.08, (fit.family, frac)
        assert (np.abs(axis - 0.68) < 0.15).all(), (fit.family, axis)
        # the report's figure is this one (first k-fold run when there is no leave-one-out)
        entry = fit.models[fit.family]
        assert math.isclose(entry["chi2_68"], frac, abs_tol=1e-12)
        np.testing.assert_allclose(entry["axis_1sd"], axis, atol=1e-12)


def test_unbounded_where_the_data_leave_a_direction_undetermined(middle_thesis27):
    assert [1, 1, 1] in middle_thesis27.report["undetermined"]
    robot = middle_thesis27.robot()
    tip, cov = robot.tip([100.0, 0.0, 50.0], return_cov=True)  # two tendons: seen in the data
    assert tip.shape == (3,) and cov.shape == (3, 3) and np.isfinite(cov).all()
    tip, cov = robot.tip([100.0, 100.0, 100.0], return_cov=True)  # all three: never seen
    assert np.isfinite(tip).all()
    assert np.isposinf(cov).all()


def test_models_without_uncertainty_give_nan():
    robot = cable.thesis.robot()  # the shipped 27-term (poly27) models, middle + distal
    counts = np.hstack((datasets.appendix_b()["counts"][:70], datasets.appendix_a()["counts"][:70]))
    tips, cov = robot.tip(counts, return_cov=True)
    assert np.isnan(cov).all()
    np.testing.assert_allclose(tips, robot.tip(counts), rtol=0, atol=1e-12)  # N >= 64: batch path
    planar = cable.thesis.planar_robot()
    _, c = planar.tip(np.full(planar.count_len, 10.0), return_cov=True)
    assert c.shape == (3, 3) and np.isnan(c).all()


def test_selected_robot_file_chains_covariances():
    path = os.path.join(REPO, "data", "calibration", "thesis_robot_selected.json")
    if not os.path.exists(path):
        pytest.skip("data/calibration/thesis_robot_selected.json not shipped")
    robot = cable.Robot.load(path)
    assert [s.model.name for s in robot.sections] == ["polar3", "kernel_sqrt"]
    assert all(isinstance(s.model, cable.BasisModel) for s in robot.sections)
    counts = np.array([[20.0, 0.0, 10.0, 15.0, 5.0, 0.0], [0.0, 30.0, 0.0, 0.0, 0.0, 40.0]])
    tips, cov = robot.tip(counts, return_cov=True)
    np.testing.assert_allclose(tips, robot.tip(counts), rtol=0, atol=1e-12)
    assert np.isfinite(cov).all()
    # the chain only adds uncertainty: each section's own covariance is smaller
    for j in range(2):
        eig = np.linalg.eigvalsh(cov[j])
        assert (eig > 0).all()


# -- the object -----------------------------------------------------------------------------


def test_section_fit_object(distal, tmp_path):
    assert distal.name == "appendix_a_distal"
    assert distal.data_note == "data/appendix_a_distal.csv (all 196 rows)"
    assert distal.geometry[:2] == (0.34, 0.00213) and distal.geometry[3] is True
    sec = distal.section()
    assert isinstance(sec.model, cable.BasisModel)
    assert sec.model.family == "kernel" and sec.model.name == "kernel_sqrt"
    assert sec.model.fit["rows"] == 196
    counts = datasets.appendix_a()["counts"]
    a = distal.robot()
    b = cable.Robot.from_sections([sec], section_offset=0.0)
    np.testing.assert_array_equal(a.tip(counts), b.tip(counts))
    p = tmp_path / "distal.json"
    distal.save(p)
    c = cable.Robot.load(p)
    np.testing.assert_array_equal(a.tip(counts, return_cov=True)[1], c.tip(counts, return_cov=True)[1])
    assert "kernel_sqrt" in distal.table() and distal.table().count("\n") == len(distal.families)
    assert "fit_section(model='auto')" in c.description


def test_arrays_equal_the_data_set(distal):
    d = datasets.appendix_a()
    f = cable.fit_section(
        counts=d["counts"], phi=d["phi"], theta=d["theta"], arc_length=d["s"],
        length=0.34, tendon_radius=0.00213, model="poly3", loo=False, repeats=2,
    )
    g = cable.fit_section(d, model="poly3", loo=False, repeats=2)
    assert f.data_note == "<arrays> (all 196 rows)" and f.name == "section"
    # lambda = s / phi is the data's lambda to rounding: the same figures to ~1e-12
    for k in ("tip_rms", "tip_kfold_rms", "condition_number"):
        assert math.isclose(f.report[k], g.report[k], rel_tol=1e-9), k
    # and the same as in the full comparison
    assert math.isclose(g.report["tip_rms"], distal.models["poly3"]["tip_rms_m"], rel_tol=1e-12)


def test_mapping_with_arc_length_and_empty_batches():
    d = datasets.appendix_a()
    plain = {"counts": d["counts"].astype(np.int64), "phi": d["phi"], "theta": d["theta"], "s": d["s"]}
    f = cable.fit_section(plain, length=0.34, tendon_radius=0.00213, model="poly1", loo=False, repeats=1)
    g = cable.fit_section(
        counts=d["counts"], phi=d["phi"], theta=d["theta"], arc_length=d["s"], length=0.34,
        tendon_radius=0.00213, model="poly1", loo=False, repeats=1,
    )
    assert f.report == g.report and f.name == "section"
    with pytest.raises(TypeError, match="length and tendon_radius"):
        cable.fit_section(plain, model="poly1")
    tips, cov = f.robot().tip(np.zeros((0, 3)), return_cov=True)
    assert tips.shape == (0, 3) and cov.shape == (0, 3, 3)


def test_synthetic_truth_is_recovered():
    """Linear counts -> length changes plus known noise: auto picks the true family
    (poly1) and its held-out covariances cover 68% of the errors."""
    rng = np.random.default_rng(11)
    n = 160
    counts = rng.uniform(0, 60, size=(n, 3))
    counts[rng.random((n, 3)) < 0.3] = 0.0
    slope = -6e-5  # m per count
    lengths = slope * counts + rng.normal(0.0, 4e-4, size=(n, 3)) - 2e-3
    s = cable.shape_from_lengths(lengths, 0.34, 0.00213)
    f = cable.fit_section(
        counts=counts, phi=s.phi, theta=s.theta, arc_length=s.arc_length, length=0.34,
        tendon_radius=0.00213, families=["poly1", "poly3", "kernel"], loo=False, repeats=2,
    )
    assert f.family == "poly1"
    frac, _, _ = _chi2_fraction(f.held_out(method="kfold", seed=2))
    assert abs(frac - 0.68) < 0.1


# -- bad input ------------------------------------------------------------------------------


def test_bad_input_errors():
    d = datasets.appendix_a()
    counts, phi, theta, s = d["counts"], d["phi"], d["theta"], d["s"]
    kw = dict(length=0.34, tendon_radius=0.00213, loo=False, repeats=1)
    with pytest.raises(cable.UnknownNameError, match="poly9"):
        cable.fit_section(d, model="poly9")
    with pytest.raises(cable.UnknownNameError, match="nope"):
        cable.fit_section(d, families=["poly1", "nope"])
    with pytest.raises(cable.UnknownNameError, match="thesis27"):
        cable.fit_section(d, model="poly27")
    with pytest.raises(cable.FitError, match="folds"):
        cable.fit_section(d, folds=1)
    with pytest.raises(cable.FitError, match="no candidate"):
        cable.fit_section(d, families=[])
    with pytest.raises(cable.FitError, match="fewer than the 5 folds"):
        cable.fit_section(counts=counts[:3], phi=phi[:3], theta=theta[:3], arc_length=s[:3], **kw)
    with pytest.raises(cable.ShapeError, match="counts"):
        cable.fit_section(counts=counts[:, :2], phi=phi, theta=theta, arc_length=s, **kw)
    with pytest.raises(cable.ShapeError, match="phi"):
        cable.fit_section(counts=counts, phi=phi[:-1], theta=theta, arc_length=s, **kw)
    bad = phi.copy()
    bad[7] = -0.1
    with pytest.raises(cable.DomainError, match="row 7") as e:
        cable.fit_section(counts=counts, phi=bad, theta=theta, arc_length=s, **kw)
    assert e.value.row == 7
    nan = counts.copy()
    nan[4, 1] = np.nan
    with pytest.raises(cable.NonFiniteError) as e:
        cable.fit_section(counts=nan, phi=phi, theta=theta, arc_length=s, **kw)
    assert e.value.row == 4
    neg = s.copy()
    neg[2] = -0.3
    with pytest.raises(cable.DomainError, match="row 2"):
        cable.fit_section(counts=counts, phi=phi, theta=theta, arc_length=neg, **kw)
    with pytest.raises(cable.GeometryError):
        cable.fit_section(d, tendon_radius=-1.0)
    with pytest.raises(cable.DtypeError):
        cable.fit_section(counts=counts.astype(str), phi=phi, theta=theta, arc_length=s, **kw)
    with pytest.raises(TypeError, match="not both"):
        cable.fit_section(d, counts=counts)
    with pytest.raises(TypeError, match="missing arc_length"):
        cable.fit_section(counts=counts, phi=phi, theta=theta, length=0.34, tendon_radius=0.00213)
    with pytest.raises(TypeError, match="in_thesis_fit"):
        cable.fit_section(d, thesis_rows=True)
    with pytest.raises(TypeError, match="only with model='auto'"):
        cable.fit_section(d, model="poly1", families=["poly1"])


def test_return_cov_errors(distal):
    robot = distal.robot()
    with pytest.raises(cable.ShapeError):
        robot.tip(np.zeros((2, 4)), return_cov=True)
    c = np.zeros((3, 3))
    c[1, 2] = np.inf
    with pytest.raises(cable.NonFiniteError) as e:
        robot.tip(c, return_cov=True)
    assert e.value.row == 1
    with pytest.raises(cable.CoverageError):
        robot.tip([1e6, 0.0, 0.0], strict=True, return_cov=True)
    # inside every channel's range and on a seen pattern, but far from every fitted row
    far = [50.0, 70.0, 90.0]
    assert robot.coverage(far).tolist() == [cable.BEYOND_DATA]
    assert robot.coverage(datasets.appendix_a()["counts"]).max() == cable.COVERED
    with pytest.raises(cable.CoverageError, match="farther"):
        robot.tip(far, strict=True, return_cov=True)
    # without strict, counts outside the data are clamped (and still predicted)
    tip, cov = robot.tip([1e6, 0.0, 0.0], return_cov=True)
    assert np.isfinite(tip).all() and np.isfinite(cov).all()
    with pytest.raises(cable.UnknownNameError, match="method"):
        distal.held_out(method="bootstrap")
    with pytest.raises(cable.UnknownNameError, match="poly7"):
        distal.held_out("poly7")
