"""The thesis' data sets, shipped inside the package (embedded at build time from the
single copy in the repository's ``data/`` directory), as numpy arrays in SI units.

* :func:`appendix_a`: 196 rows of 3D distal-section data (Appendix A).
* :func:`appendix_b`: 126 rows of 3D middle-section data (Appendix B, phi and lambda
  columns un-swapped); ``in_thesis_fit`` marks the 124 rows the thesis fitted.
* :func:`planar`: the single-tendon bends of listings D.1-D.3.
* :func:`appendix_c`: the printed coefficient matrices.

Fields of the 3D sets: ``row`` (printed 1-based row number), ``sigma1``, ``sigma2``,
``sigma3`` (encoder counts), ``counts`` ((N, 3) of the three), ``phi`` (bending angle,
rad), ``lambda_`` (radius of curvature, m), ``theta`` (bending-plane angle, rad), ``s``
(arc length lambda * phi, m). Planar sets: ``sigma``, ``phi``, ``lambda_`` (``inf``
when straight), ``s``.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from cable import _cable

__all__ = [
    "Dataset",
    "appendix_a",
    "appendix_b",
    "planar",
    "planar_names",
    "printed_planar",
    "appendix_c",
    "csv_text",
]


class Dataset(Mapping):
    """A shipped data set: a read-only mapping from field name to numpy array, plus the
    geometry of the section it was measured on.

    Attributes:
        name: the data set's name (``appendix_a``, ``planar_distal_left``, ...).
        source: the file in ``data/`` it was embedded from.
        length: relaxed length L0 of the measured section (m).
        tendon_radius: tendon distance r of the measured section (m).
    """

    __slots__ = ("name", "source", "length", "tendon_radius", "_fields")

    def __init__(self, name, source, length, tendon_radius, fields):
        self.name = name
        self.source = source
        self.length = length
        self.tendon_radius = tendon_radius
        self._fields = dict(fields)

    def __getitem__(self, key):
        return self._fields[key]

    def __iter__(self):
        return iter(self._fields)

    def __len__(self):
        return len(self._fields)

    @property
    def num_rows(self):
        """Number of measurements N."""
        return len(next(iter(self._fields.values())))

    def targets(self):
        """The fit targets of a 3D set: (N, 4) columns c, l1, l2, l3 (m), the measured
        shapes through eqs. 5.20-5.25 (as listing D.6), for :meth:`cable.PolyModel.fit`.
        """
        from cable.shape import lengths_from_shape, split_compression

        if "theta" not in self._fields:
            raise KeyError("targets() needs a 3D data set (with theta)")
        obs = lengths_from_shape(self["phi"], self["theta"], self["s"], self.length, self.tendon_radius)
        c, modeled = split_compression(obs)
        return np.column_stack((c, modeled))

    def __repr__(self):
        return f"Dataset({self.name!r}, rows={self.num_rows}, fields={list(self._fields)})"


def _spatial(name, length):
    return Dataset(name, f"data/{_FILES[name]}", length, _cable.THESIS_TENDON_RADIUS_M, _cable.dataset(name))


_FILES = {
    "appendix_a": "appendix_a_distal.csv",
    "appendix_b": "appendix_b_middle.csv",
}


def appendix_a():
    """Appendix A: 196 rows of 3D data for the distal section (L0 = 0.34 m,
    r = 0.00213 m). Fields as in the module docstring; arrays (196,) or (196, 3)."""
    return _spatial("appendix_a", _cable.THESIS_DISTAL_LENGTH_M)


def appendix_b():
    """Appendix B: 126 rows of 3D data for the middle section (L0 = 0.45 m,
    r = 0.00213 m), plus the boolean ``in_thesis_fit`` (False for rows 85 and 92,
    which the thesis left out of its fit)."""
    return _spatial("appendix_b", _cable.THESIS_MIDDLE_LENGTH_M)


def planar_names():
    """Names of the planar sets: ``distal_left``, ``distal_right``, ``middle_right``,
    ``middle_left``."""
    return [s[0] for s in _cable.planar_sets()]


def planar(name):
    """A planar single-tendon data set (listings D.1-D.3).

    Args:
        name: one of :func:`planar_names` (a ``planar_`` prefix is accepted).

    Returns:
        :class:`Dataset` with (N,) fields ``sigma`` (counts), ``phi`` (rad), ``lambda_``
        (m, ``inf`` for the straight row) and ``s`` (m).

    Raises:
        UnknownNameError: no such set.
    """
    name = str(name)
    if name.startswith("planar_"):
        name = name[len("planar_"):]
    full = f"planar_{name}"
    fields = _cable.dataset(full)
    length = _cable.THESIS_DISTAL_LENGTH_M if name.startswith("distal") else _cable.THESIS_MIDDLE_LENGTH_M
    return Dataset(full, f"data/{full}.csv", length, _cable.THESIS_TENDON_RADIUS_M, fields)


def printed_planar(name):
    """The slopes (m, n) printed in the thesis for a planar set (m per count)."""
    for set_name, _listing, m, n in _cable.planar_sets():
        if set_name == name or f"planar_{set_name}" == name:
            return (m, n)
    # raises UnknownNameError with the list of names
    _cable.dataset(f"planar_{name}")
    raise AssertionError("unreachable")


def appendix_c(which):
    """The coefficient matrix printed in Appendix C.

    Args:
        which: ``"distal"`` or ``"middle"``.

    Returns:
        (27, 4) float64, Appendix C order (row k multiplies s1^p1 s2^p2 s3^p3,
        k = 9 p1 + 3 p2 + p3), columns c, l1, l2, l3 (m per count^p); NaN where the
        source is illegible. The middle matrix's rows with s1 s2 s3 are the thesis'
        never-moved random start values, not a model.
    """
    return _cable.appendix_c(str(which))


def csv_text(name):
    """The shipped CSV text of ``appendix_a``, ``appendix_b``, ``appendix_c_distal``,
    ``appendix_c_middle`` or ``planar_<set>``, byte for byte as in ``data/``."""
    return _cable.dataset_csv(str(name))
