"""cable.datasets: the shipped data in SI units, against the CSV text in data/."""

import csv
import io
import math
import os

import numpy as np
import pytest

import cable
from cable import datasets

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))
DEG, CM = math.pi / 180, 0.01


def parse(text):
    return list(csv.DictReader(io.StringIO(text)))


def test_embedded_text_is_the_single_copy_in_data():
    for name, file in [
        ("appendix_a", "appendix_a_distal.csv"),
        ("appendix_b", "appendix_b_middle.csv"),
        ("appendix_c_distal", "appendix_c_distal.csv"),
        ("planar_middle_left", "planar_middle_left.csv"),
    ]:
        path = os.path.join(REPO, "data", file)
        if not os.path.exists(path):
            pytest.skip("not run from a checkout")
        with open(path, encoding="utf-8") as f:
            assert datasets.csv_text(name) == f.read()


@pytest.mark.parametrize("which, rows, length", [("a", 196, 0.34), ("b", 126, 0.45)])
def test_spatial_sets_in_si_units(which, rows, length):
    ds = datasets.appendix_a() if which == "a" else datasets.appendix_b()
    assert isinstance(ds, datasets.Dataset) and ds.num_rows == rows
    assert ds.length == length and ds.tendon_radius == 0.00213
    keys = ["row", "sigma1", "sigma2", "sigma3", "counts", "phi", "lambda_", "theta", "s"]
    if which == "b":
        keys.append("in_thesis_fit")
    assert list(ds) == keys and len(ds) == len(keys)
    text = parse(datasets.csv_text("appendix_a" if which == "a" else "appendix_b"))
    np.testing.assert_array_equal(ds["row"], [int(r["row"]) for r in text])
    np.testing.assert_allclose(ds["phi"], [float(r["phi_deg"]) * DEG for r in text], rtol=1e-15)
    np.testing.assert_allclose(ds["lambda_"], [float(r["lambda_cm"]) * CM for r in text], rtol=1e-15)
    np.testing.assert_allclose(ds["theta"], [float(r["theta_deg"]) * DEG for r in text], rtol=1e-15)
    for i in range(3):
        np.testing.assert_array_equal(ds[f"sigma{i + 1}"], [float(r[f"sigma{i + 1}"]) for r in text])
    np.testing.assert_array_equal(ds["counts"], np.column_stack([ds["sigma1"], ds["sigma2"], ds["sigma3"]]))
    np.testing.assert_allclose(ds["s"], ds["lambda_"] * ds["phi"], rtol=1e-15)
    assert ds["phi"].dtype == np.float64 and ds["counts"].shape == (rows, 3)
    assert np.all(ds["phi"] > 0) and np.all(ds["phi"] < np.pi / 2)


def test_appendix_b_thesis_rows():
    b = datasets.appendix_b()
    flags = b["in_thesis_fit"]
    assert flags.dtype == np.bool_ and flags.sum() == 124
    np.testing.assert_array_equal(b["row"][~flags], [85, 92])
    # the un-swapped columns: radii in metres, angles below 20 degrees
    assert b["lambda_"].min() > 1.0 and b["phi"].max() < 20 * DEG


def test_planar_sets():
    assert datasets.planar_names() == ["distal_left", "distal_right", "middle_right", "middle_left"]
    rows = {"distal_left": 7, "distal_right": 7, "middle_right": 7, "middle_left": 4}
    for name in datasets.planar_names():
        ds = datasets.planar(name)
        assert list(ds) == ["sigma", "phi", "lambda_", "s"] and ds.num_rows == rows[name]
        text = parse(datasets.csv_text(f"planar_{name}"))
        np.testing.assert_allclose(ds["s"], [float(r["s_cm"]) * CM for r in text], rtol=1e-15)
        np.testing.assert_allclose(ds["phi"], [float(r["phi_deg"]) * DEG for r in text], rtol=1e-15)
        # the first row is the straight cable: lambda infinite, s = L0
        assert ds["sigma"][0] == 0 and np.isinf(ds["lambda_"][0]) and ds["s"][0] == pytest.approx(ds.length)
    assert datasets.planar("planar_distal_left").name == "planar_distal_left"
    assert datasets.printed_planar("middle_right") == (-1.329e-05, -0.000236)


def test_appendix_c_matrices():
    d = datasets.appendix_c("distal")
    m = datasets.appendix_c("middle")
    assert d.shape == m.shape == (27, 4)
    assert np.isnan(d).sum() == 5 and not np.isnan(m).any()
    assert d[0, 1] == -6.89e-05 and m[0, 0] == -0.0030884


def test_unknown_names():
    for call in (
        lambda: datasets.planar("nope"),
        lambda: datasets.appendix_c("base"),
        lambda: datasets.csv_text("nope"),
        lambda: datasets.printed_planar("nope"),
    ):
        with pytest.raises(cable.UnknownNameError) as e:
            call()
        assert isinstance(e.value, LookupError) and "known:" in str(e.value)


def test_mapping_behaviour():
    ds = datasets.appendix_a()
    assert "phi" in ds and "sigma" not in ds
    with pytest.raises(KeyError):
        ds["sigma"]
    assert dict(ds).keys() == set(ds.keys())
    with pytest.raises(KeyError):
        datasets.planar("distal_left").targets()
