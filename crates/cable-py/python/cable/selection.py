"""One section's calibration by model selection: :func:`fit_section`.

The same code as ``cable-cli fit --model auto|FAMILY`` (``cable_calib::selection``, in
Rust, with the GIL released): every candidate family is fitted on all rows and
cross-validated on the tip position error against the measured shapes (leave-one-out
and repeated k-fold, every fold refitted from its own training rows, hyperparameters
included); the least complex family within 1% of the best repeated k-fold tip RMS is
chosen. Every model carries a predictive covariance (``robot.tip(counts,
return_cov=True)``).

The families (names as on the command line): ``thesis27`` (the 27-term tensor quadratic
of eq. 5.38, least squares), ``poly1`` .. ``poly4`` (all monomials of total degree <= d),
``ridge27`` and ``ridge1`` .. ``ridge4`` (ridge penalty chosen by leave-one-out tip
error), ``polar1`` .. ``polar4`` (degree d predicting the polar form of the shape),
``kernel`` and ``kernel_sqrt`` (a Gaussian-process kernel model with fitted length
scales, on raw or square-root-warped counts). :data:`DEFAULT_FAMILIES` are the
candidates of ``model="auto"``.

Units: metres (tip errors and their keys ``*_m`` in metres), radians, m^2 for
covariances; counts are encoder pulses.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from typing import NamedTuple

import numpy as np

from cable import _cable
from cable._arrays import angles, as_f64, integer, rows, scalar, vectors
from cable.errors import ArgumentTypeError, FitError, ShapeError, UnknownNameError

__all__ = ["fit_section", "SectionFit", "HeldOut", "DEFAULT_FAMILIES"]

#: The candidate families of ``model="auto"``, as ``cable-cli fit --model auto``
#: (``cable_calib::selection::Family::defaults``): thesis27, poly1, poly2, poly3, ridge27,
#: ridge3, polar3, kernel, kernel_sqrt.
DEFAULT_FAMILIES = tuple(_cable.default_families())


class HeldOut(NamedTuple):
    """Held-out predictions of one family on the fitted rows (:meth:`SectionFit.held_out`).

    Attributes:
        rows: (N,) int row labels (the data's ``row`` column, else 1..N).
        measured: (N, 3) tips of the measured shapes (m), in the section's base frame.
        predicted: (N, 3) tips predicted by the model fitted without the row (m); NaN
            where that fit or its shape failed.
        covariance: (N, 3, 3) predictive covariance of a new measurement (m^2); +inf
            where unbounded, NaN where unavailable.
        extrapolated: (N,) bool, the row lay outside the data of the model that
            predicted it.
    """

    rows: np.ndarray
    measured: np.ndarray
    predicted: np.ndarray
    covariance: np.ndarray
    extrapolated: np.ndarray


def _stem(source):
    """The file stem of a data set's source (``appendix_a_distal``), as the CLI's default
    section name; ``section`` when the data came from no file."""
    base = os.path.basename(str(source))
    stem, _ = os.path.splitext(base)
    return "section" if not stem or stem.startswith("<") else stem


class SectionFit:
    """The outcome of :func:`fit_section`: the chosen family and the comparison of all.

    Attributes:
        family: the chosen family's name (``kernel_sqrt``, ``polar3``, ...).
        report: the report, the same dict as ``cable-cli fit --format json`` prints
            minus the command's context keys (``selection``, ``data``, ``out``,
            ``section``): ``model``, ``rows``, ``rank``, ``condition_number``,
            ``undetermined``, ``rms``, ``cv_rms``, ``tip_rms``, ``tip_cv_rms``,
            ``tip_cv_median``, ``tip_kfold_rms``, ``folds``, ``repeats`` and ``models``
            (one dict per candidate: ``family``, ``chosen``, ``error``, ``terms``,
            ``effective_parameters``, ``tip_rms_m``, ``tip_cv_rms_m``,
            ``tip_cv_median_m``, ``tip_kfold_rms_m``, ``tip_kfold_rms_sd_m``,
            ``chi2_68``, ``axis_1sd``, ``extrapolated_rows``, ``dominant_rows``). Metres;
            None where a key does not apply or was not computed.
        name: the section's name in the calibration file.
        data_note: what the model was fitted to, as stored in the file.
    """

    __slots__ = ("_core", "report", "name", "data_note", "_model_arg")

    def __init__(self, core, name, data_note, model_arg):
        if not isinstance(core, _cable.SelectionCore):
            raise ArgumentTypeError("use cable.fit_section to make a SectionFit")
        self._core = core
        self.report = json.loads(core.report_json())
        self.name = str(name)
        self.data_note = str(data_note)
        self._model_arg = str(model_arg)

    @property
    def family(self):
        """The chosen family's name."""
        return self._core.family

    @property
    def families(self):
        """The candidates' names, in the order they were given."""
        return list(self._core.families)

    @property
    def models(self):
        """The comparison: a dict from family name to its entry of ``report["models"]``,
        in candidate order (tip errors in m)."""
        return {m["family"]: m for m in self.report["models"]}

    @property
    def geometry(self):
        """``(length m, tendon_radius m, tendon_angles rad (3,), springs)``."""
        length, radius, ang, springs = self._core.geometry
        return (length, radius, tuple(ang), springs)

    def table(self):
        """The comparison as text, one line per family (mm; ``*`` marks the chosen one):
        terms, training, leave-one-out RMS and median, k-fold mean +- sd over seeds and
        the chi-squared 68% coverage of the held-out rows."""
        r = self.report

        def mm(v):
            return "-" if v is None else f"{v * 1e3:.1f}"

        lines = [
            f"  {'family':<12} {'terms':>6} {'train':>8} {'LOO':>8} {'median':>8} "
            f"{str(r['folds']) + '-fold':>15} {'chi2 68%':>8}"
        ]
        for m in r["models"]:
            if m["error"] is not None:
                lines.append(f"  {m['family']:<12} failed: {m['error']}")
                continue
            kf = (
                "-"
                if m["tip_kfold_rms_m"] is None
                else f"{m['tip_kfold_rms_m'] * 1e3:.1f} +- {m['tip_kfold_rms_sd_m'] * 1e3:.1f}"
            )
            chi = "-" if m["chi2_68"] is None else f"{m['chi2_68']:.2f}"
            lines.append(
                f"{'*' if m['chosen'] else ' '} {m['family']:<12} {m['terms']:>6} {mm(m['tip_rms_m']):>8} "
                f"{mm(m['tip_cv_rms_m']):>8} {mm(m['tip_cv_median_m']):>8} {kf:>15} {chi:>8}"
            )
        return "\n".join(lines)

    def to_json(self):
        """A one-section calibration file with the chosen model (pretty JSON text), as
        ``cable-cli fit --out`` writes; :meth:`cable.Robot.from_json` reads it."""
        description = (
            f"Section `{self.name}` fitted by `cable.fit_section(model={self._model_arg!r})` "
            f"({self.family} family) to {self.data_note}."
        )
        return self._core.file_json(self.name, self.data_note, description)

    def save(self, path):
        """Writes :meth:`to_json` to ``path`` (str or os.PathLike)."""
        with open(os.fspath(path), "w", encoding="utf-8") as f:
            f.write(self.to_json())

    def robot(self):
        """A one-section :class:`cable.Robot` with the chosen model."""
        from cable.robot import Robot

        return Robot.from_json(self.to_json(), f"<fit_section {self.name}>")

    def section(self):
        """The chosen model as a :class:`cable.Section` (its model a
        :class:`cable.BasisModel`), for :meth:`cable.Robot.from_sections`."""
        return self.robot().sections[0]

    def held_out(self, family=None, method="loo", seed=1):
        """Held-out predictions with their covariances, for plots and calibration
        checks: each row predicted by ``family`` refitted without it (``method="loo"``)
        or without its fold (``"kfold"``: the k folds of ``seed``, as in the report).
        Reruns that cross-validation (kernel families: seconds to a minute).

        Args:
            family: a family name; default the chosen one.
            method: ``"loo"`` or ``"kfold"``.
            seed: the k-fold seed (1 .. ``repeats`` are the report's).

        Returns:
            :class:`HeldOut`.

        Raises:
            UnknownNameError: unknown family or method.
        """
        fam = self.family if family is None else str(family)
        measured, predicted, cov, extrapolated = self._core.held_out(fam, str(method), integer(seed, "seed"))
        return HeldOut(np.asarray(self._core.rows, dtype=np.int64), measured, predicted, cov, extrapolated)

    def __repr__(self):
        return f"SectionFit(family={self.family!r}, name={self.name!r}, rows={self.report['rows']})"


