"""The verdict of a calibration: can the corrected model go to a controller unchecked?

Every result gets a :class:`Verdict`: ``accepted``, ``suspect`` or ``rejected``, with
machine-readable :class:`Reason` s (a ``code``, its ``severity``, a message naming the likely
mistake, and JSON-safe ``details`` whose keys name their units). The gates, all on by default,
their bounds in :class:`VerdictOptions`:

=============================  ==========  =================================================
code                           severity    when
=============================  ==========  =================================================
``angles-look-like-degrees``   rejected    revolute values beyond 3π, outside the joint limits,
                                           that all fit them read as degrees (degrees
                                           declared as rad)
``angles-look-like-radians``   rejected    every revolute value within ±2π read as degrees
                                           (radians declared as deg)
``joint-values-impossible``    rejected    values outside the limits in either reading
``joints-outside-limits``      suspect     values outside the limits (by > ``limit_tolerance``)
``lengths-look-like-millimetres``  rejected  the points spread ~1000× wider than the nominal
                                           robot moves (mm declared as m)
``lengths-look-like-metres``   rejected    ~1000× narrower (m declared as mm)
``length-scale-mismatch``      suspect     3-30× off either way
``frame-looks-like-tracker``   rejected    base-frame points without a registration sit far
                                           (a rigid motion) from where the nominal robot puts
                                           them: tracker data declared ``frame=base``
``correction-too-large``       rejected    a geometric correction above the bound (length:
                                           ``max_length_correction``, default max(5 mm, 2 % of
                                           the robot's reach); angle: 2°)
``residual-above-noise``       suspect /   training residual after the fit, RMS per axis,
                               rejected    above ``residual_suspect`` / ``residual_reject`` ×
                                           the noise σ (given, else ``assumed_sigma``)
``rotation-residual-above-noise``  suspect /  6-DoF sets: the rotation residual after the fit,
                               rejected    RMS per axis, above the same multiples of the
                                           rotation σ (quaternions written (x, y, z, w),
                                           another angle convention, another frame)
``validation-above-training``  suspect /   validation mean error above ``validation_suspect`` /
                               rejected    ``validation_reject`` × the training one (and above
                                           the noise floor)
``not-converged``              suspect /   the solver stopped on an iteration cap or stalled /
                               rejected    diverged
=============================  ==========  =================================================

:func:`check_measurements` runs the data gates alone (no fit: the upload warnings);
:func:`assess` runs all of them on a result. Everything inside is SI; messages and ``details``
are in mm and deg.

The vocabulary (:class:`Reason`, :class:`Verdict`, :class:`VerdictOptions`) lives in
:mod:`.reasons`, the gates in :mod:`.data_gates` and :mod:`.fit_gates`; all are importable
from here.
"""

from __future__ import annotations

from typing import Any

from .data_gates import check_measurements
from .fit_gates import (
    convergence_reasons,
    correction_reasons,
    frame_reasons,
    residual_reasons,
    rotation_reasons,
)
from .reasons import CODES, STATUSES, Reason, Verdict, VerdictOptions, reach

__all__ = [
    "CODES",
    "STATUSES",
    "Reason",
    "Verdict",
    "VerdictOptions",
    "assess",
    "check_measurements",
    "reach",
]


def assess(result: Any, options: VerdictOptions | None = None) -> Verdict:
    """The verdict of ``result`` (a :class:`~kinecal.calib.identify.result.CalibrationResult`
    with its problem): the data gates on the training and validation sets, the frame gate,
    then the fit gates."""
    o = options or VerdictOptions()
    problem = result.problem
    model = getattr(problem, "model", None)  # a problem of the protocol alone has no robot
    reasons: list[Reason] = []
    if model is None:
        mlc = o.max_length_correction
        bound_m = 5e-3 if mlc is None else float(mlc)
    else:
        bound_m = o.length_bound(model)
        reasons += check_measurements(model, problem.measurements, options=o, role="measurements")
        if problem.validation is not None:
            reasons += check_measurements(
                model, problem.validation, options=o, role="validation set"
            )
        if not any(r.severity == "rejected" for r in reasons):  # a unit mistake explains it
            reasons += frame_reasons(problem, bound_m, o.max_angle_correction)
    reasons += correction_reasons(result, bound_m, o.max_angle_correction)
    reasons += residual_reasons(result, o)
    reasons += rotation_reasons(result, o)
    reasons += convergence_reasons(result)
    return Verdict.of(reasons)
