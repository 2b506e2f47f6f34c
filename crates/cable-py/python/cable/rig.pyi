import os
from collections.abc import Iterator, Sequence
from types import TracebackType
from typing import Any, Final, Literal, TypedDict

import numpy as np
from numpy.typing import NDArray

from cable._cable import RigCore
from cable.robot import Robot

__all__ = ["Rig", "connect", "SIM_KINDS"]

SIM_KINDS: Final[tuple[str, ...]]

class Sample(TypedDict):
    t_s: float
    counts: NDArray[np.int64]
    position: NDArray[np.int64]
    tip_m: NDArray[np.float64] | None

_Path = str | os.PathLike[str]

def connect(
    ports: _Path | Sequence[_Path] | None = None,
    calib: _Path | Robot | None = None,
    *,
    sim_boards: int | None = None,
    firmware: str = "builtin",
    settle_timeout_s: float = 15.0,
    open_timeout_s: float = 3.0,
    plant: _Path | Robot | None = None,
) -> Rig: ...

class Rig:
    def __init__(self, core: RigCore) -> None: ...
    @property
    def ports(self) -> list[str]: ...
    @property
    def n_boards(self) -> int: ...
    @property
    def robot(self) -> Robot | None: ...
    @property
    def sim_kind(self) -> str | None: ...
    @property
    def closed(self) -> bool: ...
    def sample(self) -> Sample: ...
    def stream(self, duration_s: float | None = None) -> Iterator[Sample]: ...
    def goto(
        self,
        position: Sequence[int] | NDArray[np.integer[Any]] | None = None,
        *,
        xyz: Sequence[float] | NDArray[np.floating[Any]] | None = None,
        board: int | None = None,
        tolerance: int | None = None,
        timeout_s: float = 30,
        force: bool = False,
        feedback: _Path | None = None,
        tolerance_mm: float | None = None,
        max_moves: int = 30,
        registration: _Path | None = None,
        samples_out: _Path | None = None,
    ) -> dict[str, Any]: ...
    def send(self, commands: str, board: int | None = None) -> None: ...
    def record(self, path: _Path, duration_s: float | None) -> int: ...
    def close(self) -> None: ...
    def __enter__(self) -> Rig: ...
    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> Literal[False]: ...
