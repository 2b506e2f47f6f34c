"""Calibrated multi-section cables: from encoder counts to shapes, frames and points.

A :class:`Robot` is a chain of sections, base to tip; each section has its geometry
and a count model. The frame at the end of section j is carried to the base frame of
section j+1 by a rotation about the local z axis, ``section_offset`` (rad): -2 pi / 9
(R_z^T(40 deg) of eq. 5.46) for the thesis prototype. Each section's base tangent is
+z; at theta = 0 it bends towards +x. Units are SI (m, rad); counts are encoder pulses.

Robots are read from and written to the calibration JSON files shared with the Rust
crates and ``cable-cli`` (``docs/calibration-format.md``).
"""

from __future__ import annotations

import math
import os
import sys

import numpy as np

from cable import _cable
from cable._arrays import angles, as_f64, integer, rows, scalar
from cable.errors import ArgumentTypeError, CalibrationError, DomainError, ShapeError
from cable.fit import BasisModel, PlanarModel, PolyModel
from cable.shape import Shapes

__all__ = ["Section", "Robot"]

_DEFAULT_ANGLES = tuple(float(a) for a in _cable.DEFAULT_TENDON_ANGLES_RAD)


def _nan_mode(errors):
    """``errors="raise"`` -> False, ``"nan"`` -> True."""
    if isinstance(errors, str) and errors in ("raise", "nan"):
        return errors == "nan"
    raise ArgumentTypeError(f'errors: expected "raise" or "nan", got {errors!r}')


class Section:
    """One constant-curvature section: geometry and count model.

    Args:
        length: relaxed length L0 (m), > 0.
        tendon_radius: tendon distance r from the backbone (m), > 0.
        model: the count model, a :class:`PolyModel`, :class:`PlanarModel` or
            :class:`BasisModel` (from :func:`cable.fit_section`).
        springs: whether the section compresses (the thesis' middle and distal do, its
            base does not).
        tendon_angles: (3,) tendon angles (rad); default (0, 2 pi/3, 4 pi/3).
        name: a name (``base``, ``middle``, ``distal``, ...).
        synthetic: True when the model was not fitted to measurements.

    Geometry is validated when the section goes into :meth:`Robot.from_sections`.
    """

    __slots__ = ("length", "tendon_radius", "model", "springs", "tendon_angles", "name", "synthetic")

    def __init__(
        self,
        length,
        tendon_radius,
        model,
        *,
        springs=True,
        tendon_angles=None,
        name="section",
        synthetic=False,
    ):
        if not isinstance(model, (PolyModel, PlanarModel, BasisModel)):
            raise ArgumentTypeError("model: expected a cable.PolyModel, cable.PlanarModel or cable.BasisModel")
        self.length = scalar(length, "length")
        self.tendon_radius = scalar(tendon_radius, "tendon_radius")
        self.model = model
        self.springs = bool(springs)
        a = angles(tendon_angles)
        self.tendon_angles = _DEFAULT_ANGLES if a is None else tuple(a)
        self.name = str(name)
        self.synthetic = bool(synthetic)

    def _core_section(self):
        """The typed section for :meth:`Robot.from_sections` (validated there)."""
        return _cable.SectionCore(
            self.name,
            self.length,
            self.tendon_radius,
            tuple(float(a) for a in self.tendon_angles),
            self.springs,
            self.synthetic,
            self.model._core_model(),
        )

    @classmethod
    def _from_core(cls, c):
        if c.family == "planar":
            model = PlanarModel(*c.planar)
        elif c.family == "poly27":
            model = PolyModel(c.poly)
        else:
            model = BasisModel(c.basis)
        return cls(
            c.length_m,
            c.tendon_radius_m,
            model,
            springs=c.springs,
            tendon_angles=c.tendon_angles_rad,
            name=c.name,
            synthetic=c.synthetic,
        )

    def __repr__(self):
        return (
            f"Section(name={self.name!r}, length={self.length!r}, tendon_radius={self.tendon_radius!r}, "
            f"springs={self.springs!r}, model={self.model!r})"
        )


