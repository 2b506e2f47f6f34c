"""The exceptions of ``cable``: one hierarchy rooted at :class:`CableError`.

Every error that ``cable`` raises on purpose is a :class:`CableError`. The classes also
derive from the built-in exception that fits (``ValueError`` for bad values and shapes,
``TypeError`` for a wrong dtype, ``LookupError`` for an unknown name), so code written
against the built-ins keeps working.

Errors about one row of a batch carry its 0-based index in ``row`` (and the section,
0 = base, in ``section`` for robot batches); the message starts with ``row <i>``.

File-system errors of :meth:`cable.Robot.load` / :meth:`cable.Robot.save` are the
ordinary ``OSError`` subclasses (``FileNotFoundError``, ...).
"""

from __future__ import annotations

__all__ = [
    "CableError",
    "ShapeError",
    "DtypeError",
    "ArgumentTypeError",
    "NonFiniteError",
    "DomainError",
    "GeometryError",
    "CoverageError",
    "FitError",
    "CalibrationError",
    "UnknownNameError",
]


class CableError(Exception):
    """Root of every exception raised by ``cable``.

    Attributes:
        row: 0-based index of the offending row of a batch, or None.
        section: 0-based index of the offending section (0 = base), or None.
    """

    def __init__(self, message, row=None, section=None):
        super().__init__(message)
        self.row = row
        self.section = section

    def __reduce__(self):
        return (type(self), (str(self), self.row, self.section))


class ShapeError(CableError, ValueError):
    """An array has the wrong number of dimensions or the wrong size along one."""


class DtypeError(CableError, TypeError):
    """An array is not of a real numeric dtype (float, signed or unsigned integer), or is
    a masked array (whose mask would be ignored)."""


class ArgumentTypeError(CableError, TypeError):
    """An argument is of the wrong kind: a float where an integer is needed, an object
    of the wrong class, or arguments that do not go together."""


class NonFiniteError(CableError, ValueError):
    """An input is NaN or infinite; ``row`` says which row."""


class DomainError(CableError, ValueError):
    """A value is outside its domain: a negative bending angle, a non-positive length,
    length changes that leave no arc length, zero points per section, ..."""


class GeometryError(DomainError):
    """The section geometry is invalid: L0 or r not positive or not finite, or tendon
    angles that do not determine the shape."""


class CoverageError(DomainError):
    """``strict=True``: counts lie outside the data a section's model was fitted on
    (outside a channel's range, or pulling a combination of tendons never seen)."""


class FitError(CableError, ValueError):
    """A model cannot be fitted (no rows, no non-zero counts, ...)."""


class CalibrationError(CableError, ValueError):
    """A calibration file (or model description) is malformed or inconsistent; the
    message names the file and the field."""


class UnknownNameError(CableError, LookupError):
    """No data set, matrix or shipped robot has this name; the message lists the known
    ones."""
