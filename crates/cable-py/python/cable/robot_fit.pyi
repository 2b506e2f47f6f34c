from dataclasses import dataclass
from typing import Any, Literal

from numpy.typing import ArrayLike

from cable.robot import Robot

__all__ = ["fit_robot", "RobotFit"]

@dataclass(frozen=True)
class RobotFit:
    robot: Robot
    report: dict[str, Any]
    @property
    def estimates(self) -> list[dict[str, Any]]: ...
    @property
    def held_out(self) -> dict[str, Any] | None: ...

def fit_robot(
    robot: Robot,
    counts: ArrayLike,
    tips: ArrayLike,
    cov: ArrayLike | None = None,
    *,
    folds: int = 5,
    model_prior: float | None = None,
    seed: int = 1,
    model_correction: Literal["kernel", "none"] | None = None,
) -> RobotFit: ...
