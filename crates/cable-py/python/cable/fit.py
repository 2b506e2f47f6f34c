"""Encoder-count models and fitting them: the 27-term quadratic of eq. 5.38
(:class:`PolyModel`), the planar linear model of eqs. 5.11-5.13
(:class:`PlanarModel`, :func:`fit_planar`), and the calibration families with predictive
uncertainty (:class:`BasisModel`, fitted by :func:`cable.fit_section`).

Counts are encoder pulses, positive while a tendon shortens; model outputs are the
compression c and the modeled length changes l1, l2, l3, in metres.
"""

from __future__ import annotations

import numpy as np

from cable import _cable
from cable._arrays import rows, scalar, vectors
from cable.errors import ArgumentTypeError

__all__ = ["PolyModel", "PlanarModel", "BasisModel", "fit_planar", "COVERED", "OUTSIDE_RANGE", "UNSEEN_PATTERN", "BEYOND_DATA"]

#: Coverage code: inside the fitted per-channel ranges, with a seen activity pattern.
COVERED = 0
#: Coverage code: some channel lies outside the range the model was fitted on.
OUTSIDE_RANGE = 1
#: Coverage code: inside the ranges, but this combination of non-zero channels never
#: occurred in the fit data (e.g. all three tendons of the thesis' middle section).
UNSEEN_PATTERN = 2
#: Coverage code: inside the ranges and on a seen pattern, but farther from the fit data
#: than any fitted row (a leverage above every training row's, or, for kernel models,
#: farther from every centre). Only models of :func:`cable.fit_section`
#: (:class:`BasisModel`) report it.
BEYOND_DATA = 3


def _nan4(v):
    return np.full(4, np.nan) if v is None else np.array(v, dtype=np.float64)


