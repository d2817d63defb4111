"""The data gates of a verdict, checked before any fit: joint values against the limits and the
declared angle unit, point spreads against the declared length unit
(:func:`check_measurements`). Values arrive SI (rad / m).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .reasons import DEG_AS_RAD_MIN, DEG_PER_RAD, RAD_AS_DEG_MAX, Reason, VerdictOptions

BoolArray = NDArray[np.bool_]

FloatArray = NDArray[np.float64]


def _fmt_q(v: float, kind: str) -> str:
    return f"{v * 1e3:.1f} mm" if kind == "prismatic" else f"{v:.3g} rad ({v * DEG_PER_RAD:.1f}°)"


def joint_reasons(
    model: Any, q: FloatArray, *, options: VerdictOptions, role: str, angle_unit: str | None = None
) -> list[Reason]:
    """Joint values ``q`` (m, n; rad / m, the robot's order) against the robot's limits and
    the angle unit they were declared in (``angle_unit``; None: not known, read as rad)."""
    if angle_unit == "deg":
        return _declared_degrees_reasons(model, q, options=options, role=role)
    Q = np.atleast_2d(np.asarray(q, dtype=float))
    out: list[Reason] = []
    if Q.size == 0:
        return out
    joints = list(model.joints)
    rev = [
        i
        for i, j in enumerate(joints)
        if j.kind == "revolute" and math.isfinite(j.lower) and math.isfinite(j.upper)
    ]
    outside = _limit_test(joints, options.limit_tolerance)
    limited = [i for i, j in enumerate(joints) if math.isfinite(j.lower) and math.isfinite(j.upper)]
    out_mask = {i: outside(Q[:, i], i) for i in limited}
    rev_out = [i for i in rev if out_mask[i].any()]
    if rev_out:
        as_deg = {i: outside(Q[:, i] / DEG_PER_RAD, i) for i in rev}
        largest = float(np.max(np.abs(Q[:, rev])))
        if all(not as_deg[i].any() for i in rev) and largest > DEG_AS_RAD_MIN:
            out.append(_degrees_reason(Q, joints, rev_out, out_mask, role))
            rev_out = []  # explained
        else:
            impossible = [i for i in rev_out if (out_mask[i] & as_deg[i]).any()]
            if impossible:
                out.append(_impossible_reason(Q, joints, impossible, out_mask, as_deg, role))
    elif rev and Q.shape[0] >= 3:
        out += _radians_reason(Q, joints, rev, outside, role)
    others = rev_out + [i for i in limited if i not in rev and out_mask[i].any()]
    if others:
        out.append(_limits_reason(Q, joints, others, out_mask, role))
    return out


def _declared_degrees_reasons(
    model: Any, q: FloatArray, *, options: VerdictOptions, role: str
) -> list[Reason]:
    """Joint values declared in degrees: they cannot be degrees declared as rad. A revolute value
    outside its limits and beyond ±540° is impossible (read as radians it is further out still);
    radian numbers declared as degrees and other values outside the limits as for rad."""
    Q = np.atleast_2d(np.asarray(q, dtype=float))
    if Q.size == 0:
        return []
    joints = list(model.joints)
    outside = _limit_test(joints, options.limit_tolerance)
    limited = [i for i, j in enumerate(joints) if math.isfinite(j.lower) and math.isfinite(j.upper)]
    rev = [i for i in limited if joints[i].kind == "revolute"]
    out_mask = {i: outside(Q[:, i], i) for i in limited}
    far = {i: out_mask[i] & (np.abs(Q[:, i]) > DEG_AS_RAD_MIN) for i in rev}
    impossible = [i for i in rev if far[i].any()]
    out: list[Reason] = []
    if impossible:
        out.append(_impossible_reason(Q, joints, impossible, out_mask, far, role, unit="deg"))
    others = [i for i in limited if out_mask[i].any()]
    if others:
        out.append(_limits_reason(Q, joints, others, out_mask, role))
    if not out and rev and Q.shape[0] >= 3:
        out += _radians_reason(Q, joints, rev, outside, role)
    return out


def _limit_test(joints: list[Any], tolerance: float) -> Callable[[FloatArray, int], BoolArray]:
    """``outside(values, i)``: which values of joint i are beyond its limits by more than the
    tolerance (``tolerance`` rad; the same number in mm for a prismatic joint)."""
    tol_rev = tolerance
    tol_pri = tolerance * DEG_PER_RAD * 1e-3  # the same number, mm

    def outside(values: FloatArray, i: int) -> BoolArray:
        j = joints[i]
        tol = tol_pri if j.kind == "prismatic" else tol_rev
        return np.asarray((values < j.lower - tol) | (values > j.upper + tol))

    return outside


def _degrees_reason(
    Q: FloatArray, joints: list[Any], rev_out: list[int], out_mask: dict[int, BoolArray], role: str
) -> Reason:
    """``angles-look-like-degrees``: revolute values outside the limits that fit as degrees."""
    worst = max(rev_out, key=lambda i: float(np.max(np.abs(Q[:, i]))))
    v = float(Q[np.argmax(np.abs(Q[:, worst])), worst])
    return Reason(
        "angles-look-like-degrees",
        "rejected",
        f"the joint values of the {role} look like degrees declared as rad: "
        f"{sum(int(out_mask[i].sum()) for i in rev_out)} values outside the joint "
        f"limits (e.g. {joints[worst].name} = {v:.4g} rad), all inside them read as "
        "degrees; declare angle_unit=deg",
        {
            "set": role,
            "joints": [joints[i].name for i in rev_out],
            "example_joint": joints[worst].name,
            "example_value": v,
        },
    )


def _impossible_reason(
    Q: FloatArray,
    joints: list[Any],
    impossible: list[int],
    out_mask: dict[int, BoolArray],
    as_deg: dict[int, BoolArray],
    role: str,
    unit: str = "rad",
) -> Reason:
    """``joint-values-impossible``: outside the limits read as radians and as degrees (the
    value shown in the declared ``unit``)."""
    i = impossible[0]
    row = int(np.flatnonzero(out_mask[i] & as_deg[i])[0])
    v = float(Q[row, i])
    shown, readings = (
        (f"{v * DEG_PER_RAD:.4g}°", "degrees and as radians")
        if unit == "deg"
        else (f"{v:.4g} rad", "radians and as degrees")
    )
    return Reason(
        "joint-values-impossible",
        "rejected",
        f"joint {joints[i].name} of the {role} is {shown} in pose "
        f"{row + 1}: outside its limits [{joints[i].lower * DEG_PER_RAD:.1f}°, "
        f"{joints[i].upper * DEG_PER_RAD:.1f}°] read as {readings}",
        {
            "set": role,
            "joints": [joints[k].name for k in impossible],
            "pose_index": row,
            "value": v,
        },
    )


def _radians_reason(
    Q: FloatArray,
    joints: list[Any],
    rev: list[int],
    outside: Callable[[FloatArray, int], BoolArray],
    role: str,
) -> list[Reason]:
    """``angles-look-like-radians`` (at most one): every revolute value within ±2π read as
    degrees although the joints range over tens of degrees."""
    span = float(np.max(np.abs(Q[:, rev])))
    ranges = [joints[i].upper - joints[i].lower for i in rev]
    fits = all(not outside(Q[:, i] * DEG_PER_RAD, i).any() for i in rev)
    if not (1e-3 < span <= RAD_AS_DEG_MAX * 1.0001 and min(ranges) > math.radians(30) and fits):
        return []
    return [
        Reason(
            "angles-look-like-radians",
            "rejected",
            f"the joint values of the {role} look like radians declared as degrees: every "
            f"revolute joint stays within ±{span * DEG_PER_RAD:.2f}° although the joints "
            "range over tens of degrees; declare angle_unit=rad",
            {"set": role, "largest_abs_deg": span * DEG_PER_RAD},
        )
    ]


def _limits_reason(
    Q: FloatArray, joints: list[Any], others: list[int], out_mask: dict[int, BoolArray], role: str
) -> Reason:
    """``joints-outside-limits``: the joints with values outside the limits, worst value each."""
    items = []
    for i in others:
        j = joints[i]
        v = Q[out_mask[i], i]
        excess = np.maximum(j.lower - v, v - j.upper)
        k = int(np.argmax(excess))
        items.append(
            {
                "joint": j.name,
                "count": int(out_mask[i].sum()),
                "worst_value": float(v[k]),
                "unit": "m" if j.kind == "prismatic" else "rad",
            }
        )
    text = ", ".join(
        f"{it['joint']} ({it['count']}×, worst {_fmt_q(it['worst_value'], joints[i].kind)})"
        for it, i in zip(items, others, strict=True)
    )
    return Reason(
        "joints-outside-limits",
        "suspect",
        f"joint values of the {role} lie outside the robot's limits: {text}; check the "
        "robot model, the joint order and the angle unit",
        {"set": role, "joints": items},
    )


def _spread(points: FloatArray) -> float:
    """RMS distance of the points (N, 3) from their centroid (m)."""
    if points.shape[0] < 2:
        return float("nan")
    c = points - points.mean(axis=0)
    return float(np.sqrt(np.mean(np.sum(c * c, axis=1))))


def length_reasons(model: Any, ms: Any, *, role: str) -> list[Reason]:
    """The spread of the measured points against the spread of the nominal tool origin at the
    same joint values (independent of frame and registration)."""
    points = np.asarray(ms.points, dtype=float)
    seen = np.asarray(ms.seen, dtype=bool)
    q = np.asarray(ms.q, dtype=float)
    if q.shape[0] < 3:
        return []
    predicted = np.asarray(model.positions(q), dtype=float)
    s_pred = _spread(predicted)
    spreads = [_spread(points[seen[:, k], k]) for k in range(points.shape[1])]
    spreads = [s for s in spreads if math.isfinite(s)]
    if not spreads or not (s_pred > 1e-4):
        return []
    ratio = float(np.median(spreads)) / s_pred
    details = {"set": role, "ratio": ratio, "points_spread_mm": float(np.median(spreads)) * 1e3}
    details["robot_spread_mm"] = s_pred * 1e3
    if ratio >= 30:
        return [
            Reason(
                "lengths-look-like-millimetres",
                "rejected",
                f"the points of the {role} spread {ratio:.0f}× wider than the robot moves: lengths "
                "look like millimetres declared as metres; declare length_unit=mm",
                details,
            )
        ]
    if ratio <= 1 / 30:
        return [
            Reason(
                "lengths-look-like-metres",
                "rejected",
                f"the points of the {role} spread {1 / ratio:.0f}× narrower than the robot moves: "
                "lengths look like metres declared as millimetres; declare length_unit=m",
                details,
            )
        ]
    if ratio > 3 or ratio < 1 / 3:
        return [
            Reason(
                "length-scale-mismatch",
                "suspect",
                f"the points of the {role} spread {ratio:.2g}× as wide as the robot's tool moves: "
                "check the length unit, the robot model and the marker offsets",
                details,
            )
        ]
    return []


def check_measurements(
    model: Any,
    ms: Any,
    *,
    options: VerdictOptions | None = None,
    role: str = "measurements",
    angle_unit: str | None = None,
) -> tuple[Reason, ...]:
    """The data gates (joint limits and angle unit, length scale) of one measurement set for
    ``model``, without a fit: the warnings of an upload and the first gates of :func:`assess`.
    ``ms`` has the robot's joints in order (``MeasurementSet.reorder_joints``); ``angle_unit``
    is the unit its joint values were declared in, when known."""
    o = options or VerdictOptions()
    joints = joint_reasons(model, ms.q, options=o, role=role, angle_unit=angle_unit)
    if any(r.code.startswith("angles-look-like") for r in joints):
        return tuple(joints)  # the nominal tool positions at wrong angles say nothing
    return tuple(joints + length_reasons(model, ms, role=role))
