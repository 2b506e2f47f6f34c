"""cable.PolyModel and cable.fit_planar: the thesis numbers through the Python API, and
the fits against independent numpy least squares."""

import csv
import io

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import cable
import reference as ref
from cable import datasets, thesis


def measured_targets(ds, length):
    """Targets of listing D.6 through the public API: eq. 5.20-5.22 then 5.23-5.25."""
    observed = cable.lengths_from_shape(ds["phi"], ds["theta"], ds["s"], length, thesis.TENDON_RADIUS)
    c, modeled = cable.split_compression(observed)
    return np.column_stack((c, modeled))


def middle_rows():
    b = datasets.appendix_b()
    keep = b["in_thesis_fit"]
    return {k: v[keep] for k, v in b.items()}


def printed_cells(which):
    """(k, column, printed value, unit in the last printed digit) of legible cells."""
    text = datasets.csv_text(f"appendix_c_{which}")
    out = []
    for row in csv.DictReader(io.StringIO(text)):
        k = int(row["k"]) - 1
        for j, col in enumerate(("c", "l1", "l2", "l3")):
            cell = row[col].strip()
            if not cell:
                continue
            mant, _, exp = cell.lower().partition("e")
            decimals = len(mant.split(".")[1]) if "." in mant else 0
            out.append((k, j, float(cell), 10.0 ** (int(exp or 0) - decimals)))
    return out


@pytest.fixture(scope="module")
def distal():
    a = datasets.appendix_a()
    t = measured_targets(a, thesis.DISTAL_LENGTH)
    return a["counts"], t, cable.PolyModel.fit(a["counts"], t)


@pytest.fixture(scope="module")
def middle():
    b = middle_rows()
    t = measured_targets(b, thesis.MIDDLE_LENGTH)
    return b["counts"], t, cable.PolyModel.fit(b["counts"], t)


def test_distal_refit_reproduces_appendix_c(distal):
    _, _, model = distal
    assert model.rows == 196 and model.rank == 27 and model.undetermined == []
    assert model.coefficients.shape == (27, 4) and model.coefficients.dtype == np.float64
    cells = printed_cells("distal")
    assert len(cells) == 103  # 108 minus 5 illegible
    for k, j, printed, ulp in cells:
        fitted = model.coefficients[k, j]
        assert abs(fitted - printed) <= 0.51 * ulp, f"a({k + 1}) column {j}: {fitted} vs printed {printed}"


