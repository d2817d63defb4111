"""The fit gates of a verdict, checked on a result: a base frame that looks like a tracker frame,
corrections beyond their bounds, residuals above the noise, no convergence. SI inside.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .reasons import DEG_PER_RAD, Reason, Severity, VerdictOptions

FloatArray = NDArray[np.float64]


def _rotation_angle(R: FloatArray) -> float:
    c = (float(np.trace(R[:3, :3])) - 1.0) / 2.0
    return math.acos(max(-1.0, min(1.0, c)))


def frame_reasons(problem: Any, bound_m: float, bound_rad: float) -> list[Reason]:
    """Base-frame points without an identified registration: the rigid motion that best maps
    the nominal predictions (x0: nominal robot, marker guesses) onto them."""
    from ..problem.guess import fit_rigid

    ms = problem.measurements
    if ms.frame != "base" or any(p.group == "registration" for p in problem.parameters):
        return []
    x0 = np.asarray(problem.x0, dtype=float)
    pred = np.asarray(problem.predict(x0, np.asarray(ms.q)), dtype=float)
    meas = np.asarray(ms.points, dtype=float)
    seen = np.asarray(ms.seen, dtype=bool)
    a, b = pred[seen], meas[seen]
    if a.shape[0] < 3:
        return []
    T = fit_rigid(a, b)
    moved = a @ T[:3, :3].T + T[:3, 3] - a
    shift = float(np.sqrt(np.mean(np.sum(moved * moved, axis=1))))
    angle = _rotation_angle(T)
    if shift <= bound_m and angle <= bound_rad:
        return []
    return [
        Reason(
            "frame-looks-like-tracker",
            "rejected",
            f"the points declared in the base frame sit {shift * 1e3:.1f} mm and "
            f"{angle * DEG_PER_RAD:.1f}° (a rigid motion) from where the nominal robot puts them: "
            "they look like tracker-frame data; declare frame=tracker (the registration "
            "T_tracker_base is then identified) or identify the registration",
            {
                "rigid_shift_mm": shift * 1e3,
                "rigid_rotation_deg": angle * DEG_PER_RAD,
                "T_points_nominal_mm": [[*row[:3], row[3] * 1e3] for row in T.tolist()],
            },
        )
    ]


def correction_reasons(result: Any, bound_m: float, bound_rad: float) -> list[Reason]:
    """Geometric corrections (groups ``dh`` and ``joint``) above the bounds."""
    big = []
    for p in result.parameters:
        if p.group not in ("dh", "joint") or not p.estimated:
            continue
        bound = bound_m if p.unit == "m" else bound_rad
        if abs(p.delta) > bound:
            big.append((abs(p.delta) / bound, p))
    if not big:
        return []
    big.sort(key=lambda t: -t[0])

    def text(p: Any) -> str:
        return (
            f"{p.name} by {p.delta * 1e3:.1f} mm"
            if p.unit == "m"
            else (f"{p.name} by {p.delta * DEG_PER_RAD:.2f}°")
        )

    shown = ", ".join(text(p) for _, p in big[:4]) + (" …" if len(big) > 4 else "")
    return [
        Reason(
            "correction-too-large",
            "rejected",
            f"implausibly large corrections: {shown}; bounds {bound_m * 1e3:.1f} mm and "
            f"{bound_rad * DEG_PER_RAD:.2f}° per parameter (check the units, the frame, the robot "
            "model and the data)",
            {
                "bound_mm": bound_m * 1e3,
                "bound_deg": bound_rad * DEG_PER_RAD,
                "parameters": [
                    {
                        "name": p.name,
                        "delta": p.delta * (1e3 if p.unit == "m" else DEG_PER_RAD),
                        "unit": "mm" if p.unit == "m" else "deg",
                    }
                    for _, p in big
                ],
            },
        )
    ]


def residual_reasons(result: Any, o: VerdictOptions) -> list[Reason]:
    """The training residual after the fit against the noise, and the validation error
    against the training error."""
    out: list[Reason] = []
    st = result.statistics
    given = result.sigma_source == "given" and result.sigma is not None
    sigma = float(result.sigma) if given else o.assumed_sigma
    rms_axis = float(st.train_after.rms) / math.sqrt(3.0)
    source = "given" if given else "assumed: the measurements give none"
    if math.isfinite(rms_axis):
        ratio = rms_axis / sigma
        if ratio > o.residual_suspect:
            sev: Severity = "rejected" if ratio > o.residual_reject else "suspect"
            out.append(
                Reason(
                    "residual-above-noise",
                    sev,
                    f"after the fit the training residual is {rms_axis * 1e3:.4g} mm RMS per "
                    f"axis, {ratio:.3g}× the noise σ {sigma * 1e3:.3g} mm ({source}): the model "
                    "does not explain the data (a unit or frame mistake, the wrong robot, "
                    "outliers, or errors the geometric model cannot take up)",
                    {"rms_axis_mm": rms_axis * 1e3, "sigma_mm": sigma * 1e3, "ratio": ratio},
                )
            )
    va, ta = st.validation_after, st.train_after
    if va is not None and math.isfinite(va.mean) and math.isfinite(ta.mean) and ta.mean > 0:
        ratio = float(va.mean) / float(ta.mean)
        # above the noise floor (the mean norm of 3-D noise is ~1.6 σ; σ given, else estimated
        # from the training residual)
        floor = 2.0 * (sigma if given else rms_axis)
        if ratio > o.validation_suspect and va.mean > floor:
            sev = "rejected" if ratio > o.validation_reject else "suspect"
            out.append(
                Reason(
                    "validation-above-training",
                    sev,
                    f"the validation error after the fit ({va.mean * 1e3:.4g} mm mean) is "
                    f"{ratio:.3g}× the training error ({ta.mean * 1e3:.4g} mm): the fit does "
                    "not carry over to new poses (too few or badly spread poses, over-fitting, "
                    "or a validation set from another setup)",
                    {
                        "validation_mean_mm": va.mean * 1e3,
                        "train_mean_mm": ta.mean * 1e3,
                        "ratio": ratio,
                    },
                )
            )
    return out


def rotation_reasons(result: Any, o: VerdictOptions) -> list[Reason]:
    """6-DoF sets: the rotation residual after the fit (RMS per axis over the orientations in
    the fit) against the median rotation σ of the set, with the position gate's multiples."""
    problem = result.problem
    ms = problem.measurements
    errors = getattr(problem, "rotation_errors", None)
    if errors is None or getattr(ms, "sigma_rotation", None) is None or not ms.n_orientations:
        return []
    e = np.array(errors(result.x), dtype=float)  # (m, k, 3) rad
    keep = getattr(problem, "keep", None)  # the robust fit's inliers
    if keep is not None:
        e[~np.asarray(keep, dtype=bool)] = np.nan
    e = e[np.isfinite(e).all(axis=2)]
    if not e.size:
        return []
    rms_axis = math.sqrt(float(np.mean(e * e)))
    sigma = float(np.median(ms.sigma_rotation[ms.oriented]))
    ratio = rms_axis / sigma
    if ratio <= o.residual_suspect:
        return []
    sev: Severity = "rejected" if ratio > o.residual_reject else "suspect"
    return [
        Reason(
            "rotation-residual-above-noise",
            sev,
            f"after the fit the rotation residual is {rms_axis * DEG_PER_RAD:.4g}° RMS per "
            f"axis, {ratio:.3g}× the rotation σ {sigma * DEG_PER_RAD:.3g}°: the orientations "
            "do not fit the model (quaternions written (x, y, z, w) instead of (w, x, y, z), "
            "another angle convention, the orientation of another frame, or a rotation σ "
            "far too small)",
            {
                "rms_axis_deg": rms_axis * DEG_PER_RAD,
                "sigma_deg": sigma * DEG_PER_RAD,
                "ratio": ratio,
            },
        )
    ]


def convergence_reasons(result: Any) -> list[Reason]:
    status = str(result.status)
    if status == "converged":
        return []
    sev: Severity = "rejected" if status == "diverged" else "suspect"
    return [
        Reason(
            "not-converged",
            sev,
            f"the solver did not converge ({status}: {result.message})",
            {"status": status},
        )
    ]
