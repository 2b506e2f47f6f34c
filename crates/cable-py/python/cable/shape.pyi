from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Shapes", "shape_from_lengths", "lengths_from_shape", "split_compression", "shape_poses"]

@dataclass(frozen=True, eq=False)
class Shapes:
    curvature: NDArray[np.float64]
    phi: NDArray[np.float64]
    theta: NDArray[np.float64]
    arc_length: NDArray[np.float64]
    radius: NDArray[np.float64]
    def __len__(self) -> int: ...
    @property
    def shape(self) -> tuple[int, ...]: ...

def shape_from_lengths(
    lengths: ArrayLike,
    length: float,
    tendon_radius: float,
    compression: ArrayLike | None = None,
    tendon_angles: ArrayLike | None = None,
) -> Shapes: ...
def lengths_from_shape(
    phi: ArrayLike,
    theta: ArrayLike,
    arc_length: ArrayLike,
    length: float,
    tendon_radius: float,
    tendon_angles: ArrayLike | None = None,
) -> NDArray[np.float64]: ...
def split_compression(
    observed: ArrayLike, springs: bool = True
) -> tuple[NDArray[np.float64], NDArray[np.float64]]: ...
def shape_poses(
    phi: ArrayLike, theta: ArrayLike, arc_length: ArrayLike, section_offset: float = ...
) -> NDArray[np.float64]: ...
