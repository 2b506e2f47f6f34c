"""cable: kinematics of multi-section, tendon-driven robotic cables with compressible
sections, on numpy arrays.

The model is Chapter 5 of the 2014 thesis "Space-Capable Long and Thin Continuum
Robotic Cable" (Clemson University), computed in Rust (``cable-core``); this package is
a thin layer that takes and returns numpy arrays, vectorised over N rows, in SI units
(m, rad; counts are encoder pulses).

* Shapes: :func:`shape_from_lengths`, :func:`lengths_from_shape`,
  :func:`split_compression`, :class:`Shapes`.
* Count models: :class:`PolyModel` (eq. 5.38), :class:`PlanarModel`,
  :func:`fit_planar`; calibration families with predictive uncertainty, chosen by
  cross-validated tip error: :func:`fit_section` (-> :class:`SectionFit`),
  :class:`BasisModel`; tip covariances by ``robot.tip(counts, return_cov=True)``.
* Robots: :class:`Robot`, :class:`Section`; shipped calibrations in :mod:`cable.thesis`;
  a whole robot calibrated from tracked tips: :func:`fit_robot` (-> :class:`RobotFit`).
* Data: :mod:`cable.datasets`. Errors: :mod:`cable.errors` (root :class:`CableError`).
* The boards: :func:`connect` -> :class:`Rig` (samples, goto, send, record; real or
  simulated boards, the session files of ``cable-cli``); a live 3D view in the browser:
  ``python -m cable.view`` (``pip install cable[view]``).
* Plots (``pip install cable[plot]``): :mod:`cable.plot`; ``python -m cable.reproduce``.
"""

from __future__ import annotations

from cable._cable import __version__
from cable.errors import (
    ArgumentTypeError,
    CableError,
    CalibrationError,
    CoverageError,
    DomainError,
    DtypeError,
    FitError,
    GeometryError,
    NonFiniteError,
    ShapeError,
    UnknownNameError,
)
from cable.fit import BEYOND_DATA, COVERED, OUTSIDE_RANGE, UNSEEN_PATTERN, BasisModel, PlanarModel, PolyModel, fit_planar
from cable.rig import Rig, connect
from cable.robot import Robot, Section
from cable.robot_fit import RobotFit, fit_robot
from cable.selection import SectionFit, fit_section
from cable.shape import Shapes, lengths_from_shape, shape_from_lengths, shape_poses, split_compression

from cable import datasets, thesis  # noqa: E402  (submodules, after the names they use)

__all__ = [
    "__version__",
    "ArgumentTypeError",
    "CableError",
    "CalibrationError",
    "CoverageError",
    "DomainError",
    "DtypeError",
    "FitError",
    "GeometryError",
    "NonFiniteError",
    "ShapeError",
    "UnknownNameError",
    "COVERED",
    "OUTSIDE_RANGE",
    "UNSEEN_PATTERN",
    "BEYOND_DATA",
    "PlanarModel",
    "PolyModel",
    "BasisModel",
    "fit_planar",
    "fit_section",
    "SectionFit",
    "fit_robot",
    "RobotFit",
    "Robot",
    "Section",
    "Rig",
    "connect",
    "Shapes",
    "lengths_from_shape",
    "shape_from_lengths",
    "shape_poses",
    "split_compression",
    "datasets",
    "thesis",
]
