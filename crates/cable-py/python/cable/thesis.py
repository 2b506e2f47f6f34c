"""The thesis prototype: its constants and the calibrations fitted to its data.

All calibrations are computed from the shipped data (:mod:`cable.datasets`) when
called: the 27-term models are least-squares fits of Appendix B (middle section, the
124 rows the thesis used) and Appendix A (distal section, all 196 rows).
"""

from __future__ import annotations

import json

from cable import _cable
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

#: Relaxed length L0 of the base section (m), Table 4.4.
BASE_LENGTH = _cable.THESIS_BASE_LENGTH_M
#: Relaxed length L0 of the middle section (m), listing D.3.
MIDDLE_LENGTH = _cable.THESIS_MIDDLE_LENGTH_M
#: Relaxed length L0 of the distal section (m), listing D.1.
DISTAL_LENGTH = _cable.THESIS_DISTAL_LENGTH_M
#: Tendon radius r (m), listings D.1-D.6.
TENDON_RADIUS = _cable.THESIS_TENDON_RADIUS_M
#: Rotation about z between sections (rad): R_z^T(2 pi / 9) of eq. 5.46, i.e. -2 pi / 9.
SECTION_OFFSET = _cable.THESIS_SECTION_OFFSET_RAD


def robot():
    """The two-section cable the thesis measured: middle (base side) then distal.

    The 27-term models are our least-squares fits of Appendix B (124 rows) and
    Appendix A (196 rows). The thesis has no calibration data for its base section, so
    it is absent. Counts are (N, 6): sigma1..3 of the middle section, then of the
    distal section.
    """
    return Robot(_cable.thesis_robot("two_section"))


def three_section_robot():
    """A three-section cable: a SYNTHETIC base section (L0 = 0.60 m, no springs,
    l_i = -1e-5 m/count * (sigma_i - mean sigma), c = 0; no thesis data exists for it),
    then the thesis' middle and distal fits. For examples and benchmarks only. Counts
    are (N, 9)."""
    return Robot(_cable.thesis_robot("three_section"))


def planar_robot():
    """The planar two-section model with the constants printed in the thesis (Section
    5.1.1): middle m2 = -1.329e-5 m, n2 = -2.36e-4 m; distal m3 = -3.648e-5 m,
    n3 = -4.12e-4 m (per count). No inter-section rotation (eq. 5.19)."""
    return Robot(_cable.thesis_robot("planar"))


def reproduction():
    """The thesis' results recomputed from the shipped data, as ``cable-cli reproduce``
    prints them: a dict with ``planar`` (printed vs refitted slopes per set),
    ``distal_mean``, ``appendix_c`` (printed vs refitted coefficients, rank,
    conditioning), ``tip_errors`` (training and leave-one-out tip errors, m) and
    ``two_section`` (the paired-rows comparison of listing D.8, marked synthetic), and
    ``data`` (where the data came from)."""
    return json.loads(_cable.reproduction_json())
