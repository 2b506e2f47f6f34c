"""Alternatives explored for issue 6 and not kept (numpy prototype, not part of the build).

Run: python3 -m venv /tmp/v && /tmp/v/bin/pip install numpy scipy
     OMP_NUM_THREADS=1 /tmp/v/bin/python crates/cable-calib/experiments/alternatives.py

Every figure is a leave-one-out RMS tip error (mm) with everything fitted inside each fold
(the rotation offset too). The families that were kept live in crates/cable-calib/src/selection.
"""
import csv
import itertools
import os

import numpy as np
from scipy.optimize import minimize_scalar

ROOT = os.path.join(os.path.dirname(__file__), "..", "..", "..")
R = 0.00213
B = np.radians([0.0, 120.0, 240.0])


def load(which):
    f, L0 = (("appendix_a_distal.csv", 0.34) if which == "distal" else ("appendix_b_middle.csv", 0.45))
    rows = list(csv.DictReader(open(os.path.join(ROOT, "data", f))))
    rows = [r for r in rows if r.get("in_thesis_fit", "true") == "true"]
    S = np.array([[float(r[f"sigma{i}"]) for i in (1, 2, 3)] for r in rows])
    phi = np.radians([float(r["phi_deg"]) for r in rows])
    lam = np.array([float(r["lambda_cm"]) for r in rows]) / 100
    th = np.radians([float(r["theta_deg"]) for r in rows])
    s = np.where(phi == 0, L0, lam * phi)
    return S, np.c_[s - L0, phi * np.cos(th), phi * np.sin(th)], L0


def tip(Y, L0):
    s, phi = L0 + Y[:, 0], np.hypot(Y[:, 1], Y[:, 2])
    sinc = np.sinc(phi / 2 / np.pi)
    A, Bf = 0.5 * sinc**2, sinc * np.cos(phi / 2)
    return np.c_[s * A * Y[:, 1], s * A * Y[:, 2], s * Bf]


def shape_from_tip(P, L0):
    """The constant-curvature arc from the base (tangent z) through tip P."""
    x, y, z = P.T
    rp = np.hypot(x, y)
    phi = 2 * np.arctan2(rp, z)
    th = np.arctan2(y, x)
    chord = np.sqrt(rp**2 + z**2)
    s = np.where(phi > 1e-12, chord * (phi / 2) / np.where(phi > 1e-12, np.sin(phi / 2), 1.0), chord)
    return np.c_[s - L0, phi * np.cos(th), phi * np.sin(th)]


def poly(S, deg):
    cols = [np.ones(len(S))]
    for d in range(1, deg + 1):
        for c in itertools.combinations_with_replacement(range(3), d):
            cols.append(np.prod(S[:, list(c)], axis=1))
    return np.column_stack(cols)


def loo(fit_predict, S, Y, L0, space=lambda Y: Y, back=lambda T: T):
    P, T, pred = tip(Y, L0), space(Y), np.zeros((len(S), 3))
    for i in range(len(S)):
        tr = np.arange(len(S)) != i
        pred[i] = back(fit_predict(S[tr], T[tr], S[[i]]))[0]
    e = np.linalg.norm(tip(pred, L0) - P, axis=1) * 1e3
    return np.sqrt(np.mean(e**2)), np.median(e)


def ols(deg, warp=lambda S: S):
    def fp(Str, Ttr, Ste):
        sc = np.abs(warp(Str)).max(0)
        sc[sc == 0] = 1
        beta = np.linalg.lstsq(poly(warp(Str) / sc, deg), Ttr, rcond=None)[0]
        return poly(warp(Ste) / sc, deg) @ beta
    return fp


def polar2(Y):  # (e, phi, sqrt(phi) direction): magnitude and direction learned apart
    phi = np.hypot(Y[:, 1], Y[:, 2])
    return np.c_[Y[:, 0], phi, Y[:, 1] / np.sqrt(np.maximum(phi, 1e-12)), Y[:, 2] / np.sqrt(np.maximum(phi, 1e-12))]


