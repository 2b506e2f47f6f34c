#!/usr/bin/env python3
"""Check the CSV files in this directory against the numbers printed in the thesis.

Standalone; needs only numpy.  Run:  python3 data/verify_thesis_data.py [DATA_DIR]

What it checks (see README.md for the background):
  * every CSV has the agreed header, row count and numeric cells;
  * the planar listings agree with Tables 5.1 and 5.2 (values embedded below);
  * the planar slopes m, n (least squares through the origin) against the
    constants printed in listings D.1-D.3 and in section 5.1;
  * the Appendix C coefficient matrices against an ordinary least-squares refit
    of Appendix A (all 196 rows) and Appendix B (the 124 rows flagged
    in_thesis_fit=true), cell by cell, to the printed precision.

Prints a report and exits with status 1 if any check fails.
"""
import csv
import os
import sys
from decimal import Decimal

import numpy as np

HERE = sys.argv[1] if len(sys.argv) > 1 else os.path.dirname(os.path.abspath(__file__))
R_TENDON = 0.00213  # m, tendon radius used by the listings
L0 = {"distal": 0.34, "middle": 0.45}  # m, relaxed section lengths

failures = []


def check(ok, what):
    if not ok:
        failures.append(what)
        print("FAIL:", what)
    return ok


def load(name, header):
    path = os.path.join(HERE, name)
    with open(path, "rb") as f:
        raw = f.read()
    check(b"\r" not in raw, f"{name}: LF line endings only")
    rows = list(csv.reader(raw.decode("utf-8").split("\n")[:-1]))
    check(rows[0] == header, f"{name}: header {rows[0]} == {header}")
    check(all(len(r) == len(header) for r in rows[1:]), f"{name}: every row has {len(header)} fields")
    return [dict(zip(header, r)) for r in rows[1:]]


def num(s):
    return float(s)  # float() accepts "inf"


# ---------------------------------------------------------------- planar
PLANAR_H = ["sigma", "phi_deg", "lambda_cm", "s_cm"]
planar = {}
for name, sec, n_rows in [
    ("planar_distal_left", "distal", 7),
    ("planar_distal_right", "distal", 7),
    ("planar_middle_right", "middle", 7),
    ("planar_middle_left", "middle", 4),
]:
    rows = load(name + ".csv", PLANAR_H)
    check(len(rows) == n_rows, f"{name}: {n_rows} rows (got {len(rows)})")
    a = np.array([[num(r[c]) for c in PLANAR_H] for r in rows])
    check(a[0, 0] == 0 and a[0, 1] == 0 and np.isinf(a[0, 2]), f"{name}: first row is the straight one (0,0,inf)")
    check(np.all(np.isfinite(a[1:])), f"{name}: only the straight row has lambda=inf")
    check(a[0, 3] == 100 * L0[sec], f"{name}: straight-row s equals L0")
    # s = lambda*phi, to the printed rounding (0.05 cm slack for the 2-decimal values)
    s_calc = a[1:, 2] * np.radians(a[1:, 1])
    check(np.max(np.abs(s_calc - a[1:, 3])) < 0.05, f"{name}: s ~= lambda*phi")
    planar[name] = (sec, a)

# Tables 5.1 / 5.2 as printed (phi in rad there); Table 5.2's s=34 of the straight
# row is a misprint for 45 and is not compared.
TABLE_5_1 = [(0, 0, np.inf, 34), (14, 0.4794, 69.89, 33.52), (31, 0.6365, 51.76, 32.95),
             (57, 0.9070, 35.6, 32.29), (81, 1.0948, 28.05, 30.71), (107, 1.3175, 22.46, 29.59),
             (145, 1.5167, 18.612, 28.23)]
TABLE_5_2 = [(0, 0, np.inf, None), (37, 0.17, 260.64, 44.31), (55, 0.2754, 158.43, 43.63),
             (91, 0.3752, 113.89, 42.73), (118, 0.475, 88.9, 42.25), (126, 0.5365, 78.28, 41.99),
             (151, 0.6032, 68.67, 41.42)]
for name, table, tname in [("planar_distal_right", TABLE_5_1, "Table 5.1"),
                           ("planar_middle_right", TABLE_5_2, "Table 5.2")]:
    a = planar[name][1]
    ok = len(a) == len(table)
    for row, t in zip(a, table):
        ok &= row[0] == t[0] and row[2] == t[2] and (t[3] is None or row[3] == t[3])
        # the table's rad value is the listing's degrees rounded to <= 4 decimals
        dec = len(repr(float(t[1])).split(".")[1]) if t[1] else 4
        ok &= abs(round(np.radians(row[1]), dec) - t[1]) < 1e-12
    check(ok, f"{name} agrees with {tname}")