def test_middle_refit_has_rank_19_and_reproduces_the_determined_cells(middle):
    _, _, model = middle
    assert model.rows == 124
    assert model.rank == 19
    want = [(p1, p2, p3) for p1 in range(3) for p2 in range(3) for p3 in range(3) if p1 and p2 and p3]
    assert model.undetermined == want and len(want) == 8
    for p1, p2, p3 in want:
        np.testing.assert_array_equal(model.coefficients[9 * p1 + 3 * p2 + p3], 0.0)
    checked = 0
    for k, j, printed, ulp in printed_cells("middle"):
        if (k // 9, (k // 3) % 3, k % 3) in want:
            continue  # the thesis' never-moved random start values
        assert abs(model.coefficients[k, j] - printed) <= 0.51 * ulp, f"a({k + 1}) column {j}"
        checked += 1
    assert checked == 76


def test_shipped_robot_carries_the_same_fits(distal, middle):
    r = thesis.robot()
    assert [s.name for s in r.sections] == ["middle", "distal"]
    # the same fit; the targets differ in the last bits (the Rust side computes them
    # from lambda and phi, the test from s = lambda phi)
    for sec, (_, _, model) in zip(r.sections, (middle, distal)):
        np.testing.assert_allclose(sec.model.coefficients, model.coefficients, rtol=1e-9, atol=1e-20)
    assert r.sections[0].model.rank == 19
    assert r.sections[1].model.rank == 27


def test_dataset_targets_helper_matches(distal):
    np.testing.assert_array_equal(datasets.appendix_a().targets(), distal[1])


def _numpy_fit(counts, targets):
    scale = np.abs(counts).max(axis=0)
    x = ref.poly_design(counts / scale)
    beta, *_ = np.linalg.lstsq(x, targets, rcond=None)
    return x, beta


@pytest.mark.parametrize("which", ["distal", "middle"])
def test_fit_equals_numpy_least_squares(which, distal, middle):
    counts, targets, model = distal if which == "distal" else middle
    x, beta = _numpy_fit(counts, targets)
    fitted = x @ beta
    # fitted values are unique even where coefficients are not (middle: rank 19)
    np.testing.assert_allclose(model.predict(counts), fitted, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ref.poly_design(counts) @ model.coefficients, fitted, rtol=0, atol=1e-11)
    rms = np.sqrt(np.mean((targets - fitted) ** 2, axis=0))
    np.testing.assert_allclose(model.rms, rms, rtol=1e-8)
    assert np.linalg.matrix_rank(x) == model.rank
    np.testing.assert_array_equal(model.count_range, np.column_stack((counts.min(axis=0), counts.max(axis=0))))


def test_leverage_and_leave_one_out_against_brute_force(distal, middle):
    for counts, targets, model in (distal, middle):
        x, _ = _numpy_fit(counts, targets)
        hat = np.einsum("ij,ji->i", x, np.linalg.pinv(x))
        np.testing.assert_allclose(model.leverage(counts), hat, atol=1e-8)
        loo = np.empty_like(targets)
        for i in range(len(counts)):
            keep = np.arange(len(counts)) != i
            b, *_ = np.linalg.lstsq(x[keep], targets[keep], rcond=None)
            loo[i] = x[i] @ b
        got = model.loo_predict(counts, targets)
        ok = hat < 1 - 1e-6
        # rows with leverage near 1 amplify rounding: compare relative to the residual
        np.testing.assert_allclose(got[ok], loo[ok], rtol=0, atol=1e-6)
        cv = np.sqrt(np.mean((loo - targets) ** 2, axis=0))
        np.testing.assert_allclose(model.cv_rms, cv, rtol=1e-3)
        assert model.cv_rms.shape == (4,) and model.rms.shape == (4,)


def test_coverage_codes(middle):
    _, _, model = middle
    hi = model.count_range[:, 1]
    codes = model.coverage([[1, 2, 0], [10, 10, 10], [hi[0] + 1, 0, 0], [0, 0, 0], [0, 0, 4]])
    assert codes.dtype == np.uint8
    np.testing.assert_array_equal(
        codes, [cable.COVERED, cable.UNSEEN_PATTERN, cable.OUTSIDE_RANGE, cable.UNSEEN_PATTERN, cable.COVERED]
    )
    # Appendix B never pulls all three tendons, and has no straight row
    assert model.active_channel_sets == [[1], [2], [1, 2], [3], [1, 3], [2, 3]]


def test_loaded_model_has_summary_but_no_fit_data():
    m = thesis.robot().sections[1].model
    assert m.rank == 27 and m.rows == 196
    assert np.all(np.isfinite(m.cv_rms))
    with pytest.raises(cable.FitError, match="fitted"):
        m.leverage([[0, 0, 0]])


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(30, 120))
def test_fit_recovers_an_exact_polynomial(seed, n):
    g = np.random.default_rng(seed)
    counts = g.integers(0, 60, size=(n, 3)).astype(float)
    if np.linalg.matrix_rank(ref.poly_design(counts / 60)) < 27:
        return
    coef = g.normal(size=(27, 4)) * (1e-3 / 60.0 ** (np.arange(27)[:, None] % 7))
    y = ref.poly_design(counts) @ coef
    model = cable.PolyModel.fit(counts, y)
    assert model.rank == 27
    np.testing.assert_allclose(model.predict(counts), y, rtol=0, atol=1e-9 * np.abs(y).max())
    assert np.all(model.rms <= 1e-9 * np.abs(y).max())


@pytest.mark.parametrize("name", ["distal_left", "distal_right", "middle_left", "middle_right"])
def test_planar_slopes_match_the_listings(name):
    ds = datasets.planar(name)
    m, n = cable.fit_planar(ds["sigma"], ds["phi"], ds["s"], ds.length, ds.tendon_radius)
    # numpy, from listings D.1-D.3
    dl = -1.5 * ds["phi"] * ds.tendon_radius
    c = ds["s"] - ds.length - dl / 3
    x = ds["sigma"]
    assert m == pytest.approx((x @ dl) / (x @ x), rel=1e-12)
    assert n == pytest.approx((x @ c) / (x @ x), rel=1e-12)
    pm, pn = datasets.printed_planar(name)
    # the middle-right set misses its printed constants by 0.5% and 1% (data/README.md)
    tol = 0.02 if name == "middle_right" else 5e-4
    assert m == pytest.approx(pm, rel=tol)
    assert n == pytest.approx(pn, rel=tol)


def test_distal_planar_means_match_section_5_1_1():
    slopes = [cable.fit_planar(d["sigma"], d["phi"], d["s"], d.length, d.tendon_radius)
              for d in (datasets.planar("distal_left"), datasets.planar("distal_right"))]
    m3, n3 = np.mean(slopes, axis=0)
    assert m3 == pytest.approx(-3.648e-5, rel=2e-4)
    assert n3 == pytest.approx(-4.12e-4, rel=2e-4)


def test_planar_model_predicts(rng):
    p = cable.PlanarModel(-3.648e-5, -4.12e-4)
    c = rng.integers(0, 100, size=(10, 3))
    y = p.predict(c)
    np.testing.assert_allclose(y[:, 0], -4.12e-4 * c.sum(axis=1))
    np.testing.assert_allclose(y[:, 1:], -3.648e-5 * c)
