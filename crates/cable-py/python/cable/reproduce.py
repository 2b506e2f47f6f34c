"""Reproduces the thesis' Chapter 6 comparisons from the shipped data.

    python -m cable.reproduce --out DIR

writes PNG figures of model against measurement (curvature, bending and plane angles,
tip coordinates) for the distal section (Appendix A), the middle section (Appendix B)
and the two-section cable, plus ``summary.md`` with the numbers. Needs matplotlib
(``pip install cable[plot]``).

The models are least-squares fits of the 27-term model (eq. 5.38); "fit" is the
training prediction, "leave-one-out" what the model fitted without a row predicts for
it. The two-section comparison pairs row i of the middle data with row i of the distal
data, as listing D.8 does: the thesis has no two-section measurement, so it is
SYNTHETIC and labelled so.
"""

from __future__ import annotations

import argparse
import math
import os
import sys

import numpy as np

import cable
from cable import datasets, thesis
from cable.errors import DomainError

__all__ = ["main", "compute"]

_MEASURED = dict(color="k", marker="o", ms=3, lw=0, label="measured")
_FIT = dict(color="C0", marker=".", ms=4, lw=0.8, label="model (fit)")
_LOO = dict(color="C1", marker="x", ms=3, lw=0, label="model (leave-one-out)")


def _shapes(pred, length, radius):
    """Shapes of (N, 4) model outputs; rows with no valid shape are NaN."""
    n = pred.shape[0]
    out = {k: np.full(n, np.nan) for k in ("curvature", "phi", "theta", "arc_length")}
    ok = np.all(np.isfinite(pred), axis=1)
    while True:
        idx = np.flatnonzero(ok)
        try:
            s = cable.shape_from_lengths(pred[idx, 1:], length, radius, compression=pred[idx, 0])
        except DomainError as e:  # a prediction with no physical shape
            ok[idx[e.row]] = False
            continue
        for k in out:
            out[k][idx] = getattr(s, k)
        return out


def _tips(shapes, offset=thesis.SECTION_OFFSET):
    """(N, 3) tip of one section's shapes, or of chained sections given (N, S) arrays."""
    phi, theta, s = (np.atleast_1d(shapes[k]) for k in ("phi", "theta", "arc_length"))
    single = phi.ndim == 1
    if single:
        phi, theta, s = phi[:, None], theta[:, None], s[:, None]
    ok = np.all(np.isfinite(phi) & np.isfinite(theta) & np.isfinite(s), axis=1)
    out = np.full((phi.shape[0], 3), np.nan)
    out[ok] = cable.shape_poses(phi[ok], theta[ok], s[ok], offset)[:, -1, :3, 3]
    return out


def _wrap_to(theta, ref):
    """theta shifted by multiples of 2 pi to lie within pi of ref (for display)."""
    return ref + (theta - ref + np.pi) % (2 * np.pi) - np.pi


def _rms(x):
    x = np.asarray(x, dtype=np.float64)
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x**2))) if x.size else float("nan")


def _section(name, ds, length):
    counts = ds["counts"]
    targets = ds.targets()
    model = cable.PolyModel.fit(counts, targets)
    fit = _shapes(model.predict(counts), length, thesis.TENDON_RADIUS)
    loo = _shapes(model.loo_predict(counts, targets), length, thesis.TENDON_RADIUS)
    measured = {"curvature": 1.0 / ds["lambda_"], "phi": ds["phi"], "theta": ds["theta"], "arc_length": ds["s"]}
    return {
        "name": name,
        "rows": ds["row"],
        "counts": counts,
        "model": model,
        "measured": measured,
        "fit": fit,
        "loo": loo,
        "tip_measured": _tips(measured),
        "tip_fit": _tips(fit),
        "tip_loo": _tips(loo),
    }


def compute():
    """All numbers and series of the reproduction, without plotting (a dict)."""
    a = datasets.appendix_a()
    b = datasets.appendix_b()
    keep = b["in_thesis_fit"]
    b_fit = datasets.Dataset(b.name, b.source, b.length, b.tendon_radius, {k: v[keep] for k, v in b.items()})
    distal = _section("distal", a, thesis.DISTAL_LENGTH)
    middle = _section("middle", b_fit, thesis.MIDDLE_LENGTH)
    n = min(len(middle["rows"]), len(distal["rows"]))

    def pair(kind):
        return {
            k: np.column_stack((middle[kind][k][:n], distal[kind][k][:n]))
            for k in ("phi", "theta", "arc_length")
        }

    robot = thesis.robot()
    counts2 = np.hstack((middle["counts"][:n], distal["counts"][:n]))
    two = {
        "rows": np.arange(1, n + 1),
        "tip_measured": _tips(pair("measured")),
        "tip_fit": robot.tip(counts2),
        "tip_loo": _tips(pair("loo")),
        "tip_fit_from_shapes": _tips(pair("fit")),
    }
    return {"distal": distal, "middle": middle, "two_section": two, "rust": thesis.reproduction()}


