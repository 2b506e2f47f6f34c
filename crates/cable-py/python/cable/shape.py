"""Section shapes from tendon length changes and back (eqs. 5.1-5.6, 5.20-5.25).

Conventions (SI throughout): length changes are in metres and negative when a tendon
shortens; tendons sit at angles 0, 120, 240 degrees from the section's local x axis
unless ``tendon_angles`` says otherwise; the bending-plane angle theta is in
(-pi, pi], 0 for a straight section (whose radius is ``inf``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cable import _cable
from cable._arrays import angles, as_f64, rows, scalar, vectors
from cable.errors import ShapeError

__all__ = ["Shapes", "shape_from_lengths", "lengths_from_shape", "split_compression", "shape_poses"]


@dataclass(frozen=True, eq=False)
class Shapes:
    """Constant-curvature shapes of N sections (or N configurations x S sections).

    Every attribute is a float64 array of the same shape: (N,) from
    :func:`shape_from_lengths`, (N, S) from :meth:`cable.Robot.shapes`.

    Attributes:
        curvature: kappa = 1/lambda (1/m), 0 when straight.
        phi: bending angle phi = kappa * s (rad), >= 0.
        theta: bending-plane angle (rad) in (-pi, pi], 0 when straight.
        arc_length: arc length s (m).
        radius: radius of curvature lambda (m), ``inf`` when straight.
    """

    curvature: np.ndarray
    phi: np.ndarray
    theta: np.ndarray
    arc_length: np.ndarray
    radius: np.ndarray

    def __len__(self):
        return len(self.curvature)

    @property
    def shape(self):
        """The common shape of the arrays: (N,) or (N, S)."""
        return self.curvature.shape


def shape_from_lengths(lengths, length, tendon_radius, compression=None, tendon_angles=None):
    """Section shapes from tendon length changes (eqs. 5.1-5.6).

    Args:
        lengths: (N, 3) tendon length changes (m), negative when a tendon shortens.
            Observed changes when ``compression`` is None; else the modeled changes of
            eqs. 5.23-5.25 (observed = modeled + compression). The shape is the same
            either way.
        length: relaxed section length L0 (m), > 0.
        tendon_radius: distance r of the tendons from the backbone (m), > 0.
        compression: optional (N,) compression c (m), usually <= 0.
        tendon_angles: optional (3,) tendon angles (rad); default (0, 2 pi/3, 4 pi/3).

    Returns:
        :class:`Shapes` with (N,) arrays ``curvature`` (1/m), ``phi`` (rad), ``theta``
        (rad, in (-pi, pi], 0 when straight), ``arc_length`` (m) and ``radius`` (m,
        ``inf`` when straight).

    Raises:
        ShapeError: ``lengths`` is not (N, 3) or ``compression`` not (N,).
        DtypeError: an array is not real-valued.
        NonFiniteError: a NaN or inf, ``row`` names the first such row.
        DomainError: a row outside the physical domain of a section shape (``row``
            names it): an arc length s <= 0 (eqs. 5.4, 5.6), an observed change larger in
            magnitude than the section, |l_i| > L0, or a radius of curvature below the
            tendon radius, lambda < r (a tendon would need a negative length, eq. 5.20).
        GeometryError: L0 or r not positive, or degenerate tendon angles.
    """
    lv, _ = rows(lengths, "lengths", 3)
    cv = None
    if compression is not None:
        (cv,) = vectors(["compression"], compression)
    out = _cable.shape_from_lengths(
        lv,
        scalar(length, "length"),
        scalar(tendon_radius, "tendon_radius"),
        cv,
        angles(tendon_angles),
    )
    return Shapes(*out)


def lengths_from_shape(phi, theta, arc_length, length, tendon_radius, tendon_angles=None):
    """Observed tendon length changes of section shapes (eqs. 5.20-5.22).

    ``l_i = s - L0 - r * phi * cos(theta - b_i)``, which equals
    ``phi * (lambda - r cos(theta - b_i)) - L0`` and also holds when straight. The
    tendon length ``L0 + l_i`` is non-negative for every tendon only when lambda >= r,
    so shapes bent tighter than the tendon radius are refused.

    Args:
        phi: (N,) bending angles (rad), >= 0.
        theta: (N,) bending-plane angles (rad), any finite value.
        arc_length: (N,) arc lengths s (m), > 0.
            The three broadcast against each other (scalars allowed).
        length: relaxed section length L0 (m), > 0.
        tendon_radius: tendon distance r from the backbone (m), > 0.
        tendon_angles: optional (3,) tendon angles (rad); default (0, 2 pi/3, 4 pi/3).

    Returns:
        (N, 3) float64 observed length changes (m), negative when a tendon shortens.

    Raises:
        ShapeError, DtypeError, NonFiniteError (with ``row``), DomainError (with
        ``row``: phi < 0, s <= 0, or a shape outside the physical domain: a radius of
        curvature below the tendon radius, lambda = s / phi < r, or a resulting change
        larger in magnitude than the section, |l_i| > L0), GeometryError.
    """
    p, t, s = vectors(["phi", "theta", "arc_length"], phi, theta, arc_length)
    return _cable.lengths_from_shape(
        p,
        t,
        s,
        scalar(length, "length"),
        scalar(tendon_radius, "tendon_radius"),
        angles(tendon_angles),
    )


def split_compression(observed, springs=True):
    """Splits observed length changes into compression and modeled changes
    (eqs. 5.23-5.25).

    With springs, c = max(l1, l2, l3) and modeled = observed - c, so the least shortened
    tendon has modeled change 0. A section without springs (the thesis' base) does not
    compress: c = 0 and modeled = observed.

    Args:
        observed: (N, 3) observed length changes (m).
        springs: whether the section compresses.

    Returns:
        ``(compression, modeled)``: (N,) compression c (m) and (N, 3) modeled changes (m).
        ``np.column_stack((compression, modeled))`` is the (N, 4) target array of
        :meth:`cable.PolyModel.fit`.

    Raises:
        ShapeError, DtypeError, NonFiniteError (with ``row``).
    """
    ov, _ = rows(observed, "observed", 3)
    return _cable.split_compression(ov, bool(springs))


def shape_poses(phi, theta, arc_length, section_offset=_cable.THESIS_SECTION_OFFSET_RAD):
    """Frames of constant-curvature shapes: eq. 5.45 per section, chained base to tip by
    eq. 5.46 (for example to put measured shapes into the base frame).

    Args:
        phi: bending angles (rad), >= 0, of shape (N,) for one section or (N, S) for
            S sections base to tip.
        theta: bending-plane angles (rad), same shape (broadcast).
        arc_length: arc lengths s (m), > 0, same shape (broadcast).
        section_offset: rotation about z between sections (rad); default -2 pi / 9,
            the thesis prototype's. Irrelevant for one section.

    Returns:
        (N, 4, 4) float64 homogeneous transforms base -> end of the section for (N,)
        input; (N, S, 4, 4) frames at the end of each section, in the base frame, for
        (N, S) input. Positions are in metres (``[..., :3, 3]``).

    Raises:
        ShapeError, DtypeError, NonFiniteError and DomainError (phi < 0, s <= 0), each
        with ``row`` (and ``section``).
    """
    arrays = [as_f64(x, n) for x, n in zip((phi, theta, arc_length), ("phi", "theta", "arc_length"))]
    try:
        p, t, s = np.broadcast_arrays(*arrays)
    except ValueError:
        raise ShapeError(
            "phi, theta, arc_length: cannot broadcast shapes "
            + ", ".join(str(a.shape) for a in arrays)
        ) from None
    single = p.ndim == 1
    if single:
        p, t, s = p[:, None], t[:, None], s[:, None]
    out = _cable.shape_poses(p, t, s, scalar(section_offset, "section_offset"))
    return out[:, 0] if single else out