class PolyModel:
    """The 27-coefficient tensor-product quadratic of eq. 5.38 (listing D.6) for one
    section, with the diagnostics of its least-squares fit.

    Build one with :meth:`fit`; models inside a loaded :class:`cable.Robot` are
    available as ``robot.sections[j].model``.

    Attributes:
        coefficients: (27, 4) float64, Appendix C order: row k multiplies
            sigma1^p1 sigma2^p2 sigma3^p3 with k = 9 p1 + 3 p2 + p3; columns are the
            outputs c, l1, l2, l3 (m per count^(p1+p2+p3)). Undetermined monomials
            have coefficient 0.
        rank: rank of the design (27 when every monomial is determined).
        condition_number: 2-norm condition number of the column-scaled design over
            the determined monomials.
        undetermined: exponent triples (p1, p2, p3) of the monomials the data cannot
            determine (Appendix C order).
        rms: (4,) training RMS residual per output c, l1, l2, l3 (m).
        cv_rms: (4,) leave-one-out RMS residual per output (m); NaN when some row has
            leverage 1 (nothing else constrains the fit there).
        count_range: (3, 2) [min, max] of each count channel in the fit data.
        rows: number of rows fitted.

    ``rank``, ``condition_number``, ``undetermined``, ``rows`` are None (``rms``,
    ``cv_rms`` NaN) for a model loaded from a calibration file without a fit summary.
    """

    __slots__ = ("_core",)

    def __init__(self, core):
        if not isinstance(core, _cable.PolyCore):
            raise ArgumentTypeError("use PolyModel.fit(counts, targets) to make a model")
        self._core = core

    @classmethod
    def fit(cls, counts, targets):
        """Fits the model by least squares (the thesis fitted it iteratively; the model
        is linear in its coefficients, so least squares is the global optimum).

        Args:
            counts: (N, 3) encoder counts sigma1, sigma2, sigma3.
            targets: (N, 4) targets as columns c, l1, l2, l3 (m): compression and
                modeled length changes, e.g. ``np.column_stack(split_compression(
                lengths_from_shape(phi, theta, s, L0, r)))`` of measured shapes.

        Returns:
            The fitted :class:`PolyModel`. Monomials the data cannot determine (for the
            thesis' middle section every monomial containing s1 s2 s3: rank 19) get
            coefficient 0 and are listed in ``undetermined``.

        Raises:
            ShapeError: wrong shapes or different N.
            NonFiniteError: NaN/inf in a row (``row`` says which).
            FitError: no rows.
        """
        c, _ = rows(counts, "counts", 3)
        t, _ = rows(targets, "targets", 4)
        return cls(_cable.PolyCore.fit(c, t))

    def _core_model(self):
        return self._core

    @property
    def coefficients(self):
        """(27, 4) coefficients, Appendix C order, columns c, l1, l2, l3 (m / count^p)."""
        return self._core.coefficients

    @property
    def rank(self):
        """Rank of the design matrix (27 when fully determined), or None."""
        return self._core.rank

    @property
    def condition_number(self):
        """Condition number of the column-scaled design (determined monomials), or None."""
        return self._core.condition_number

    @property
    def undetermined(self):
        """Exponent triples (p1, p2, p3) of undetermined monomials, or None."""
        u = self._core.undetermined
        return None if u is None else [tuple(e) for e in u]

    @property
    def rms(self):
        """(4,) training RMS residual of c, l1, l2, l3 (m); NaN when unknown."""
        return _nan4(self._core.rms)

    @property
    def cv_rms(self):
        """(4,) leave-one-out RMS residual of c, l1, l2, l3 (m); NaN when undefined."""
        return _nan4(self._core.cv_rms)

    @property
    def count_range(self):
        """(3, 2) [min, max] of each count channel in the fit data."""
        return self._core.count_range

    @property
    def active_channel_sets(self):
        """The combinations of non-zero channels (1-based lists) seen in the fit data."""
        return [list(s) for s in self._core.active_channel_sets]

    @property
    def rows(self):
        """Number of rows fitted, or None."""
        return self._core.rows

    def predict(self, counts):
        """Compression and modeled length changes for counts (eq. 5.38).

        Args:
            counts: (N, 3) encoder counts.

        Returns:
            (N, 4) float64 columns c, l1, l2, l3 (m).

        Raises:
            ShapeError, DtypeError, NonFiniteError (with ``row``).
        """
        c, _ = rows(counts, "counts", 3)
        return self._core.predict(c)

    def leverage(self, counts):
        """Leverage (hat value) h = x^T (X^T X)^+ x of each row of counts under this fit;
        in [0, 1] for training rows, near 1 when a row alone fixes part of the fit.

        Args:
            counts: (N, 3) encoder counts.

        Returns:
            (N,) float64.

        Raises:
            FitError: the model was loaded, not fitted in this session.
        """
        c, _ = rows(counts, "counts", 3)
        return self._core.leverage(c)

    def loo_predict(self, counts, targets):
        """Leave-one-out predictions for the *training* rows: what the model fitted
        without each row predicts for it (closed form y - e / (1 - h)).

        Args:
            counts: (N, 3) training counts.
            targets: (N, 4) their targets c, l1, l2, l3 (m).

        Returns:
            (N, 4) float64 (m); NaN rows where the leverage is 1.
        """
        c, _ = rows(counts, "counts", 3)
        t, _ = rows(targets, "targets", 4)
        return self._core.loo_predict(c, t)

    def coverage(self, counts):
        """Where counts lie relative to the fit data.

        Args:
            counts: (N, 3) encoder counts.

        Returns:
            (N,) uint8 codes: :data:`COVERED` (0), :data:`OUTSIDE_RANGE` (1),
            :data:`UNSEEN_PATTERN` (2).
        """
        c, _ = rows(counts, "counts", 3)
        return self._core.coverage(c)

    def __repr__(self):
        if self.rank is None:
            return "PolyModel(loaded, no fit summary)"
        return (
            f"PolyModel(rows={self.rows}, rank={self.rank}, "
            f"condition_number={self.condition_number:.3g}, undetermined={len(self.undetermined)})"
        )