def _clip(ax, keep, extra):
    """Y limits from the arrays in ``keep`` (measured and fit); points of ``extra``
    (leave-one-out) beyond them are counted in a note instead of squashing the axes."""
    v = np.concatenate([np.ravel(a) for a in keep])
    v = v[np.isfinite(v)]
    lo, hi = float(v.min()), float(v.max())
    pad = 0.08 * (hi - lo or 1.0)
    lo, hi = lo - pad, hi + pad
    ax.set_ylim(lo, hi)
    e = np.ravel(extra)
    off = int(np.sum(np.isfinite(e) & ((e < lo) | (e > hi))))
    if off:
        ax.text(0.01, 0.95, f"{off} leave-one-out point(s) off scale", transform=ax.transAxes,
                fontsize=8, va="top", color="C1")


def _plot_shapes(plt, sec, path, dpi):
    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    x = sec["rows"]
    m, f, l = sec["measured"], sec["fit"], sec["loo"]
    deg = 180 / np.pi
    series = [
        ("curvature (1/m)", m["curvature"], f["curvature"], l["curvature"]),
        ("bending angle phi (deg)", m["phi"] * deg, f["phi"] * deg, l["phi"] * deg),
        (
            "plane angle theta (deg)",
            m["theta"] * deg,
            _wrap_to(f["theta"], m["theta"]) * deg,
            _wrap_to(l["theta"], m["theta"]) * deg,
        ),
    ]
    for ax, (label, mv, fv, lv) in zip(axes, series):
        ax.plot(x, mv, **_MEASURED)
        ax.plot(x, fv, **_FIT)
        ax.plot(x, lv, **_LOO)
        _clip(ax, (mv, fv), lv)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("data row (printed order)")
    src = "Appendix A" if sec["name"] == "distal" else "Appendix B (124 rows the thesis fitted)"
    fig.suptitle(f"{sec['name'].capitalize()} section, {src}: 27-term model vs measurement")
    fig.text(0.5, 0.005, "model theta shown within 180 deg of the measured value", ha="center", fontsize=8)
    fig.tight_layout(rect=(0, 0.02, 1, 1))
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def _plot_tips(plt, x, meas, fit, loo, title, path, dpi, note=None):
    fig, axes = plt.subplots(4, 1, figsize=(10, 9.5), sharex=True)
    for i, c in enumerate("xyz"):
        ax = axes[i]
        ax.plot(x, meas[:, i] * 1e3, **_MEASURED)
        ax.plot(x, fit[:, i] * 1e3, **_FIT)
        ax.plot(x, loo[:, i] * 1e3, **_LOO)
        _clip(ax, (meas[:, i] * 1e3, fit[:, i] * 1e3), loo[:, i] * 1e3)
        ax.set_ylabel(f"tip {c} (mm)")
        ax.grid(alpha=0.3)
    ef = np.linalg.norm(fit - meas, axis=1) * 1e3
    el = np.linalg.norm(loo - meas, axis=1) * 1e3
    axes[3].plot(x, ef, color="C0", marker=".", ms=4, lw=0.8, label=f"fit, RMS {_rms(ef):.1f} mm")
    axes[3].plot(x, el, color="C1", marker="x", ms=3, lw=0, label=f"leave-one-out, RMS {_rms(el):.1f} mm")
    _clip(axes[3], (ef, np.zeros(1)), el)
    axes[3].set_ylabel("tip error (mm)")
    axes[3].grid(alpha=0.3)
    axes[3].legend(loc="upper right", fontsize=8)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("data row")
    fig.suptitle(title)
    if note:
        fig.text(0.5, 0.005, note, ha="center", fontsize=8, color="C3")
    fig.tight_layout(rect=(0, 0.02, 1, 1))
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def _plot_errors(plt, res, path, dpi):
    fig, ax = plt.subplots(figsize=(8, 5))
    for key, label, col in (("distal", "distal", "C0"), ("middle", "middle", "C2"), ("two_section", "two-section (synthetic)", "C3")):
        r = res[key]
        for kind, ls in (("fit", "-"), ("loo", "--")):
            e = np.sort(np.linalg.norm(r[f"tip_{kind}"] - r["tip_measured"], axis=1) * 1e3)
            e = e[np.isfinite(e)]
            ax.plot(e, np.arange(1, e.size + 1) / e.size, ls, color=col,
                    label=f"{label}, {'fit' if kind == 'fit' else 'leave-one-out'}")
    ax.set_xscale("log")
    ax.set_xlabel("tip position error (mm)")
    ax.set_ylabel("fraction of rows")
    ax.set_title("Tip error distributions: 27-term models vs measurement")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def _shape_backbone(phi, theta, s, k):
    """(N, 1 + S k, 3) points along chained shapes given as (N, S) arrays (m)."""
    n, ns = phi.shape
    pts = [np.zeros((n, 3))]
    for j in range(ns):
        for i in range(1, k + 1):
            f = i / k
            p, t, a = phi[:, : j + 1].copy(), theta[:, : j + 1], s[:, : j + 1].copy()
            p[:, j] *= f
            a[:, j] *= f
            pts.append(cable.shape_poses(p, t, a, thesis.SECTION_OFFSET)[:, -1, :3, 3])
    return np.stack(pts, axis=1)


