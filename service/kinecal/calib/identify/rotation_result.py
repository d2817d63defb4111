"""What the measured orientations of a 6-DoF calibration showed: the rotation error statistics
before and after (:class:`RotationStatistics`) and the identified marker frames (rotations in
the tool frame), with their JSON.

SI inside (rad); the JSON is in degrees (``*_deg`` keys). The rotation error of one measured
orientation is the vector ``r`` of the residual rows (rad,
:func:`~kinecal.calib.data.orientation.rotation_error`); its size ``|r| = sin θ`` is the angle
θ between the model's and the measured marker frame to first order. A result of a set without
orientations has none of this (``None`` / empty; its JSON has none of these keys).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .base import FloatArray

#: how the marker rotations of a result document are given
MARKER_ROTATIONS_UNIT = (
    "rotation R_tool_marker of the marker frame in the tool frame: unit quaternion (w, x, y, z)"
    " and URDF roll, pitch, yaw (R = Rz(yaw) Ry(pitch) Rx(roll)) in deg"
)


def _deg(v: float) -> float | None:
    return math.degrees(v) if math.isfinite(v) else None


def _rad(v: Any) -> float:
    return float("nan") if v is None else math.radians(float(v))


@dataclass(frozen=True)
class RotationErrorStatistics:
    """Statistics of the rotation error angles ``|r|`` (rad) of the measured orientations of one
    set: ``n`` orientations, ``mean``, ``std`` (population), ``max``, ``rms``; NaN when
    ``n == 0``."""

    n: int
    mean: float
    std: float
    max: float
    rms: float

    def to_json(self) -> dict[str, Any]:
        """``{"n_orientations", "mean_deg", "std_deg", "max_deg", "rms_deg"}`` (degrees)."""
        return {
            "n_orientations": self.n,
            "mean_deg": _deg(self.mean),
            "std_deg": _deg(self.std),
            "max_deg": _deg(self.max),
            "rms_deg": _deg(self.rms),
        }

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> RotationErrorStatistics:
        """Inverse of :meth:`to_json` (deg back to rad; null as NaN)."""
        return cls(
            n=int(d.get("n_orientations") or 0),
            mean=_rad(d.get("mean_deg")),
            std=_rad(d.get("std_deg")),
            max=_rad(d.get("max_deg")),
            rms=_rad(d.get("rms_deg")),
        )


def rotation_error_statistics(errors: FloatArray) -> RotationErrorStatistics:
    """Statistics of rotation error vectors ``(..., 3)`` rad; vectors with a NaN are skipped."""
    e = np.asarray(errors, dtype=float).reshape(-1, 3)
    e = e[~np.isnan(e).any(axis=1)]
    if e.shape[0] == 0:
        nan = float("nan")
        return RotationErrorStatistics(0, nan, nan, nan, nan)
    a = np.linalg.norm(e, axis=1)
    return RotationErrorStatistics(
        n=int(a.size),
        mean=float(a.mean()),
        std=float(a.std()),
        max=float(a.max()),
        rms=float(math.sqrt(float(np.mean(a * a)))),
    )


@dataclass(frozen=True)
class RotationStatistics:
    """Rotation errors before (``x0``: nominal robot, guessed registration and marker frames)
    and after, on the training set and, when it has orientations, the validation set."""

    train_before: RotationErrorStatistics
    train_after: RotationErrorStatistics
    validation_before: RotationErrorStatistics | None = None
    validation_after: RotationErrorStatistics | None = None

    def to_json(self) -> dict[str, Any]:
        """``{"angle_unit": "deg", "train": {"before", "after"}, "validation": {...} | null}``."""
        val = None
        if self.validation_before is not None and self.validation_after is not None:
            val = {
                "before": self.validation_before.to_json(),
                "after": self.validation_after.to_json(),
            }
        return {
            "angle_unit": "deg",
            "train": {"before": self.train_before.to_json(), "after": self.train_after.to_json()},
            "validation": val,
        }

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> RotationStatistics:
        """Inverse of :meth:`to_json`."""
        f = RotationErrorStatistics.from_json
        val = d.get("validation")
        return cls(
            train_before=f(d["train"]["before"]),
            train_after=f(d["train"]["after"]),
            validation_before=f(val["before"]) if val else None,
            validation_after=f(val["after"]) if val else None,
        )


def _rotation_errors(problem: Any, x: FloatArray, ms: Any) -> FloatArray | None:
    """(m, k, 3) rotation errors (rad) of ``ms`` at ``x``, NaN where no orientation or the point
    beside it is not in the fit (a masked problem's left-out points); None when the problem
    cannot tell."""
    fn = getattr(problem, "rotation_errors", None)
    if fn is None:
        return None
    own = ms is problem.measurements
    err = np.array(fn(x) if own else fn(x, ms), dtype=float)
    seen = ~np.isnan(np.asarray(ms.points, dtype=float)).any(axis=-1)
    err[~seen] = np.nan
    return err


def rotation_statistics(problem: Any, x0: FloatArray, x: FloatArray) -> RotationStatistics | None:
    """The rotation statistics of ``problem`` at ``x0`` (before) and ``x`` (after); None when
    its training set has no orientations."""
    ms = problem.measurements
    if not int(getattr(ms, "n_orientations", 0) or 0):
        return None
    before, after = _rotation_errors(problem, x0, ms), _rotation_errors(problem, x, ms)
    if before is None or after is None:
        return None
    val = problem.validation
    vb = va = None
    if val is not None and int(getattr(val, "n_orientations", 0) or 0):
        eb, ea = _rotation_errors(problem, x0, val), _rotation_errors(problem, x, val)
        if eb is not None and ea is not None:
            vb, va = rotation_error_statistics(eb), rotation_error_statistics(ea)
    return RotationStatistics(
        train_before=rotation_error_statistics(before),
        train_after=rotation_error_statistics(after),
        validation_before=vb,
        validation_after=va,
    )


def identified_marker_rotations(problem: Any, x: FloatArray) -> dict[str, FloatArray]:
    """``{marker: R_tool_marker (3, 3)}`` of the markers whose orientation was measured, at
    ``x`` (the geometric problem under any view: compliance, masking); empty without."""
    xa = np.asarray(x, dtype=float)
    while hasattr(problem, "base") and hasattr(problem, "base_x"):
        xa, problem = np.asarray(problem.base_x(xa), dtype=float), problem.base
    em = getattr(problem, "error_model", None)
    chain = getattr(em, "chain", None)
    oriented = tuple(getattr(chain, "oriented", ()) or ())
    if em is None or not oriented:
        return {}
    markers = tuple(problem.measurements.markers)
    R = np.asarray(em.marker_rotations(xa), dtype=float)
    out = {}
    for jo, jm in enumerate(oriented):
        Rm = np.array(R[jo], dtype=float)
        Rm.flags.writeable = False
        out[markers[jm]] = Rm
    return out


def marker_rotations_json(rotations: Mapping[str, FloatArray]) -> dict[str, Any]:
    """``{marker: {"quaternion_wxyz": [w, x, y, z], "rpy_deg": [roll, pitch, yaw]}}``."""
    from ..data.orientation import matrix_quaternion
    from ..robot.transforms import matrix_rpy

    out = {}
    for name, R in rotations.items():
        Ra = np.asarray(R, dtype=float)
        out[name] = {
            "quaternion_wxyz": [float(v) for v in matrix_quaternion(Ra)],
            "rpy_deg": [math.degrees(v) for v in matrix_rpy(Ra)],
        }
    return out


def marker_rotations_from_json(d: Mapping[str, Any] | None) -> dict[str, FloatArray]:
    """Inverse of :func:`marker_rotations_json` (from the quaternions, renormalised)."""
    from ..data.orientation import quaternion_matrix

    out = {}
    for name, entry in (d or {}).items():
        q = np.asarray(entry["quaternion_wxyz"], dtype=float)
        R = quaternion_matrix(q / np.linalg.norm(q))
        R.flags.writeable = False
        out[str(name)] = R
    return out


def rotation_json(
    statistics: RotationStatistics | None, rotations: Mapping[str, FloatArray]
) -> dict[str, Any]:
    """The result document's keys of the orientations: ``rotation_statistics``,
    ``marker_rotations`` and ``marker_rotations_unit``; none of them without orientations."""
    out: dict[str, Any] = {}
    if statistics is not None:
        out["rotation_statistics"] = statistics.to_json()
    if rotations:
        out["marker_rotations"] = marker_rotations_json(rotations)
        out["marker_rotations_unit"] = MARKER_ROTATIONS_UNIT
    return out


def rotations_from_json(
    doc: Mapping[str, Any],
) -> tuple[RotationStatistics | None, dict[str, FloatArray]]:
    """The rotation statistics and marker rotations of a result document (inverse of
    :func:`rotation_json`)."""
    st = doc.get("rotation_statistics")
    return (
        None if not st else RotationStatistics.from_json(st),
        marker_rotations_from_json(doc.get("marker_rotations")),
    )
