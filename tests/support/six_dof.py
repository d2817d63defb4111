"""A small 6-DoF calibration (points and marker frame orientations) and a position-only one
on the same arm, computed once per test session, for the tests of what a result reports."""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

import numpy as np

#: the marker offset (m) and frame rotation vector (rad) in the tool frame of the simulation
MARKER = np.array([[0.02, 0.01, 0.06]])
MARKER_ROTATION = np.array([[0.2, -0.4, 1.3]])


@lru_cache(maxsize=2)
def calibration(oriented: bool = True) -> tuple[Any, Any, Any]:
    """``(nominal robot, problem, result)`` of a space-manipulator calibration on 20 training
    and 10 validation poses, σ 10 µm per axis and, with ``oriented``, 0.01° per orientation."""
    from kinecal.calib.identify import solve
    from kinecal.calib.problem.build import build_problem
    from kinecal.calib.robot.registry import load
    from kinecal.evaluation.simulate import perturb_model, simulate

    rng = np.random.default_rng(5)
    nominal = load("space-manipulator")
    truth = perturb_model(nominal, rng)
    q, qv = nominal.random_configurations(20, rng), nominal.random_configurations(10, rng)
    kw: dict[str, Any] = {"sigma": 1e-5, "markers": MARKER, "attach_sigma": True}
    if oriented:
        kw |= {"orientation_sigma": math.radians(0.01), "marker_rotations": MARKER_ROTATION}
    train = simulate(truth, q, rng=np.random.default_rng(1), **kw)
    val = simulate(truth, qv, rng=np.random.default_rng(2), **kw)
    problem = build_problem(nominal, train.measurements, validation=val.measurements)
    return nominal, problem, solve(problem, "lm")
