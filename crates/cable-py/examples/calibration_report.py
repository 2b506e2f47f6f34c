"""The figure and the held-out uncertainty figures of docs/calibration-report.md.

    python crates/cable-py/examples/calibration_report.py --out docs/figures

For the distal (Appendix A, all 196 rows) and middle (Appendix B, the thesis' 124 rows)
sections, fits the thesis' 27-term model (``thesis27``: least squares with its
coefficient covariance) and the family ``cable.fit_section(model="auto")`` chooses,
takes every row's leave-one-out prediction (the model refitted without the row, as in
the report's LOO column) with its predictive covariance, and draws predicted against
measured tip coordinates with 1-sigma error bars: ``calibration_heldout.png``. Prints
the leave-one-out RMS, the chi-squared 68% coverage (share of rows with
e' C^-1 e <= 3.53) and the per-axis 1-sigma coverage of each, as Markdown.

Needs matplotlib (``pip install cable[plot]``). Takes a few minutes (the auto selection
with 5-fold x 5 repeats, then leave-one-out of two families per section).
"""

from __future__ import annotations

import argparse
import os

import numpy as np

import cable
from cable import datasets

CHI2_3_68 = 3.5267  # 68% point of chi-squared with 3 degrees of freedom


def coverage(h):
    """(chi2 68% fraction, per-axis 1-sigma fractions (3,), rows counted)."""
    e = h.predicted - h.measured
    ok = np.isfinite(h.covariance).all(axis=(1, 2)) & np.isfinite(e).all(axis=1)
    m = np.einsum("ni,nij,nj->n", e[ok], np.linalg.inv(h.covariance[ok]), e[ok])
    sd = np.sqrt(np.diagonal(h.covariance[ok], axis1=1, axis2=2))
    return float(np.mean(m <= CHI2_3_68)), (np.abs(e[ok]) <= sd).mean(axis=0), int(ok.sum())


def compute():
    """Per section: the auto fit and the leave-one-out predictions of thesis27 and of the
    chosen family."""
    out = {}
    for label, data, kw in (
        ("distal (Appendix A, 196 rows)", datasets.appendix_a(), {}),
        ("middle (Appendix B, 124 rows)", datasets.appendix_b(), {"thesis_rows": True}),
    ):
        # the choice needs no leave-one-out (it is made on repeated 5-fold)
        auto = cable.fit_section(data, loo=False, **kw)
        held = {f: auto.held_out(f, method="loo") for f in ("thesis27", auto.family)}
        out[label] = (auto, held)
    return out


def table(results):
    lines = [
        "| section | model | LOO tip RMS (mm) | LOO median (mm) | chi2 68% | 1-sigma x / y / z |",
        "|---|---|---|---|---|---|",
    ]
    for label, (auto, held) in results.items():
        for fam, h in held.items():
            err = np.linalg.norm(h.predicted - h.measured, axis=1)
            frac, axis, n = coverage(h)
            name = fam if fam != auto.family else f"{fam} (auto)"
            lines.append(
                f"| {label.split(' (')[0]} | {name} | {np.sqrt(np.nanmean(err**2)) * 1e3:.1f} | "
                f"{np.nanmedian(err) * 1e3:.1f} | {frac:.2f} (n = {n}) | "
                + " / ".join(f"{a:.2f}" for a in axis)
                + " |"
            )
    return "\n".join(lines)


def figure(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(results), 3, figsize=(13, 8.6), constrained_layout=True)
    styles = [
        dict(color="C1", marker="x", ms=3.5, elinewidth=0.6, alpha=0.55),
        dict(color="C0", marker="o", ms=2.8, elinewidth=0.6, alpha=0.75),
    ]
    for r, (label, (auto, held)) in enumerate(results.items()):
        for c, axis in enumerate("xyz"):
            ax = axes[r, c]
            lo, hi = np.inf, -np.inf
            for (fam, h), st in zip(held.items(), styles):
                meas = h.measured[:, c] * 1e3
                pred = h.predicted[:, c] * 1e3
                sd = np.sqrt(h.covariance[:, c, c]) * 1e3
                err = np.linalg.norm(h.predicted - h.measured, axis=1)
                rms = np.sqrt(np.nanmean(err**2)) * 1e3
                frac, ax_cov, _ = coverage(h)
                name = f"{fam} (auto)" if fam == auto.family else f"{fam} (thesis basis)"
                ax.errorbar(
                    meas, pred, yerr=sd, lw=0, capsize=0,
                    label=f"{name}: LOO {rms:.1f} mm, 1$\\sigma$ {ax_cov[c]:.2f}", **st,
                )
                lo, hi = min(lo, np.nanmin(meas)), max(hi, np.nanmax(meas))
            pad = 0.08 * (hi - lo)
            ax.plot([lo - pad, hi + pad], [lo - pad, hi + pad], "k-", lw=0.7)
            ax.set_xlim(lo - pad, hi + pad)
            # a few thesis27 predictions are far off (rows of leverage near 1): keep the
            # axes on the measured range and say how many fall outside
            ax.set_ylim(lo - 3 * pad, hi + 3 * pad)
            outside = sum(
                int(np.sum((h.predicted[:, c] * 1e3 < lo - 3 * pad) | (h.predicted[:, c] * 1e3 > hi + 3 * pad)))
                for h in held.values()
            )
            if outside:
                ax.text(0.98, 0.02, f"{outside} off scale", transform=ax.transAxes, ha="right", va="bottom",
                        fontsize=7)
            ax.set_xlabel(f"measured tip {axis} (mm)")
            ax.set_ylabel(f"predicted tip {axis} (mm), leave-one-out")
            ax.legend(fontsize=7, loc="upper left")
            if c == 0:
                ax.set_title(label, loc="left", fontsize=10)
    fig.suptitle(
        "Held-out (leave-one-out) tip predictions against the measured shapes, with 1-sigma "
        "predictive error bars", fontsize=11,
    )
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="docs/figures", help="directory for calibration_heldout.png")
    args = p.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    results = compute()
    for label, (auto, _) in results.items():
        print(f"## {label}: auto chose {auto.family}\n\n```\n{auto.table()}\n```\n")
    print(table(results))
    path = os.path.join(args.out, "calibration_heldout.png")
    figure(results, path)
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
