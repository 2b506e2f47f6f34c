"""A user's script, type-checked with mypy --strict against the stubs (test_stubs.py)."""

import numpy as np
from numpy.typing import NDArray

import cable
from cable import datasets, thesis


def tips(counts: NDArray[np.float64]) -> NDArray[np.float64]:
    robot: cable.Robot = thesis.robot()
    return robot.tip(counts, strict=False)


def refit() -> tuple[int | None, list[tuple[int, int, int]] | None]:
    a: datasets.Dataset = datasets.appendix_a()
    model = cable.PolyModel.fit(a["counts"], a.targets())
    pred: NDArray[np.float64] = model.predict(a["counts"])
    assert pred.shape == (a.num_rows, 4)
    return model.rank, model.undetermined


def shapes() -> float:
    s: cable.Shapes = cable.shape_from_lengths(np.zeros((2, 3)), 0.34, 0.00213)
    c, m = cable.split_compression(np.zeros((2, 3)))
    l = cable.lengths_from_shape(s.phi, s.theta, s.arc_length, 0.34, 0.00213)
    m_, n_ = cable.fit_planar([0, 10], [0.0, 0.1], [0.34, 0.33], 0.34, 0.00213)
    return float(l.sum() + c.sum() + m.sum()) + m_ + n_


def errors() -> str:
    try:
        tips(np.zeros((1, 5)))
    except cable.ShapeError as e:
        return f"{e} {e.row}"
    return ""


def build() -> cable.Robot:
    sec = cable.Section(0.34, 0.00213, cable.PlanarModel(-3.6e-5, -4.1e-4), name="distal")
    return cable.Robot.from_sections([sec], section_offset=0.0, name="one")


def calibrate() -> tuple[str, NDArray[np.float64], NDArray[np.float64]]:
    fit: cable.SectionFit = cable.fit_section(datasets.appendix_a(), model="poly1", loo=False, repeats=1)
    robot = fit.robot()
    only: NDArray[np.float64] = robot.tip(np.zeros((2, 3)))
    tips, cov = robot.tip(np.zeros((2, 3)), return_cov=True)
    tips2, cov2 = robot.tip(np.zeros(3), False, True)
    held = fit.held_out("poly1", method="kfold", seed=2)
    rms: float = fit.report["tip_rms"]
    model = fit.section().model
    assert isinstance(model, cable.BasisModel)
    return model.name + str(rms) + str(only.shape) + str(held.rows.shape) + str(tips2.shape), tips, cov + cov2
