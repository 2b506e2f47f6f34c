"""Independent numpy implementations of the thesis equations, for the tests.

Written from the equations as printed (not from the Rust code): eq. 5.2-5.4 for the
shape of the default tendon layout, a linear solve of eqs. 5.20-5.22 for other layouts,
eq. 5.45 as the explicit product of its five elementary transforms, eq. 5.46 as matrix
products, and eq. 5.38 from its exponent table.
"""

from __future__ import annotations

import numpy as np

DEFAULT_ANGLES = np.array([0.0, 2 * np.pi / 3, 4 * np.pi / 3])


def shape_default_layout(l, length, r):
    """Eqs. 5.2-5.4 (with atan2, listing D.6): (phi, theta, s) of (N, 3) observed changes."""
    l1, l2, l3 = l[:, 0], l[:, 1], l[:, 2]
    q = l1**2 + l2**2 + l3**2 - l1 * l2 - l2 * l3 - l1 * l3
    phi = 2 * np.sqrt(np.maximum(q, 0)) / (3 * r)
    theta = np.arctan2(np.sqrt(3) * (l3 - l2), l2 + l3 - 2 * l1)
    s = length + (l1 + l2 + l3) / 3
    return phi, theta, s


def shape_any_layout(l, length, r, b):
    """Solves l_i = e - r ux cos b_i - r uy sin b_i (eqs. 5.20-5.22) for (e, ux, uy)."""
    m = np.column_stack((np.ones(3), -r * np.cos(b), -r * np.sin(b)))
    e, ux, uy = np.linalg.solve(m, l.T)
    return np.hypot(ux, uy), np.arctan2(uy, ux), length + e


def lengths_lambda_form(phi, theta, s, length, r, b=DEFAULT_ANGLES):
    """Eq. 5.20-5.22 as printed: l_i = phi (lambda - r cos(theta - b_i)) - L0, with the
    straight limit s - L0."""
    phi, theta, s = (np.asarray(x, dtype=float) for x in (phi, theta, s))
    out = np.empty((phi.size, 3))
    for i in range(3):
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = s / phi
            bent = phi * (lam - r * np.cos(theta - b[i])) - length
        out[:, i] = np.where(phi == 0, s - length, bent)
    return out


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def rot_y(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1.0]])


def trans_x(d):
    t = np.eye(4)
    t[0, 3] = d
    return t


def trans_z(d):
    t = np.eye(4)
    t[2, 3] = d
    return t


def arc_transform(phi, theta, s):
    """Eq. 5.44/5.45: R_z(theta) P_x(lambda) R_y(phi) P_x(-lambda) R_z^T(theta), as five
    explicit 4x4 matrix products; a straight arc is a translation by s along z."""
    if phi == 0:
        return trans_z(s)
    lam = s / phi
    return rot_z(theta) @ trans_x(lam) @ rot_y(phi) @ trans_x(-lam) @ rot_z(-theta)


def chain(phis, thetas, ss, offset):
    """Eq. 5.46: T_1 R_z(offset) T_2 R_z(offset) ...; returns the frame after each section."""
    t = np.eye(4)
    out = []
    for j, (p, th, s) in enumerate(zip(phis, thetas, ss)):
        if j > 0:
            t = t @ rot_z(offset)
        t = t @ arc_transform(p, th, s)
        out.append(t)
    return out


def poly_design(counts):
    """The 27 monomials of eq. 5.38 in Appendix C order: term k = 9 p1 + 3 p2 + p3."""
    counts = np.asarray(counts, dtype=float)
    cols = []
    for p1 in range(3):
        for p2 in range(3):
            for p3 in range(3):
                cols.append(counts[:, 0] ** p1 * counts[:, 1] ** p2 * counts[:, 2] ** p3)
    return np.column_stack(cols)


def section_outputs(section, counts):
    """(N, 4) c, l1, l2, l3 of a cable.Section's model, evaluated in numpy."""
    m = section.model
    if hasattr(m, "coefficients"):
        return poly_design(counts) @ m.coefficients
    return np.column_stack((m.n * counts.sum(axis=1), m.m * counts))


def robot_frames(robot, counts):
    """(N, S, 4, 4) section end frames of a cable.Robot, all in numpy: model, then
    eqs. 5.2-5.4 (or the layout solve), then eq. 5.45 and 5.46 products."""
    counts = np.asarray(counts, dtype=float)
    secs = robot.sections
    shapes = []
    for j, sec in enumerate(secs):
        y = section_outputs(sec, counts[:, 3 * j : 3 * j + 3])
        observed = y[:, 1:] + y[:, :1]
        shapes.append(shape_any_layout(observed, sec.length, sec.tendon_radius, np.array(sec.tendon_angles)))
    out = np.empty((counts.shape[0], len(secs), 4, 4))
    for i in range(counts.shape[0]):
        frames = chain(
            [shapes[j][0][i] for j in range(len(secs))],
            [shapes[j][1][i] for j in range(len(secs))],
            [shapes[j][2][i] for j in range(len(secs))],
            robot.section_offset,
        )
        out[i] = np.stack(frames)
    return out


def random_counts(robot, n, rng, scale=1.0):
    """Counts inside each section model's fitted range (planar models: 0..100), with at
    most two tendons of a section pulled at once, as in the thesis' data (the fitted
    quadratics extrapolate to unphysical shapes when all three pull hard)."""
    cols = []
    for sec in robot.sections:
        if hasattr(sec.model, "count_range"):
            lo, hi = sec.model.count_range[:, 0], sec.model.count_range[:, 1]
        else:
            lo, hi = np.zeros(3), np.full(3, 100.0)
        c = lo + (hi - lo) * scale * rng.random((n, 3))
        c[np.arange(n), rng.integers(0, 3, n)] = 0.0
        cols.append(c)
    return np.hstack(cols)
