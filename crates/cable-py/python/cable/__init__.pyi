from cable import datasets as datasets, thesis as thesis
from cable.errors import (
    ArgumentTypeError as ArgumentTypeError,
    CableError as CableError,
    CalibrationError as CalibrationError,
    CoverageError as CoverageError,
    DomainError as DomainError,
    DtypeError as DtypeError,
    FitError as FitError,
    GeometryError as GeometryError,
    NonFiniteError as NonFiniteError,
    ShapeError as ShapeError,
    UnknownNameError as UnknownNameError,
)
from cable.fit import (
    COVERED as COVERED,
    OUTSIDE_RANGE as OUTSIDE_RANGE,
    UNSEEN_PATTERN as UNSEEN_PATTERN,
    BEYOND_DATA as BEYOND_DATA,
    BasisModel as BasisModel,
    PlanarModel as PlanarModel,
    PolyModel as PolyModel,
    fit_planar as fit_planar,
)
from cable.rig import Rig as Rig, connect as connect
from cable.robot import Robot as Robot, Section as Section
from cable.robot_fit import RobotFit as RobotFit, fit_robot as fit_robot
from cable.selection import SectionFit as SectionFit, fit_section as fit_section
from cable.shape import (
    Shapes as Shapes,
    lengths_from_shape as lengths_from_shape,
    shape_from_lengths as shape_from_lengths,
    shape_poses as shape_poses,
    split_compression as split_compression,
)

__version__: str
__all__ = [
    "__version__",
    "ArgumentTypeError",
    "CableError",
    "CalibrationError",
    "CoverageError",
    "DomainError",
    "DtypeError",
    "FitError",
    "GeometryError",
    "NonFiniteError",
    "ShapeError",
    "UnknownNameError",
    "COVERED",
    "OUTSIDE_RANGE",
    "UNSEEN_PATTERN",
    "BEYOND_DATA",
    "PlanarModel",
    "PolyModel",
    "BasisModel",
    "fit_planar",
    "fit_section",
    "SectionFit",
    "fit_robot",
    "RobotFit",
    "Robot",
    "Section",
    "Rig",
    "connect",
    "Shapes",
    "lengths_from_shape",
    "shape_from_lengths",
    "shape_poses",
    "split_compression",
    "datasets",
    "thesis",
]
