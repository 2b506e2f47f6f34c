import os
from collections.abc import Iterable, Mapping
from typing import Any, Final, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cable import _cable
from cable.robot import Robot, Section

__all__ = ["fit_section", "SectionFit", "HeldOut", "DEFAULT_FAMILIES"]

DEFAULT_FAMILIES: Final[tuple[str, ...]]

class HeldOut(NamedTuple):
    rows: NDArray[np.int64]
    measured: NDArray[np.float64]
    predicted: NDArray[np.float64]
    covariance: NDArray[np.float64]
    extrapolated: NDArray[np.bool_]

class SectionFit:
    report: dict[str, Any]
    name: str
    data_note: str
    def __init__(self, core: _cable.SelectionCore, name: str, data_note: str, model_arg: str) -> None: ...
    @property
    def family(self) -> str: ...
    @property
    def families(self) -> list[str]: ...
    @property
    def models(self) -> dict[str, dict[str, Any]]: ...
    @property
    def geometry(self) -> tuple[float, float, tuple[float, ...], bool]: ...
    def table(self) -> str: ...
    def to_json(self) -> str: ...
    def save(self, path: str | os.PathLike[str]) -> None: ...
    def robot(self) -> Robot: ...
    def section(self) -> Section: ...
    def held_out(self, family: str | None = None, method: str = "loo", seed: int = 1) -> HeldOut: ...

def fit_section(
    data: Mapping[str, Any] | None = None,
    *,
    counts: ArrayLike | None = None,
    phi: ArrayLike | None = None,
    theta: ArrayLike | None = None,
    arc_length: ArrayLike | None = None,
    length: float | None = None,
    tendon_radius: float | None = None,
    springs: bool = True,
    tendon_angles: ArrayLike | None = None,
    model: str = "auto",
    families: Iterable[str] | None = None,
    folds: int = 5,
    repeats: int = 5,
    loo: bool = True,
    thesis_rows: bool = False,
    name: str | None = None,
) -> SectionFit: ...
