from typing import Any, Final

from cable.robot import Robot

__all__ = [
    "BASE_LENGTH",
    "MIDDLE_LENGTH",
    "DISTAL_LENGTH",
    "TENDON_RADIUS",
    "SECTION_OFFSET",
    "robot",
    "three_section_robot",
    "planar_robot",
    "reproduction",
]

BASE_LENGTH: Final[float]
MIDDLE_LENGTH: Final[float]
DISTAL_LENGTH: Final[float]
TENDON_RADIUS: Final[float]
SECTION_OFFSET: Final[float]

def robot() -> Robot: ...
def three_section_robot() -> Robot: ...
def planar_robot() -> Robot: ...
def reproduction() -> dict[str, Any]: ...
