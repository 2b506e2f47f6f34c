"""The exceptions of ``cable``: one hierarchy rooted at :class:`CableError`.

Every error that ``cable`` raises on purpose is a :class:`CableError`. The classes also
derive from the built-in exception that fits (``ValueError`` for bad values and shapes,
``TypeError`` for a wrong dtype, ``LookupError`` for an unknown name), so code written
against the built-ins keeps working.

Errors about one row of a batch carry its 0-based index in ``row`` (and the section,
0 = base, in ``section`` for robot batches); the message starts with ``row <i>``.

The boards (:func:`cable.connect`, :class:`cable.Rig`) raise :class:`RigError` and its
subclasses, each with the message ``cable-cli`` prints for the same failure.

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
    "RigError",
    "PortError",
    "BoardSilentError",
    "LimitError",
    "CommandError",
    "GotoError",
    "RigTimeoutError",
    "SimulatorError",
    "SettleWarning",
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


class RigError(CableError):
    """The boards of a :class:`cable.Rig` failed or refused (the driver's errors)."""


class PortError(RigError, OSError):
    """A port is missing, busy or not permitted, or its device vanished."""


class BoardSilentError(RigError):
    """A board sends no valid line (wrong port, wrong firmware, hung)."""


class LimitError(RigError, ValueError):
    """A target or a move is outside the count range the calibration was fitted on
    (pass ``force=True`` to go anyway)."""


class CommandError(RigError, ValueError):
    """A request the boards cannot take: an unknown command byte, no such board, a
    calibration that does not match the boards, a board busy."""


class GotoError(RigError):
    """A goto ended without reaching its target (a stalled tendon, a tip outside its
    tolerance). ``report`` holds the dict the goto would have returned."""

    def __init__(self, message, report=None):
        super().__init__(message)
        self.report = report

    def __reduce__(self):
        return (type(self), (str(self), self.report))


class RigTimeoutError(GotoError, TimeoutError):
    """A goto did not reach its target within ``timeout_s``; ``report`` as for
    :class:`GotoError`."""


class SimulatorError(RigError):
    """Simulated boards could not start (no pseudo-terminal, an emulated firmware not
    built: the message names what to install or build)."""


class SettleWarning(UserWarning):
    """A warning, not an error: a :class:`cable.Rig` command (``send``, ``goto``,
    ``close``) waited ``settle_timeout_s`` for the boards it moved to come to rest and a
    board still moved. The message names the board, which tendon's counter changed and by
    how much during the wait, and how long it waited (the warning ``cable-cli`` prints);
    the session was saved while the board moved (its state file records it). The command
    itself was done. Turn it into an error with ``warnings.simplefilter("error",
    SettleWarning)``."""
