"""A whole robot calibrated from tracked tips: :func:`fit_robot` (``cable-cli fit-robot``).

Each section's length, tendon radius, tendon-pattern rotation and encoder gain per channel,
and the inter-section offset, are fitted jointly to samples of counts and measured tip
positions, starting from the robot's per-section calibrations (kinematic calibration,
``docs/robot-calibration.md``); optionally the poly27 count models' coefficients too, and
each section's shape corrected from the tips (``model_correction="kernel"``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from cable import _cable
from cable._arrays import as_f64, rows
from cable.errors import ArgumentTypeError, ShapeError
from cable.robot import Robot

__all__ = ["fit_robot", "RobotFit"]


@dataclass(frozen=True)
class RobotFit:
    """The outcome of :func:`fit_robot`.

    Attributes:
        robot: the refined :class:`Robot` (save it with ``robot.save(path)``).
        report: the report as ``cable-cli fit-robot --format json`` prints it (SI units):
            ``estimates`` (``section``, ``parameter``, ``value``, ``sd``), ``fixed``
            (``section``, ``parameter``, ``reason``), ``samples``, ``iterations``,
            ``start_tip_rms_m``, ``training_tip_rms_m``, ``held_out`` (``folds``,
            ``start_tip_rms_m``, ``refined_tip_rms_m``, ``start_tip_median_m``,
            ``refined_tip_median_m``; None with ``folds=0``), ``model_correction``
            (None, or with ``model_correction="kernel"``: ``families``,
            ``length_scales`` (per section, one per count channel, in counts scaled to [0, 1] over
            the channel's count range), ``weight_sd_m``, ``noise_sd``, ``covariance_scale``,
            ``covariance_from_held_out``).
    """

    robot: Robot
    report: dict

    @property
    def estimates(self):
        """The fitted corrections: dicts of ``section`` (None for the offset),
        ``parameter`` (``length_m``, ``tendon_radius_scale``, ``pattern_rotation_rad``,
        ``gain1``..``gain3``, ``section_offset_rad``), ``value`` and its ``sd``."""
        return self.report["estimates"]

    @property
    def held_out(self):
        """The k-fold held-out tip error of the refined robot beside the starting
        robot's (m), or None without folds."""
        return self.report["held_out"]


def fit_robot(robot, counts, tips, cov=None, *, folds=5, model_prior=None, seed=1, model_correction=None):
    """Refines a robot's calibration from tracked tips (``cable-cli fit-robot``).

    Args:
        robot: the starting :class:`Robot` (its per-section calibrations).
        counts: (N, 3 x sections) encoder counts, base to tip.
        tips: (N, 3) measured tip positions (m) in the robot's base frame.
        cov: optional (N, 3, 3) covariances of the measured tips (m²), symmetric
            positive definite; the residuals are whitened by them.
        folds: folds of the held-out tip error (every fold refitted); 0 skips it.
        model_prior: also refine the poly27 count models' coefficients, held near the
            start by a Gaussian prior of this weight; None fits the geometry only.
        seed: seed of the fold assignment.
        model_correction: ``"kernel"``: after the geometry, correct each section's
            count model by a Gaussian process in its own count space learnt from the
            tips, distilled into the calibration format's families (``cable-cli
            fit-robot --model-correction kernel``); None (or ``"none"``): no correction.

    Returns:
        :class:`RobotFit`.

    Raises:
        ShapeError, NonFiniteError, DomainError: bad arrays; FitError: samples that do
        not match the robot, too few samples, or a fit that fails.
    """
    if not isinstance(robot, Robot):
        raise ArgumentTypeError(f"robot: expected a cable.Robot, got {type(robot).__name__}")
    if isinstance(folds, bool) or not isinstance(folds, (int, np.integer)) or folds < 0 or folds == 1:
        raise ArgumentTypeError(f"folds: expected 0 or an integer >= 2, got {folds!r}")
    c, _ = rows(counts, "counts", robot.count_len)
    t, _ = rows(tips, "tips", 3)
    if t.shape[0] != c.shape[0]:
        raise ShapeError(f"tips: expected {c.shape[0]} rows as counts, got {t.shape[0]}")
    v = None if cov is None else np.ascontiguousarray(as_f64(cov, "cov"))
    prior = None if model_prior is None else float(model_prior)
    if model_correction is None:
        model_correction = "none"
    if not isinstance(model_correction, str):
        raise ArgumentTypeError(
            f"model_correction: expected \"kernel\" or None, got {type(model_correction).__name__}"
        )
    text, report = _cable.fit_robot_json(
        robot.to_json(),
        np.ascontiguousarray(c),
        np.ascontiguousarray(t),
        v,
        int(folds),
        prior,
        int(seed),
        model_correction,
    )
    return RobotFit(Robot.from_json(text, "<fit_robot>"), json.loads(report))