print("\nPlanar slope constants (least squares through the origin)")
print(f"{'set':22s} {'m printed':>11s} {'m refit':>12s} {'rel':>7s}   {'n printed':>11s} {'n refit':>12s} {'rel':>7s}")
PRINTED_MN = {  # listing D.1 / D.2 / D.3 (A1, B1)
    "planar_distal_left": (-3.415e-05, -0.000443, 0.0005),
    "planar_distal_right": (-3.881e-05, -0.000381, 0.0005),
    "planar_middle_right": (-1.329e-05, -0.000236, 0.02),  # known not to reproduce exactly
    "planar_middle_left": (-1.351e-05, -0.000207, 0.0005),
}
fit_mn = {}
for name, (sec, a) in planar.items():
    sg, ph, s = a[:, 0], np.radians(a[:, 1]), a[:, 3] / 100
    dl = -3 * ph * R_TENDON / 2
    c = s - L0[sec] - dl / 3
    m = np.sum(sg * dl) / np.sum(sg * sg)
    n = np.sum(sg * c) / np.sum(sg * sg)
    fit_mn[name] = (m, n)
    pm, pn, tol = PRINTED_MN[name]
    rm, rn = abs(m / pm - 1), abs(n / pn - 1)
    print(f"{name:22s} {pm:11.4g} {m:12.5g} {rm:7.2%}   {pn:11.4g} {n:12.5g} {rn:7.2%}")
    check(rm <= tol and rn <= tol, f"{name}: m, n reproduce the printed constants (tol {tol:.2%})")
m3 = (fit_mn["planar_distal_left"][0] + fit_mn["planar_distal_right"][0]) / 2
n3 = (fit_mn["planar_distal_left"][1] + fit_mn["planar_distal_right"][1]) / 2
print(f"{'distal mean (m3, n3)':22s} {-3.648e-5:11.4g} {m3:12.5g} {abs(m3 / -3.648e-5 - 1):7.2%}   "
      f"{-4.12e-4:11.4g} {n3:12.5g} {abs(n3 / -4.12e-4 - 1):7.2%}")
check(abs(m3 / -3.648e-5 - 1) < 5e-4 and abs(n3 / -4.12e-4 - 1) < 2e-3, "m3, n3 are the distal means")

# ---------------------------------------------------------------- 3D data
A_H = ["row", "sigma1", "sigma2", "sigma3", "phi_deg", "lambda_cm", "theta_deg"]
A = load("appendix_a_distal.csv", A_H)
B = load("appendix_b_middle.csv", A_H + ["in_thesis_fit"])
for name, rows, n in [("appendix_a_distal", A, 196), ("appendix_b_middle", B, 126)]:
    check(len(rows) == n, f"{name}: {n} rows (got {len(rows)})")
    check([r["row"] for r in rows] == [str(i) for i in range(1, n + 1)], f"{name}: rows numbered 1..{n}")
    try:
        arr = np.array([[float(r[c]) for c in A_H[1:]] for r in rows])
        check(np.all(np.isfinite(arr)), f"{name}: all cells finite")
        check(np.all(arr[:, :3] >= 0) and np.all(arr[:, :3] == np.round(arr[:, :3])), f"{name}: counts are non-negative integers")
        check(np.all((arr[:, 3] > 0) & (arr[:, 3] < 90)), f"{name}: 0 < phi_deg < 90")
        check(np.all(arr[:, 4] > 15), f"{name}: lambda_cm > 15 (radii, not angles)")
        check(np.all(np.abs(arr[:, 5]) <= 180), f"{name}: |theta_deg| <= 180")
    except ValueError as e:
        check(False, f"{name}: numeric cells ({e})")
excluded = [r for r in B if r["in_thesis_fit"] == "false"]
check([r["row"] for r in excluded] == ["85", "92"], "appendix_b_middle: in_thesis_fit=false exactly for rows 85 and 92")
check([(r["sigma1"], r["sigma2"], r["sigma3"], r["theta_deg"]) for r in excluded]
      == [("0", "0", "1", "-115"), ("0", "0", "2", "-130")], "rows 85/92 are (0,0,1)@-115 and (0,0,2)@-130")
check(all(r["in_thesis_fit"] in ("true", "false") for r in B), "in_thesis_fit is true/false")


def exps(k):  # 1-based k -> exponents of (s1, s2, s3), k-1 = 9 p1 + 3 p2 + p3
    return (k - 1) // 9, ((k - 1) // 3) % 3, (k - 1) % 3


