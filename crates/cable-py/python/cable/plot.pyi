from collections.abc import Sequence
from typing import Any

from numpy.typing import ArrayLike

from cable.robot import Robot

__all__ = ["plot_backbone", "plot_robot", "set_equal_3d"]

# Axes are matplotlib's mpl_toolkits.mplot3d.Axes3D; typed Any so that matplotlib is
# not needed to type-check code that uses cable.
def set_equal_3d(ax: Any, points: ArrayLike | None = None) -> Any: ...
def plot_backbone(
    points: ArrayLike,
    ax: Any = None,
    sections: int | None = None,
    colors: Sequence[Any] | None = None,
    label: str | None = None,
    **line_kwargs: Any,
) -> Any: ...
def plot_robot(
    robot: Robot,
    counts: ArrayLike,
    ax: Any = None,
    points_per_section: int = 20,
    frames: bool = False,
    colors: Sequence[Any] | None = None,
    **line_kwargs: Any,
) -> Any: ...
