"""Input coercion shared by the public functions (private).

The compiled module takes float64 arrays of any layout and checks their shapes; this
layer only turns what users pass (lists, integer arrays, float32, ...) into float64
arrays and refuses dtypes that are not real numbers.
"""

from __future__ import annotations

import numpy as np

from cable.errors import ArgumentTypeError, DtypeError, ShapeError

_REAL_KINDS = "fiu"


def as_f64(x, name):
    """``x`` as a float64 array, without a copy when it already is one. Masked arrays
    are refused: their mask would be silently dropped."""
    if isinstance(x, np.ma.MaskedArray):
        raise DtypeError(
            f"{name}: masked arrays are not supported (the mask would be ignored); pass "
            "x.filled(np.nan) or drop the masked rows"
        )
    a = np.asarray(x)
    if a.dtype.kind not in _REAL_KINDS:
        raise DtypeError(
            f"{name}: expected a float or integer array, got dtype {a.dtype}"
        )
    if a.dtype != np.float64:
        a = a.astype(np.float64)
    return a


def rows(x, name, cols, single=False):
    """``x`` as float64 (N, cols). With ``single``, a (cols,) row is accepted too and
    promoted to (1, cols); the flag returned says so."""
    a = as_f64(x, name)
    if single and a.ndim == 1 and a.shape[0] == cols:
        return a[np.newaxis, :], True
    if a.ndim != 2 or a.shape[1] != cols:
        alt = f" or ({cols},)" if single else ""
        raise ShapeError(
            f"{name}: expected an array of shape (N, {cols}){alt}, got shape {a.shape}"
        )
    return a, False


def vectors(names, *xs):
    """Broadcasts ``xs`` to one shape (N,) of float64."""
    arrays = [as_f64(x, n) for x, n in zip(xs, names)]
    try:
        out = np.broadcast_arrays(*arrays)
    except ValueError:
        shapes = ", ".join(f"{n} {a.shape}" for n, a in zip(names, arrays))
        raise ShapeError(f"cannot broadcast {shapes} to one shape (N,)") from None
    if out[0].ndim != 1:
        shapes = ", ".join(f"{n} {a.shape}" for n, a in zip(names, arrays))
        raise ShapeError(f"expected 1-D arrays of shape (N,) (or scalars), got {shapes}")
    return out


def scalar(x, name):
    """A Python float from a real scalar."""
    a = np.asarray(x)
    if a.ndim != 0:
        raise ShapeError(f"{name}: expected a scalar, got an array of shape {a.shape}")
    if a.dtype.kind not in _REAL_KINDS:
        raise DtypeError(f"{name}: expected a real number, got dtype {a.dtype}")
    return float(a)


def angles(x):
    """Three tendon angles (rad) or None."""
    if x is None:
        return None
    a = as_f64(x, "tendon_angles")
    if a.shape != (3,):
        raise ShapeError(f"tendon_angles: expected shape (3,), got shape {a.shape}")
    return [float(v) for v in a]


def integer(x, name):
    """A Python int from an integral number (``2`` or ``2.0``, not ``2.5`` or ``"2"``)."""
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, float, np.integer, np.floating)):
        raise ArgumentTypeError(f"{name}: expected an integer, got {type(x).__name__}")
    try:
        i = int(x)
    except (OverflowError, ValueError):
        raise ArgumentTypeError(f"{name}: expected an integer, got {x!r}") from None
    if i != x:
        raise ArgumentTypeError(f"{name}: expected an integer, got {x!r}")
    return i
