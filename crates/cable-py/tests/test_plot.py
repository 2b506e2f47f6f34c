"""cable.plot and python -m cable.reproduce (need the plot extra: matplotlib)."""

import subprocess
import sys

import numpy as np
import pytest

import cable
from cable import thesis

mpl = pytest.importorskip("matplotlib")
mpl.use("Agg")


def test_plot_robot_one_and_many():
    import matplotlib.pyplot as plt

    from cable.plot import plot_backbone, plot_robot

    r = thesis.robot()
    ax = plot_robot(r, [10, 0, 5, 0, 20, 3], points_per_section=5, frames=True)
    assert ax.name == "3d"
    # 2 section lines + 6 frame axes
    assert len(ax.lines) == 2 + 2 * 3
    ax2 = plot_robot(r, np.array([[10, 0, 5, 0, 20, 3], [0, 30, 0, 10, 0, 0], [0, 0, 0, 0, 0, 0]]))
    assert len(ax2.lines) == 3 * 2
    ax3 = plot_backbone(r.backbone(np.zeros((2, 6)), points_per_section=4), label="straight")
    assert len(ax3.lines) == 2
    with pytest.raises(cable.ShapeError):
        plot_backbone(np.zeros((3, 2)))
    with pytest.raises(cable.ShapeError):
        plot_backbone(np.zeros((8, 3)), sections=3)
    plt.close("all")


def test_reproduce_writes_figures_and_summary(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "cable.reproduce", "--out", str(tmp_path), "--dpi", "40"],
        capture_output=True, text=True, timeout=300,
    )
    assert r.returncode == 0, r.stderr
    names = ["distal_shape.png", "distal_tip.png", "middle_shape.png", "middle_tip.png",
             "two_section_tip.png", "tip_errors.png", "cable_3d.png"]
    for n in names:
        data = (tmp_path / n).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000, n
    md = (tmp_path / "summary.md").read_text()
    assert "| distal | 196 | 27 |" in md and "| middle | 124 | 19 |" in md
    assert "SYNTHETIC" in md
    for n in names:
        assert n in md


def test_reproduce_numbers_agree_with_the_rust_report():
    from cable.reproduce import compute

    res = compute()
    rust = res["rust"]
    for sec in ("distal", "middle"):
        s = res[sec]
        e = np.linalg.norm(s["tip_fit"] - s["tip_measured"], axis=1)
        want = next(t for t in rust["tip_errors"] if t["section"] == sec)
        assert np.sqrt(np.mean(e**2)) == pytest.approx(want["train_rms_m"], rel=1e-9)
        el = np.linalg.norm(s["tip_loo"] - s["tip_measured"], axis=1)
        assert np.sqrt(np.mean(el**2)) == pytest.approx(want["cv_rms_m"], rel=1e-6)
    two = res["two_section"]
    np.testing.assert_allclose(two["tip_fit"], two["tip_fit_from_shapes"], atol=1e-9)
    e = np.linalg.norm(two["tip_fit"] - two["tip_measured"], axis=1)
    assert np.sqrt(np.mean(e**2)) == pytest.approx(rust["two_section"]["train_rms_m"], rel=1e-6)