def _field(data, *names):
    for n in names:
        if n in data:
            return data[n]
    return None


def fit_section(
    data=None,
    *,
    counts=None,
    phi=None,
    theta=None,
    arc_length=None,
    length=None,
    tendon_radius=None,
    springs=True,
    tendon_angles=None,
    model="auto",
    families=None,
    folds=5,
    repeats=5,
    loo=True,
    thesis_rows=False,
    name=None,
):
    """Fits one section's count model to measured shapes, choosing the family by
    cross-validated tip error (``cable-cli fit --model auto``), or fitting and
    cross-validating one family (``model="poly3"``, ...).

    Give the measurements either as a data set (``cable.datasets.appendix_a()``, or any
    mapping with ``counts`` (N, 3), ``phi`` and ``theta`` (N,) rad and ``lambda_`` or
    ``s`` (N,) m), or as arrays ``counts``, ``phi``, ``theta``, ``arc_length``.

    Args:
        data: a :class:`cable.datasets.Dataset` (its ``length`` and ``tendon_radius``
            are the defaults of the geometry) or a mapping of arrays; or None.
        counts: (N, 3) encoder counts sigma1..3 (without ``data``).
        phi: (N,) bending angles (rad), >= 0.
        theta: (N,) bending-plane angles (rad).
        arc_length: (N,) arc lengths s (m), > 0 (ignored where phi = 0: a straight row
            has arc length ``length``, as in the CLI).
        length: relaxed section length L0 (m); default ``data.length``.
        tendon_radius: tendon distance r (m); default ``data.tendon_radius``.
        springs: whether the section compresses.
        tendon_angles: (3,) tendon angles (rad); default (0, 2 pi/3, 4 pi/3).
        model: ``"auto"`` or one family name.
        families: with ``"auto"``, the candidate names (a list, or one name as a
            str); default :data:`DEFAULT_FAMILIES`.
        folds: folds of the repeated k-fold cross-validation (>= 2).
        repeats: its repeats (seeds 1..repeats, >= 1).
        loo: also leave-one-out (one refit per row; the kernel families make it slow:
            about a minute for Appendix A).
        thesis_rows: only the rows with ``in_thesis_fit`` (Appendix B: the 124 the
            thesis fitted), as ``cable-cli fit --thesis-rows``.
        name: the section's name in the file; default the data file's stem
            (``appendix_a_distal``), else ``section``.

    Returns:
        :class:`SectionFit`.

    Raises:
        ShapeError, DtypeError: arrays of the wrong shape or dtype.
        NonFiniteError, DomainError: a bad row (``row`` says which): NaN, phi < 0,
            arc length <= 0.
        GeometryError: invalid length, tendon radius or tendon angles.
        UnknownNameError: an unknown family name.
        FitError: no family could be fitted, fewer rows than folds, folds < 2,
            repeats < 1, no candidates.
        ArgumentTypeError: both ``data`` and arrays given, or arguments missing.
    """
    arrays = {"counts": counts, "phi": phi, "theta": theta, "arc_length": arc_length}
    row_labels = None
    if data is not None:
        given = [k for k, v in arrays.items() if v is not None]
        if given:
            raise ArgumentTypeError(f"fit_section: give either data or arrays, not both (got data and {', '.join(given)})")
        if not isinstance(data, Mapping):
            raise ArgumentTypeError("data: expected a cable.datasets.Dataset or a mapping of arrays")
        missing = [k for k in ("counts", "phi", "theta") if k not in data]
        if missing or ("lambda_" not in data and "s" not in data):
            raise ArgumentTypeError(
                "data: expected fields counts, phi, theta and lambda_ or s; missing "
                + ", ".join(missing + ([] if ("lambda_" in data or "s" in data) else ["lambda_/s"]))
            )
        c, _ = rows(data["counts"], "counts", 3)
        p, t = vectors(["phi", "theta"], data["phi"], data["theta"])
        if "lambda_" in data:
            radius = as_f64(data["lambda_"], "lambda_")
        else:
            radius = None
            arc = as_f64(data["s"], "s")
        if "row" in data:
            row_labels = [int(r) for r in np.asarray(data["row"])]
        source = getattr(data, "source", "<data>")
        if length is None:
            length = getattr(data, "length", None)
        if tendon_radius is None:
            tendon_radius = getattr(data, "tendon_radius", None)
        keep = None
        if thesis_rows:
            if "in_thesis_fit" not in data:
                raise ArgumentTypeError("thesis_rows: the data set has no in_thesis_fit field")
            keep = np.asarray(data["in_thesis_fit"], dtype=bool)
    else:
        missing = [k for k, v in arrays.items() if v is None]
        if missing:
            raise ArgumentTypeError(f"fit_section: give data, or counts, phi, theta and arc_length (missing {', '.join(missing)})")
        if thesis_rows:
            raise ArgumentTypeError("thesis_rows: needs a data set with an in_thesis_fit field")
        c, _ = rows(counts, "counts", 3)
        p, t, arc = vectors(["phi", "theta", "arc_length"], phi, theta, arc_length)
        radius = None
        source = "<arrays>"
        keep = None
    if length is None or tendon_radius is None:
        raise ArgumentTypeError("fit_section: length and tendon_radius are needed (the data set has none)")
    n = c.shape[0]
    if p.shape[0] != n:
        raise ShapeError(f"phi: expected shape ({n},) to match counts, got shape {p.shape}")
    if radius is None:
        if arc.shape != (n,):
            raise ShapeError(f"arc_length: expected shape ({n},) to match counts, got shape {arc.shape}")
        with np.errstate(divide="ignore", invalid="ignore"):
            # lambda = s / phi, infinite when straight (as the CLI reads an `s_m` column)
            radius = np.where(p == 0.0, np.inf, arc / np.where(p == 0.0, 1.0, p))
    elif radius.shape != (n,):
        raise ShapeError(f"lambda_: expected shape ({n},) to match counts, got shape {radius.shape}")
    if row_labels is None:
        row_labels = list(range(1, n + 1))
    if keep is not None:
        c, p, t, radius = c[keep], p[keep], t[keep], radius[keep]
        row_labels = [r for r, k in zip(row_labels, keep) if k]
        note = f"{len(row_labels)} rows with in_thesis_fit = true"
    else:
        note = f"all {n} rows"
    model = str(model)
    if model == "auto":
        if families is None:
            fams = list(DEFAULT_FAMILIES)
        elif isinstance(families, str):
            # one name, not its characters
            fams = [families]
        else:
            fams = [str(f) for f in families]
    else:
        if families is not None:
            raise ArgumentTypeError(f"families: only with model='auto' (got model={model!r})")
        if model in ("poly27", "planar"):
            raise UnknownNameError(
                f"model: `{model}` has no predictive uncertainty and is not a selection family; use "
                "cable.PolyModel.fit / cable.fit_planar, or `thesis27` (the same 27-term basis, with "
                "its covariance)"
            )
        fams = [model]
    folds_i, repeats_i = integer(folds, "folds"), integer(repeats, "repeats")
    if folds_i < 2 or repeats_i < 1:
        raise FitError(f"folds must be >= 2 and repeats >= 1 (got {folds_i} and {repeats_i})")
    ang = angles(tendon_angles)
    core = _cable.SelectionCore.fit(
        np.ascontiguousarray(c),
        np.ascontiguousarray(p),
        np.ascontiguousarray(t),
        np.ascontiguousarray(radius),
        row_labels,
        scalar(length, "length"),
        scalar(tendon_radius, "tendon_radius"),
        bool(springs),
        ang,
        fams,
        folds_i,
        repeats_i,
        bool(loo),
        str(source),
    )
    return SectionFit(core, _stem(source) if name is None else name, f"{source} ({note})", model)