def design(s):
    return np.stack([np.prod(s ** np.array(exps(k)), axis=1) for k in range(1, 28)], axis=1)


def targets(rows, l0):
    s = np.array([[float(r[c]) for c in ("sigma1", "sigma2", "sigma3")] for r in rows])
    phi = np.radians([float(r["phi_deg"]) for r in rows])
    lam = np.array([float(r["lambda_cm"]) for r in rows]) / 100
    th = np.radians([float(r["theta_deg"]) for r in rows])
    obs = np.stack([phi * (lam - R_TENDON * np.cos(th - 2 * np.pi * i / 3)) - l0 for i in range(3)], axis=1)
    c = obs.max(axis=1)
    return s, np.column_stack([c, obs - c[:, None]])


# ---------------------------------------------------------------- Appendix C
C_H = ["k", "p1", "p2", "p3", "c", "l1", "l2", "l3", "note"]
COLS = ["c", "l1", "l2", "l3"]
print("\nAppendix C refit (ordinary least squares)")
summary = {}
for sec, fname, data_rows, expect_rank in [
    ("distal", "appendix_c_distal.csv", A, 27),
    ("middle", "appendix_c_middle.csv", [r for r in B if r["in_thesis_fit"] == "true"], 19),
]:
    P = load(fname, C_H)
    check(len(P) == 27, f"{fname}: 27 rows")
    check(all((int(p["p1"]), int(p["p2"]), int(p["p3"])) == exps(int(p["k"])) and p["k"] == str(i + 1)
              for i, p in enumerate(P)), f"{fname}: k, p1, p2, p3 consistent")
    s, Y = targets(data_rows, L0[sec])
    X = design(s)
    coef, _, rank, _ = np.linalg.lstsq(X, Y, rcond=None)
    check(rank == expect_rank, f"{sec}: design rank {rank} == {expect_rank}")
    zero_cols = [k for k in range(1, 28) if not np.any(X[:, k - 1])]
    undet = [int(p["k"]) for p in P if p["note"].startswith("undetermined")]
    check(zero_cols == undet, f"{sec}: rows marked undetermined {undet} == all-zero design columns {zero_cols}")
    if sec == "middle":
        check(undet == [k for k in range(1, 28) if min(exps(k)) >= 1], "middle: undetermined rows are the s1*s2*s3 monomials")
        # a monomial with a zero column has no support anywhere in Appendix B either
        sB, _ = targets(B, L0[sec])
        check(not np.any(design(sB)[:, [k - 1 for k in undet]]), "middle: no Appendix B row has three nonzero counts")
    n_cells = n_round = 0
    max_rel = max_ulp = 0.0
    for p in P:
        k = int(p["k"])
        if k in undet:
            continue
        for j, col in enumerate(COLS):
            v = p[col]
            if v == "":
                print(f"  {sec} a({k}) {col}: illegible in the thesis; refit gives {coef[k - 1, j]:.3g}")
                continue
            d = Decimal(v)
            ulp = float(Decimal(1).scaleb(d.as_tuple().exponent))  # unit of the last printed digit
            diff = abs(coef[k - 1, j] - float(d))
            n_cells += 1
            n_round += diff <= 0.5 * ulp * (1 + 1e-9)
            max_rel = max(max_rel, diff / abs(float(d)))
            max_ulp = max(max_ulp, diff / ulp)
            check(diff <= ulp, f"{sec} a({k}) {col}: printed {v} vs refit {coef[k - 1, j]:.6g}")
    summary[sec] = (n_cells, n_round, max_rel, max_ulp)
    print(f"  {sec}: {len(data_rows)} rows, rank {rank}; {n_cells} printed cells compared, "
          f"{n_round} equal to the refit rounded to the printed digits; max relative difference "
          f"{max_rel:.2e}, max {max_ulp:.2f} units of the last printed digit")

# positive compression (c > 0) in the measured rows: reported, not rejected
for name, rows, l0 in [("appendix_a_distal", A, L0["distal"]), ("appendix_b_middle", B, L0["middle"])]:
    _, Y = targets(rows, l0)
    pos = [(rows[i]["row"], Y[i, 0]) for i in np.where(Y[:, 0] > 0)[0]]
    print(f"  {name}: rows with measured c > 0: " + (", ".join(f"{r} ({c * 1000:.2f} mm)" for r, c in pos) or "none"))

print()
if failures:
    print(f"{len(failures)} check(s) FAILED")
    sys.exit(1)
print("all checks passed")
