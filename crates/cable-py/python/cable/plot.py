"""Drawing cables in 3D with matplotlib (an optional extra: ``pip install cable[plot]``).

Importing this module does not need matplotlib; calling a function does.
"""

from __future__ import annotations

import numpy as np

from cable._arrays import as_f64, integer
from cable.errors import DomainError, ShapeError

__all__ = ["plot_backbone", "plot_robot", "set_equal_3d"]


def _pyplot():
    try:
        import matplotlib.pyplot as plt
    except ImportError as e:  # pragma: no cover - exercised only without the extra
        raise ImportError("cable.plot needs matplotlib: pip install 'cable[plot]'") from e
    return plt


def _axes3d(ax):
    if ax is None:
        plt = _pyplot()
        fig = plt.figure(figsize=(6, 6))
        ax = fig.add_subplot(projection="3d")
    elif getattr(ax, "name", None) != "3d":
        raise DomainError("ax: expected a 3D axes (fig.add_subplot(projection='3d'))")
    return ax


def set_equal_3d(ax, points=None):
    """Gives a 3D axes equal scale on x, y, z (so arcs look like arcs).

    Args:
        ax: a matplotlib 3D axes.
        points: optional (..., 3) points (m) that must be in view; default the
            current limits.
    """
    if points is not None:
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        lo, hi = p.min(axis=0), p.max(axis=0)
    else:
        lims = np.array([ax.get_xlim3d(), ax.get_ylim3d(), ax.get_zlim3d()])
        lo, hi = lims[:, 0], lims[:, 1]
    centre = (lo + hi) / 2
    half = max(float((hi - lo).max()) / 2, 1e-3) * 1.05
    ax.set_xlim3d(centre[0] - half, centre[0] + half)
    ax.set_ylim3d(centre[1] - half, centre[1] + half)
    ax.set_zlim3d(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))
    return ax


def plot_backbone(points, ax=None, sections=None, colors=None, label=None, **line_kwargs):
    """Draws backbone polylines in 3D.

    Args:
        points: (M, 3) points (m) of one configuration, or (N, M, 3) of N
            configurations, as returned by :meth:`cable.Robot.backbone`.
        ax: a matplotlib 3D axes; a new figure when None.
        sections: the number of sections S, to colour each section (M = 1 + S k);
            one colour per configuration when None.
        colors: colours per section (with ``sections``) or per configuration.
        label: legend label of the first line.
        **line_kwargs: passed to ``ax.plot``.

    Returns:
        The axes.
    """
    p = as_f64(points, "points")
    if p.ndim == 2:
        p = p[np.newaxis]
    if p.ndim != 3 or p.shape[2] != 3:
        raise ShapeError(f"points: expected shape (M, 3) or (N, M, 3), got {p.shape}")
    ax = _axes3d(ax)
    n, m, _ = p.shape
    if sections is not None:
        sections = integer(sections, "sections")
        if sections < 1:
            raise DomainError(f"sections: expected >= 1, got {sections}")
        k, rem = divmod(m - 1, sections)
        if rem or k < 1:
            raise ShapeError(f"points: {m} points do not split into 1 + {sections} k")
    for i in range(n):
        if sections is None:
            c = None if colors is None else colors[i % len(colors)]
            ax.plot(p[i, :, 0], p[i, :, 1], p[i, :, 2], color=c, label=label if i == 0 else None, **line_kwargs)
            continue
        for j in range(sections):
            seg = p[i, j * k : (j + 1) * k + 1]
            c = None if colors is None else colors[j % len(colors)]
            ax.plot(
                seg[:, 0], seg[:, 1], seg[:, 2], color=c,
                label=label if (i == 0 and j == 0) else None, **line_kwargs,
            )
            ax.scatter(*seg[-1], color=c, s=8)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    set_equal_3d(ax, np.concatenate([p.reshape(-1, 3), np.zeros((1, 3))]))
    return ax


def plot_robot(robot, counts, ax=None, points_per_section=20, frames=False, colors=None, **line_kwargs):
    """Draws a robot in 3D for one or many configurations.

    Args:
        robot: a :class:`cable.Robot`.
        counts: (3 S,) encoder counts of one configuration or (N, 3 S) of N.
        ax: a matplotlib 3D axes; a new figure when None.
        points_per_section: points drawn per section.
        frames: also draw the end frame of each section (x red, y green, z blue).
        colors: one colour per section; matplotlib's cycle when None.
        **line_kwargs: passed to ``ax.plot``.

    Returns:
        The axes.
    """
    s = robot.n_sections
    c = as_f64(counts, "counts")
    if c.ndim == 1:
        c = c[np.newaxis]
    pts = robot.backbone(c, points_per_section=points_per_section)
    if colors is None:
        colors = [f"C{j}" for j in range(s)]
    ax = plot_backbone(pts, ax=ax, sections=s, colors=colors, **line_kwargs)
    if frames:
        poses = robot.section_poses(c)
        scale = 0.1 * float(np.abs(pts).max() or 1.0)
        for pose in poses.reshape(-1, 4, 4):
            o = pose[:3, 3]
            for axis, col in zip(range(3), ("r", "g", "b")):
                d = pose[:3, axis] * scale
                ax.plot([o[0], o[0] + d[0]], [o[1], o[1] + d[1]], [o[2], o[2] + d[2]], color=col, lw=1)
    ax.scatter([0], [0], [0], color="k", marker="s", s=20)
    return ax