def from_polar2(T):
    th = np.arctan2(T[:, 3], T[:, 2])
    phi = np.maximum(T[:, 1], 0)
    return np.c_[T[:, 0], phi * np.cos(th), phi * np.sin(th)]


def robust(deg, nu=4.0):  # Student-t errors by iteratively reweighted least squares
    def fp(Str, Ttr, Ste):
        sc = np.abs(Str).max(0)
        X = poly(Str / sc, deg)
        w = np.ones(len(X))
        for _ in range(30):
            beta = np.linalg.lstsq(X * np.sqrt(w)[:, None], Ttr * np.sqrt(w)[:, None], rcond=None)[0]
            Rr = Ttr - X @ beta
            Sig = (Rr * w[:, None]).T @ Rr / len(X)
            w = (nu + 3) / (nu + np.einsum("ij,jk,ik->i", Rr, np.linalg.inv(Sig), Rr))
        return poly(Ste / sc, deg) @ beta
    return fp


def tendon(deg, fit_offset, L0):
    """Constrained: tendon i's count drives a bend along tendon i's direction (rotated by a
    fitted offset delta), u = sum_i h_i(sigma_i) (cos, sin)(b_i + delta); e = sum_i g_i(sigma_i)."""
    def design(S, d):
        n = len(S)
        cx, cy = [np.ones(n), np.zeros(n)], [np.zeros(n), np.ones(n)]
        for i in range(3):
            for p in range(1, deg + 1):
                v = (S[:, i] / 100) ** p
                cx.append(v * np.cos(B[i] + d))
                cy.append(v * np.sin(B[i] + d))
        Xe = np.column_stack([np.ones(n)] + [(S[:, i] / 100) ** p for i in range(3) for p in range(1, deg + 1)])
        return np.r_[np.column_stack(cx), np.column_stack(cy)], Xe

    def fit(S, Y, d):
        Xu, Xe = design(S, d)
        return (np.linalg.lstsq(Xu, np.r_[Y[:, 1], Y[:, 2]], rcond=None)[0], np.linalg.lstsq(Xe, Y[:, 0], rcond=None)[0])

    def pred(S, d, bu, be):
        Xu, Xe = design(S, d)
        u = Xu @ bu
        return np.c_[Xe @ be, u[: len(S)], u[len(S):]]

    def fp(Str, Ytr, Ste):
        d = 0.0
        if fit_offset:
            P = tip(Ytr, L0)
            loss = lambda d: np.sum((tip(pred(Str, d, *fit(Str, Ytr, d)), L0) - P) ** 2)
            grid = np.radians(np.arange(-60, 61, 2.5))
            g0 = grid[np.argmin([loss(g) for g in grid])]
            d = minimize_scalar(loss, bounds=(g0 - 0.05, g0 + 0.05), method="bounded").x
        return pred(Ste, d, *fit(Str, Ytr, d))
    return fp


if __name__ == "__main__":
    sqrt1 = lambda S: np.sqrt(S + 1) - 1
    for which in ("distal", "middle"):
        S, Y, L0 = load(which)
        print(f"\n{which}: {len(S)} rows (LOO RMS, median; mm)")
        print("  poly3, shape (s-L0, u)            %.1f %.1f" % loo(ols(3), S, Y, L0))
        print("  poly3, tip position                %.1f %.1f" % loo(ols(3), S, Y, L0, lambda Y: tip(Y, L0),
                                                                  lambda T: shape_from_tip(T, L0)))
        print("  poly3, polar (phi, direction)      %.1f %.1f" % loo(ols(3), S, Y, L0, polar2, from_polar2))
        print("  poly3, sqrt(count + 1) - 1 warp    %.1f %.1f" % loo(ols(3, sqrt1), S, Y, L0))
        print("  poly3, Student-t (nu = 4) IRLS     %.1f %.1f" % loo(robust(3), S, Y, L0))
        for deg in (1, 2, 3):
            a = loo(tendon(deg, False, L0), S, Y, L0)
            b = loo(tendon(deg, True, L0), S, Y, L0)
            print(f"  tendon-constrained deg {deg}: offset 0 {a[0]:.1f}, fitted offset {b[0]:.1f}")