class Robot:
    """A calibrated multi-section cable, sections ordered base to tip.

    Make one with :meth:`load`, :meth:`from_json`, :meth:`from_sections` or the shipped
    calibrations of :mod:`cable.thesis`. Every batch method takes counts of shape
    (N, 3 S) (sigma1..3 of the base section, then of the next, ...), or one
    configuration of shape (3 S,) for which the leading N axis is dropped from the
    result. Arrays may be float or integer, any memory layout; results are new float64
    arrays. The GIL is released while the batch runs.

    ``strict=True`` refuses counts outside the data a section's model was fitted on
    (:class:`cable.CoverageError`); by default the models extrapolate.
    """

    __slots__ = ("_core", "_sections")

    def __init__(self, core):
        if not isinstance(core, _cable.RobotCore):
            raise ArgumentTypeError("use Robot.load, Robot.from_json or Robot.from_sections")
        self._core = core
        self._sections = None

    # -- files ------------------------------------------------------------------------

    @classmethod
    def load(cls, path):
        """Reads a calibration file (JSON, the format of the Rust crates and
        ``cable-cli``).

        Args:
            path: file path (str or os.PathLike).

        Raises:
            FileNotFoundError / OSError: the file cannot be read.
            CalibrationError: the file is malformed; the message names the field.
        """
        return cls(_cable.RobotCore.load(os.fspath(path)))

    def save(self, path):
        """Writes the calibration file (pretty JSON); :meth:`load` reads it back."""
        self._core.save(os.fspath(path))

    @classmethod
    def from_json(cls, text, source="<string>"):
        """A robot from calibration-file JSON text; ``source`` names it in errors."""
        return cls(_cable.RobotCore.from_json(text, source))

    def to_json(self):
        """The calibration file as pretty JSON text."""
        return self._core.to_json()

    @classmethod
    def from_sections(cls, sections, section_offset=_cable.THESIS_SECTION_OFFSET_RAD, name=None, description=None):
        """A robot from :class:`Section` objects, base to tip.

        Args:
            sections: 1 to 8 sections, base to tip.
            section_offset: rotation about z (rad) from one section's end frame to the
                next one's base frame; default -2 pi / 9, the thesis prototype's.
            name: optional short name stored in the file.
            description: optional free text stored in the file.

        Raises:
            CalibrationError: no sections, too many, or a section's geometry or model
                is invalid (the message names the section and field).
        """
        sections = list(sections)
        for s in sections:
            if not isinstance(s, Section):
                raise ArgumentTypeError("sections: expected cable.Section objects")
        offset = scalar(section_offset, "section_offset")
        if not math.isfinite(offset):
            raise CalibrationError("section_offset_rad: not finite")
        return cls(
            _cable.RobotCore.from_sections(
                [s._core_section() for s in sections],
                offset,
                None if name is None else str(name),
                None if description is None else str(description),
            )
        )

    # -- properties -------------------------------------------------------------------

    @property
    def sections(self):
        """The sections, base to tip (a new list of :class:`Section`)."""
        if self._sections is None:
            self._sections = [Section._from_core(c) for c in self._core.section_entries]
        return list(self._sections)

    @property
    def n_sections(self):
        """Number of sections S."""
        return self._core.sections

    @property
    def count_len(self):
        """Counts per configuration, 3 S."""
        return 3 * self._core.sections

    @property
    def section_offset(self):
        """Rotation about z between sections (rad)."""
        return self._core.section_offset

    @property
    def name(self):
        """The file's name field, or None."""
        return self._core.name

    @property
    def description(self):
        """The file's description field, or None."""
        return self._core.description

    def __len__(self):
        return self._core.sections

    def __repr__(self):
        names = ", ".join(s.name for s in self.sections)
        return f"Robot(name={self.name!r}, sections=[{names}], section_offset={self.section_offset!r})"

    # -- batches ----------------------------------------------------------------------

    def _counts(self, counts):
        return rows(counts, "counts", self.count_len, single=True)

    def status(self, counts, strict=False):
        """Why each configuration has no result: a uint8 code per row, 0 for a row that
        :meth:`tip`, :meth:`poses`, :meth:`section_poses`, :meth:`backbone` and
        :meth:`shapes` compute (with the same ``strict``), else the reason they refuse
        it (with ``errors="nan"`` that row is NaN).

        The codes (``RowStatus`` of ``cable-core``, also the ``status`` column of
        ``cable-cli fk --errors nan``, where they are written as the names in
        brackets):

        * 0 (``ok``): the row has a result.
        * 1 (``non_finite_count``): a count is NaN or infinite.
        * 2 (``outside_range``): ``strict`` only: a count is outside the range its
          section's model was fitted on.
        * 3 (``unseen_pattern``): ``strict`` only: the counts pull a combination of
          tendons the fit data never had.
        * 4 (``beyond_data``): ``strict`` only: farther from the fit data than any
          fitted row.
        * 5 (``no_arc_length``): a section's model gives length changes that leave an
          arc length s <= 0 (eq. 5.6): no physical shape (typically all three tendons
          pulled far beyond the data).
        * 6 (``non_finite_shape``): a section's model gives non-finite length changes
          (counts so large that the polynomial overflows).
        * 7 (``model_error``): any other refusal of the model.

        Args:
            counts: (N, 3 S) encoder counts, or (3 S,).
            strict: also refuse counts outside each model's fit data (codes 2-4).

        Returns:
            (N,) uint8 codes; a 0-d uint8 array for one configuration.

        Raises:
            ShapeError: counts not (N, 3 S).
        """
        c, single = self._counts(counts)
        out = self._core.status(c, bool(strict))
        return out[0, ...] if single else out

    def tip(self, counts, strict=False, return_cov=False, errors="raise"):
        """Tip positions in the base frame (eq. 5.46), optionally with their predictive
        covariance.

        Args:
            counts: (N, 3 S) encoder counts, sections base to tip; or (3 S,).
            strict: refuse counts outside each model's fit data.
            return_cov: also return the covariance of a new measurement of each tip.
            errors: ``"raise"`` (default) raises for the first row without a result;
                ``"nan"`` makes such rows all NaN and computes the others exactly as
                ``"raise"`` would (:meth:`status` says why a row failed).
                Not with ``return_cov``.

        Returns:
            (N, 3) float64 tip positions x, y, z (m); (3,) for one configuration.

            With ``return_cov``: ``(tips, covariances)``, tips (N, 3) in m and
            covariances (N, 3, 3) in m^2 ((3,) and (3, 3) for one configuration), from
            ``Robot::tip_with_covariance`` of ``cable-core``: each section's predictive
            covariance of its observed length changes (the coefficient covariance by the
            delta method plus the fitted residual noise, or a kernel model's posterior)
            carried through the section shape (eqs. 5.41-5.43) and the chain (eq. 5.46)
            to first order. A row's covariance is all ``+inf`` where the data leave a
            direction its counts excite undetermined (unbounded uncertainty; e.g. the
            thesis' middle section pulled on all three tendons), and all ``NaN`` where a
            section's model carries no uncertainty at all: the ``poly27`` family (the
            thesis' coefficients, :class:`PolyModel`) and the planar model. Only models
            fitted by :func:`cable.fit_section` (file families ``polynomial`` and
            ``kernel``) give finite covariances. The tips equal those without
            ``return_cov`` to rounding (~1e-16 m; a different, per-row code path).

        Raises:
            ShapeError: counts not (N, 3 S).
            NonFiniteError: NaN/inf counts (``row``, ``section`` say where).
            DomainError: a model gives no physical shape (arc length <= 0).
            CoverageError: with ``strict``, counts outside the fit data.
            ArgumentTypeError: ``errors`` not ``"raise"`` or ``"nan"``, or ``"nan"``
                with ``return_cov``.
        """
        nan = _nan_mode(errors)
        c, single = self._counts(counts)
        if return_cov:
            if nan:
                raise ArgumentTypeError('errors="nan" does not go with return_cov=True')
            tips, cov = self._core.tip_cov(c, bool(strict))
            return (tips[0], cov[0]) if single else (tips, cov)
        out = self._core.tip(c, bool(strict), nan)
        return out[0] if single else out

    def poses(self, counts, strict=False, errors="raise"):
        """Tip frames: homogeneous transforms base -> tip (eq. 5.46).

        Args:
            counts: (N, 3 S) encoder counts, or (3 S,).
            strict: refuse counts outside each model's fit data.
            errors: ``"raise"`` (default) raises for the first row without a result;
                ``"nan"`` makes such rows all NaN and computes the others exactly as
                ``"raise"`` would (:meth:`status` says why a row failed).

        Returns:
            (N, 4, 4) float64: rotation in ``[:, :3, :3]``, position (m) in
            ``[:, :3, 3]``, last row (0, 0, 0, 1); (4, 4) for one configuration.
        """
        nan = _nan_mode(errors)
        c, single = self._counts(counts)
        out = self._core.poses(c, bool(strict), nan)
        return out[0] if single else out

    def section_poses(self, counts, strict=False, errors="raise"):
        """The frame at the end of each section, in the base frame, as chained by
        eq. 5.46 (``section_poses(c)[:, -1]`` equals ``poses(c)``).

        Args:
            counts: (N, 3 S) encoder counts, or (3 S,).
            strict: refuse counts outside each model's fit data.
            errors: ``"raise"`` (default) raises for the first row without a result;
                ``"nan"`` makes such rows all NaN and computes the others exactly as
                ``"raise"`` would (:meth:`status` says why a row failed).

        Returns:
            (N, S, 4, 4) float64 homogeneous transforms (m); (S, 4, 4) for one
            configuration.
        """
        nan = _nan_mode(errors)
        c, single = self._counts(counts)
        out = self._core.section_poses(c, bool(strict), nan)
        return out[0] if single else out

    def backbone(self, counts, points_per_section=10, strict=False, errors="raise"):
        """Points along the backbone, for drawing.

        Args:
            counts: (N, 3 S) encoder counts, or (3 S,).
            points_per_section: k >= 1 points per section.
            strict: refuse counts outside each model's fit data.
            errors: ``"raise"`` (default) raises for the first row without a result;
                ``"nan"`` makes such rows all NaN and computes the others exactly as
                ``"raise"`` would (:meth:`status` says why a row failed).

        Returns:
            (N, 1 + S k, 3) float64 points (m) in the base frame: the base origin, then
            for each section the points at arc fractions j/k, j = 1..k (so the last
            point is the tip); (1 + S k, 3) for one configuration.

        Raises:
            DomainError: ``points_per_section`` < 1.
            ShapeError: the output would be too large for any array.
            MemoryError: the output cannot be allocated (sizes are checked first:
                never an abort).
        """
        nan = _nan_mode(errors)
        k = integer(points_per_section, "points_per_section")
        if k < 1:
            raise DomainError(f"points_per_section: expected >= 1, got {k}")
        if k > sys.maxsize:
            raise ShapeError(f"points_per_section: {k} points per section is too many for any array")
        c, single = self._counts(counts)
        out = self._core.backbone(c, k, bool(strict), nan)
        return out[0] if single else out

    def shapes(self, counts, strict=False, errors="raise"):
        """The shape of every section: each count model, then eqs. 5.41-5.43.

        Args:
            counts: (N, 3 S) encoder counts, or (3 S,).
            strict: refuse counts outside each model's fit data.
            errors: ``"raise"`` (default) raises for the first row without a result;
                ``"nan"`` makes such rows all NaN and computes the others exactly as
                ``"raise"`` would (:meth:`status` says why a row failed).

        Returns:
            :class:`cable.Shapes` of (N, S) arrays (curvature 1/m, phi rad, theta rad,
            arc_length m, radius m); (S,) arrays for one configuration.
        """
        nan = _nan_mode(errors)
        c, single = self._counts(counts)
        out = self._core.shapes(c, bool(strict), nan)
        return Shapes(*(a[0] for a in out)) if single else Shapes(*out)

    def coverage(self, counts):
        """Where counts lie relative to each section model's fit data.

        Args:
            counts: (N, 3 S) encoder counts, or (3 S,).

        Returns:
            (N, S) uint8 codes: 0 covered, 1 outside a channel's fitted range, 2 a
            combination of active tendons never seen in the fit data, 3 inside both but
            farther from the fit data than any fitted row (models with uncertainty: a
            leverage above every training row's); planar models cover everything; (S,)
            for one configuration.
        """
        c, single = self._counts(counts)
        out = self._core.coverage(c)
        return out[0] if single else out

    # -- differential and inverse kinematics -------------------------------------------

    def jacobian(self, counts):
        """The analytic tip Jacobian d(tip position)/d(counts), through each section's count
        model, its tendon layout and the chain of eq. 5.46; smooth through straight
        sections (no finite differences, no singularity at zero curvature).

        Args:
            counts: (N, 3 S) encoder counts, sections base to tip; or (3 S,).

        Returns:
            (N, 3, 3 S) float64 in m per count: ``J[i, a, k]`` = d tip_a / d sigma_k of
            configuration i (tip in the base frame, as :meth:`tip`); columns 3 j .. 3 j + 2
            belong to section j. (3, 3 S) for one configuration.

        Raises:
            ShapeError: counts not (N, 3 S).
            NonFiniteError: NaN/inf counts (``row``, ``section`` say where).
            DomainError: a model gives no physical shape (arc length <= 0).
        """
        c, single = self._counts(counts)
        out = self._core.jacobian(c)
        return out[0] if single else out

    def ik(self, targets, initial=None, *, threads=None):
        """Inverse kinematics: the encoder counts that put the tip at each target position.

        Damped least squares (Levenberg-Marquardt) on the analytic Jacobian, with
        deterministic restarts. Solutions always lie in each section's supported region:
        counts >= 0, inside a 27-term model's fitted count range and tendon combinations
        and, when the calibration stores the model's ``training_counts``, inside the
        coverage envelope of the fitted data (where the fit is trustworthy). Where the
        target leaves freedom (6 or 9 counts for 3 coordinates), the solution stays close
        to the initial counts. Rows are independent (each starts from its own ``initial``
        row, so results do not depend on batching or threads) and are solved on all cores
        with the GIL released. To follow a path, pass the previous solution as
        ``initial``.

        Args:
            targets: (N, 3) target tip positions x, y, z (m) in the base frame; or (3,).
            initial: counts to start from and stay close to, (N, 3 S), or (3 S,) for every
                row; default all zeros (the straight, slack configuration).
            threads: worker threads (>= 1); default ``CABLE_NUM_THREADS`` (capped at the
                available cores), else all available cores.

        Returns:
            ``(counts, residual, converged)``: counts (N, 3 S) float64, sections base to
            tip; residual (N,) float64, the distance from the achieved tip to the target
            (m); converged (N,) bool, True when the target was reached (residual below
            1e-6 m). An unreachable target is not an error: its row holds the closest
            supported configuration (finite, within the limits) with ``converged`` False.
            For one target of shape (3,): counts (3 S,) and 0-d residual and converged
            arrays.

        Raises:
            ShapeError: targets not (N, 3), or initial not (N, 3 S) / (3 S,).
            NonFiniteError: NaN/inf in a target or initial row (``row`` says which).
            DomainError: threads < 1, or ``CABLE_NUM_THREADS`` not a positive integer.
            CalibrationError: the calibration's stored training counts are unusable.
        """
        t, single = rows(targets, "targets", 3, single=True)
        n = t.shape[0]
        if initial is not None:
            init = as_f64(initial, "initial")
            if init.ndim == 1 and init.shape[0] == self.count_len:
                init = np.broadcast_to(init, (n, self.count_len))
            elif init.ndim != 2 or init.shape[1] != self.count_len:
                raise ShapeError(
                    f"initial: expected an array of shape (N, {self.count_len}) or ({self.count_len},), "
                    f"got shape {init.shape}"
                )
            elif init.shape[0] != n:
                raise ShapeError(
                    f"initial: expected shape ({n}, {self.count_len}) to match targets, got shape {init.shape}"
                )
        else:
            init = None
        if threads is None:
            nthreads = 0
        else:
            nthreads = integer(threads, "threads")
            if nthreads < 1:
                raise DomainError(f"threads: expected >= 1, got {nthreads}")
        counts, residual, converged = self._core.ik(t, init, nthreads)
        if single:
            return counts[0], residual[0, ...], converged[0, ...]
        return counts, residual, converged