class PlanarModel:
    """The planar linear model of eqs. 5.11 and 5.13: modeled length change
    l_i = m * sigma_i and compression c = n * (sigma1 + sigma2 + sigma3).

    Args:
        m: length slope (m per count), negative for the thesis hardware.
        n: compression slope (m per count), negative for the thesis hardware.
    """

    __slots__ = ("m", "n")

    def __init__(self, m, n):
        self.m = scalar(m, "m")
        self.n = scalar(n, "n")

    def predict(self, counts):
        """(N, 4) columns c, l1, l2, l3 (m) for (N, 3) counts."""
        c, _ = rows(counts, "counts", 3)
        out = np.empty((c.shape[0], 4))
        out[:, 0] = self.n * c.sum(axis=1)
        out[:, 1:] = self.m * c
        return out

    def _core_model(self):
        return (self.m, self.n)

    def __repr__(self):
        return f"PlanarModel(m={self.m!r}, n={self.n!r})"

    def __eq__(self, other):
        return isinstance(other, PlanarModel) and (self.m, self.n) == (other.m, other.n)

    __hash__ = None


class BasisModel:
    """A count model of the calibration families (file families ``polynomial`` and
    ``kernel``, docs/calibration-format.md): a linear model in features of the counts
    (monomials, or a kernel model's centres) predicting the observed tendon length
    changes (eqs. 5.20-5.22), or the polar form of the shape, with a predictive
    covariance. Fitted by :func:`cable.fit_section`; evaluated by ``cable-core`` inside a
    :class:`cable.Robot` (``robot.tip(counts, return_cov=True)``).

    The model is held as its calibration-file entry; this class only reads it.

    Attributes:
        family: the file family, ``"polynomial"`` or ``"kernel"``.
        name: the fitting family (``thesis27``, ``poly3``, ``ridge27``, ``polar3``,
            ``kernel``, ``kernel_sqrt``, ...).
        fit: the stored fit summary (dict: ``rows``, ``rank``, ``condition_number``,
            ``effective_parameters``, ``tip_rms_m``, ``tip_cv_rms_m``, ...), or None.
    """

    __slots__ = ("_core",)

    def __init__(self, entry):
        if not isinstance(entry, _cable.BasisCore):
            raise ArgumentTypeError("use cable.fit_section to make a BasisModel")
        self._core = entry

    def _core_model(self):
        return self._core

    @property
    def family(self):
        """The calibration-file family: ``"polynomial"`` or ``"kernel"``."""
        return self._core.family

    @property
    def name(self):
        """The family that fitted the model (``poly3``, ``kernel_sqrt``, ...)."""
        return self._core.name

    @property
    def fit(self):
        """The fit summary stored in the file (a new dict), or None."""
        return self._core.fit

    def __repr__(self):
        return f"BasisModel(family={self.family!r}, name={self.name!r})"


def fit_planar(counts, phi, arc_length, length, tendon_radius):
    """Planar slopes through the origin, as in listings D.1-D.3 (MATLAB's
    ``fit(x, y, 'a*x')``).

    For each single-tendon bend, the modeled length change is dl = -3 phi r / 2
    (eq. 5.7) and the compression c = s - L0 - dl / 3 (eq. 5.12); then
    m = sum(sigma dl) / sum(sigma^2) and n = sum(sigma c) / sum(sigma^2).

    Args:
        counts: (N,) encoder counts of the pulled tendon, >= 0.
        phi: (N,) bending angles (rad), >= 0.
        arc_length: (N,) arc lengths s (m), > 0.
        length: relaxed section length L0 (m).
        tendon_radius: tendon distance r from the backbone (m).

    Returns:
        ``(m, n)``: the length and compression slopes (m per count), floats.

    Raises:
        ShapeError, DtypeError, NonFiniteError and DomainError (with ``row``),
        FitError (no rows, or every count 0), GeometryError.
    """
    c, p, s = vectors(["counts", "phi", "arc_length"], counts, phi, arc_length)
    return _cable.fit_planar(c, p, s, scalar(length, "length"), scalar(tendon_radius, "tendon_radius"))