def _plot_3d(plt, res, path, dpi):
    from cable.plot import plot_backbone, plot_robot

    robot = thesis.robot()
    d, m = res["distal"], res["middle"]
    pick = [0, 20, 40, 60, 80, 100, 120]
    counts = np.hstack((m["counts"][pick], d["counts"][pick]))
    fig = plt.figure(figsize=(7, 7))
    ax = fig.add_subplot(projection="3d")
    mm, dm = m["measured"], d["measured"]
    meas = _shape_backbone(
        *(np.column_stack((mm[key][pick], dm[key][pick])) for key in ("phi", "theta", "arc_length")), 30
    )
    plot_backbone(meas, ax=ax, colors=["0.3"], ls="--", lw=1, label="measured (chained)")
    plot_robot(robot, counts, ax=ax, points_per_section=30, colors=["C0", "C1"])
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(
        "Two-section cable, model (middle C0, distal C1) vs measured (dashed)\n"
        "for 7 paired data rows: SYNTHETIC pairing of separate experiments"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def _summary(res):
    rust = res["rust"]
    deg = 180 / np.pi
    lines = [
        "# cable: reproduction of the thesis' Chapter 6 comparisons",
        "",
        f"cable {cable.__version__}; data: {rust.get('data', 'the embedded copy of data/')}. "
        "Models: 27-term quadratics (eq. 5.38) fitted by least squares. "
        "*fit* = training prediction, *LOO* = leave-one-out prediction.",
        "",
        "## Appendix C refit",
        "",
        "| section | rows | rank | condition number | undetermined monomials | printed cells compared | matching the printed digits | max rel. diff |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c in rust["appendix_c"]:
        lines.append(
            f"| {c['section']} | {c['rows']} | {c['rank']} | {c['condition_number']:.4g} | {len(c['undetermined'])} "
            f"| {c['cells_compared']} | {c['cells_matching']} | {c['max_rel_diff']:.2e} |"
        )
    lines += [
        "",
        "## Model vs measurement, per section",
        "",
        "RMS over the rows of the model's error against the measured shape.",
        "",
        "| section | rows | curvature fit / LOO (1/m) | phi fit / LOO (deg) | theta fit / LOO (deg) | tip fit / LOO (mm) | tip LOO median (mm) |",
        "|---|---|---|---|---|---|---|",
    ]
    for key in ("distal", "middle"):
        s = res[key]
        m, f, lo = s["measured"], s["fit"], s["loo"]
        dth = lambda t: (t - m["theta"] + np.pi) % (2 * np.pi) - np.pi  # noqa: E731
        ef = np.linalg.norm(s["tip_fit"] - s["tip_measured"], axis=1)
        el = np.linalg.norm(s["tip_loo"] - s["tip_measured"], axis=1)
        lines.append(
            f"| {key} | {len(s['rows'])} "
            f"| {_rms(f['curvature'] - m['curvature']):.3f} / {_rms(lo['curvature'] - m['curvature']):.3f} "
            f"| {_rms(f['phi'] - m['phi']) * deg:.2f} / {_rms(lo['phi'] - m['phi']) * deg:.2f} "
            f"| {_rms(dth(f['theta'])) * deg:.2f} / {_rms(dth(lo['theta'])) * deg:.2f} "
            f"| {_rms(ef) * 1e3:.1f} / {_rms(el) * 1e3:.1f} | {np.nanmedian(el) * 1e3:.1f} |"
        )
    lines += ["", "Cross-check with the Rust side (`cable-cli reproduce`):", ""]
    for t in rust["tip_errors"]:
        lev = ", ".join(f"row {r} ({h:.3f})" for r, h in t["high_leverage_rows"][:3])
        lines.append(
            f"- {t['section']}: tip RMS fit {t['train_rms_m'] * 1e3:.1f} mm, LOO {t['cv_rms_m'] * 1e3:.1f} mm, "
            f"LOO median {t['cv_median_m'] * 1e3:.1f} mm; highest leverage: {lev}."
        )
    two = res["two_section"]
    ef = np.linalg.norm(two["tip_fit"] - two["tip_measured"], axis=1)
    el = np.linalg.norm(two["tip_loo"] - two["tip_measured"], axis=1)
    rt = rust["two_section"]
    lines += [
        "",
        "## Two-section cable (SYNTHETIC)",
        "",
        f"{rt['pairing']}. No two-section measurement exists in the thesis; the 'measured' tip "
        "chains the two measured shapes by eq. 5.46 with the -40 deg inter-section rotation.",
        "",
        "| rows | tip RMS fit (mm) | tip RMS LOO (mm) | Rust fit / LOO (mm) |",
        "|---|---|---|---|",
        f"| {len(two['rows'])} | {_rms(ef) * 1e3:.1f} | {_rms(el) * 1e3:.1f} "
        f"| {rt['train_rms_m'] * 1e3:.1f} / {rt['cv_rms_m'] * 1e3:.1f} |",
        "",
        "## Planar constants (listings D.1-D.3)",
        "",
        "| set | listing | rows | m printed | m refit | rel. diff | n printed | n refit | rel. diff |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for p in rust["planar"]:
        lines.append(
            f"| {p['set']} | {p['listing']} | {p['rows']} | {p['m_printed']:.4g} | {p['m_fit']:.5g} | {p['m_rel_diff'] * 100:+.2f}% "
            f"| {p['n_printed']:.4g} | {p['n_fit']:.5g} | {p['n_rel_diff'] * 100:+.2f}% |"
        )
    dm = rust["distal_mean"]
    lines += [
        "",
        f"Distal means: m3 printed {dm['m_printed']:.4g}, refit {dm['m_fit']:.5g}; "
        f"n3 printed {dm['n_printed']:.4g}, refit {dm['n_fit']:.5g} (m per count).",
        "",
        "## Figures",
        "",
    ]
    for name, what in _FIGURES:
        lines.append(f"- `{name}`: {what}")
    lines.append("")
    return "\n".join(lines)


_FIGURES = [
    ("distal_shape.png", "distal curvature, bending angle, plane angle: model vs Appendix A"),
    ("distal_tip.png", "distal tip x, y, z and tip error: model vs Appendix A"),
    ("middle_shape.png", "middle curvature, bending angle, plane angle: model vs Appendix B"),
    ("middle_tip.png", "middle tip x, y, z and tip error: model vs Appendix B"),
    ("two_section_tip.png", "two-section tip x, y, z and tip error (SYNTHETIC pairing)"),
    ("tip_errors.png", "distributions of the tip errors"),
    ("cable_3d.png", "the two-section cable drawn in 3D for a few configurations"),
]


def main(argv=None):
    """Command line entry point: ``python -m cable.reproduce --out DIR``. Returns the
    exit status."""
    parser = argparse.ArgumentParser(prog="python -m cable.reproduce", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, help="directory for the PNG figures and summary.md")
    parser.add_argument("--dpi", type=int, default=110, help="figure resolution (default 110)")
    args = parser.parse_args(argv)
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("python -m cable.reproduce needs matplotlib: pip install 'cable[plot]'", file=sys.stderr)
        return 2
    os.makedirs(args.out, exist_ok=True)
    res = compute()
    out = lambda name: os.path.join(args.out, name)  # noqa: E731
    for key in ("distal", "middle"):
        s = res[key]
        _plot_shapes(plt, s, out(f"{key}_shape.png"), args.dpi)
        src = "Appendix A" if key == "distal" else "Appendix B"
        _plot_tips(
            plt, s["rows"], s["tip_measured"], s["tip_fit"], s["tip_loo"],
            f"{key.capitalize()} section tip in its base frame, model vs {src}", out(f"{key}_tip.png"), args.dpi,
        )
    t = res["two_section"]
    _plot_tips(
        plt, t["rows"], t["tip_measured"], t["tip_fit"], t["tip_loo"],
        "Two-section cable tip (middle + distal), model vs chained measurements: SYNTHETIC pairing",
        out("two_section_tip.png"), args.dpi,
        note="SYNTHETIC: row i of Appendix B paired with row i of Appendix A (listing D.8); no two-section measurement exists",
    )
    _plot_errors(plt, res, out("tip_errors.png"), args.dpi)
    _plot_3d(plt, res, out("cable_3d.png"), args.dpi)
    with open(out("summary.md"), "w", encoding="utf-8") as f:
        f.write(_summary(res))
    for name, _ in _FIGURES + [("summary.md", "")]:
        print(out(name))
    return 0


if __name__ == "__main__":
    sys.exit(main())
