import os
from typing import Literal, overload
from collections.abc import Iterable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cable import _cable
from cable.fit import BasisModel, PlanarModel, PolyModel
from cable.shape import Shapes

__all__ = ["Section", "Robot"]

class Section:
    length: float
    tendon_radius: float
    model: PolyModel | PlanarModel | BasisModel
    springs: bool
    tendon_angles: tuple[float, ...]
    name: str
    synthetic: bool
    def __init__(
        self,
        length: float,
        tendon_radius: float,
        model: PolyModel | PlanarModel | BasisModel,
        *,
        springs: bool = True,
        tendon_angles: ArrayLike | None = None,
        name: str = "section",
        synthetic: bool = False,
    ) -> None: ...

class Robot:
    def __init__(self, core: _cable.RobotCore) -> None: ...
    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Robot: ...
    def save(self, path: str | os.PathLike[str]) -> None: ...
    @classmethod
    def from_json(cls, text: str, source: str = "<string>") -> Robot: ...
    def to_json(self) -> str: ...
    @classmethod
    def from_sections(
        cls,
        sections: Iterable[Section],
        section_offset: float = ...,
        name: str | None = None,
        description: str | None = None,
    ) -> Robot: ...
    @property
    def sections(self) -> list[Section]: ...
    @property
    def n_sections(self) -> int: ...
    @property
    def count_len(self) -> int: ...
    @property
    def section_offset(self) -> float: ...
    @property
    def name(self) -> str | None: ...
    @property
    def description(self) -> str | None: ...
    def __len__(self) -> int: ...
    @overload
    def tip(
        self,
        counts: ArrayLike,
        strict: bool = False,
        return_cov: Literal[False] = False,
        errors: Literal["raise", "nan"] = "raise",
    ) -> NDArray[np.float64]: ...
    @overload
    def tip(
        self, counts: ArrayLike, strict: bool = False, *, return_cov: Literal[True], errors: Literal["raise"] = "raise"
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]: ...
    @overload
    def tip(
        self, counts: ArrayLike, strict: bool, return_cov: Literal[True], errors: Literal["raise"] = "raise"
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]: ...
    @overload
    def tip(
        self,
        counts: ArrayLike,
        strict: bool = False,
        return_cov: bool = False,
        errors: Literal["raise", "nan"] = "raise",
    ) -> NDArray[np.float64] | tuple[NDArray[np.float64], NDArray[np.float64]]: ...
    def poses(
        self, counts: ArrayLike, strict: bool = False, errors: Literal["raise", "nan"] = "raise"
    ) -> NDArray[np.float64]: ...
    def section_poses(
        self, counts: ArrayLike, strict: bool = False, errors: Literal["raise", "nan"] = "raise"
    ) -> NDArray[np.float64]: ...
    def backbone(
        self,
        counts: ArrayLike,
        points_per_section: int = 10,
        strict: bool = False,
        errors: Literal["raise", "nan"] = "raise",
    ) -> NDArray[np.float64]: ...
    def shapes(
        self, counts: ArrayLike, strict: bool = False, errors: Literal["raise", "nan"] = "raise"
    ) -> Shapes: ...
    def status(self, counts: ArrayLike, strict: bool = False) -> NDArray[np.uint8]: ...
    def coverage(self, counts: ArrayLike) -> NDArray[np.uint8]: ...
    def jacobian(self, counts: ArrayLike) -> NDArray[np.float64]: ...
    def ik(
        self, targets: ArrayLike, initial: ArrayLike | None = None, *, threads: int | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]: ...
