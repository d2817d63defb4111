"""Joint zero offsets alone: the part of a calibration most controllers accept, and its accuracy.

Most industrial controllers take a per-joint angle offset (mastering / calibration offsets) and
nothing else of the geometry. The *offsets model* is the nominal robot driven at ``q + δ``::

    p = T_corr · T_base_tool_nominal(q + δ) · p_tool_marker

with ``δ`` (n,) the offsets (rad; m for prismatic joints), ``T_corr`` the frame of the points
and ``p_tool_marker`` the tool points (TCP), both of which a controller holds apart from its
kinematics. The offsets are fitted by Levenberg–Marquardt (analytic Jacobian; a left-multiplied
twist on ``T_corr``) to the full calibrated model's marker positions in the base frame on the fit
configurations (the training configurations when given, else configurations spread within the
joint limits, seeded), with ``T_corr`` the identity and the calibrated TCP: only the offsets
change, which is what entering them into a controller does. (Letting the base frame and the TCP
move too would make the first and last offsets ambiguous: a joint 1 offset is a base rotation
about its axis, a last-joint offset a TCP rotation.)

Its accuracy is stated next to the full model's:

- against the full model (base frame, the fit and validation configurations);
- against the measurements when they are at hand (training and held-out): the offsets model with
  its registration and TCP fitted again on the training points (the setup is never part of the
  robot); the full model's corrected geometry (what the URDF, DH table and UR YAML carry: joint
  compliances, when identified, are left out, no controller format takes them) with its
  identified registration and TCP; the nominal robot with registration and TCP fitted on the
  training points; and, when given, the statistics the calibration itself reported
  (``calibration_reported``).

Sign convention: the real arm at joint reading ``q`` behaves like the nominal model at
``q + offset``; a controller that adds ``offset`` to its encoder reading before its nominal
kinematics reproduces the offsets model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..errors import InvalidInput
from ..identify.metrics import ErrorStatistics, error_statistics
from ..robot.model import RobotModel

Array = NDArray[np.float64]

#: Configurations of the fit when no training configurations are given.
DEFAULT_FIT_POSES = 256
#: A joint offset that moves the tool points by less than this (m per rad, RMS over the fit
#: points: 0.1 mm per rad, under 2 µm per degree, below a tracker's noise) is not determined by
#: them (e.g. the last joint's with every point on or within a few µm of its axis, where a fit
#: would turn it by any amount to absorb the other links' errors).
UNDETERMINED_M_PER_RAD = 1e-4


@dataclass(frozen=True)
class OffsetsModel:
    """Nominal robot + joint offsets, in a base frame, with tool points.

    Attributes:
        nominal: the nominal robot.
        offsets: (n,) rad / m, added to the joint readings.
        T_corr: (4, 4) pose of the nominal base in the frame of the points (m).
        marker_offsets: (k, 3) tool points, tool frame, m.
    """

    nominal: RobotModel
    offsets: Array
    T_corr: Array
    marker_offsets: Array

    def points(self, q: Array) -> Array:
        """Marker positions (m, k, 3) at configurations q (m, n)."""
        T = self.nominal.fk(np.atleast_2d(q) + self.offsets)
        T = self.T_corr @ T
        return np.einsum("mij,kj->mki", T[:, :3, :3], self.marker_offsets) + T[:, None, :3, 3]


def _residuals_and_jacobian(model: OffsetsModel, q: Array, target: Array) -> tuple[Array, Array]:
    """Residuals (predicted − target) of the seen points, flattened (3·s,), and their Jacobian
    (3·s, n + 6 + 3k) w.r.t. (δ, left twist (v, ω) on ``T_corr``, marker offsets)."""
    nominal = model.nominal
    n, k = nominal.n_dof, model.marker_offsets.shape[0]
    Q = np.atleast_2d(q) + model.offsets
    T = model.T_corr @ nominal.fk(Q)
    Rc = model.T_corr[:3, :3]
    rows_r, rows_J = [], []
    for j in range(k):
        m = model.marker_offsets[j]
        p = np.einsum("mij,j->mi", T[:, :3, :3], m) + T[:, :3, 3]
        seen = np.all(np.isfinite(target[:, j]), axis=1)
        if not np.any(seen):
            continue
        J = np.zeros((int(seen.sum()), 3, n + 6 + 3 * k))
        J[:, :, :n] = Rc @ nominal.position_jacobian(Q[seen], m)
        ps = p[seen]
        J[:, :, n : n + 3] = np.eye(3)
        # d(exp(ω)x p)/dω = -[p]x
        J[:, 0, n + 4], J[:, 0, n + 5] = ps[:, 2], -ps[:, 1]
        J[:, 1, n + 3], J[:, 1, n + 5] = -ps[:, 2], ps[:, 0]
        J[:, 2, n + 3], J[:, 2, n + 4] = ps[:, 1], -ps[:, 0]
        J[:, :, n + 6 + 3 * j : n + 9 + 3 * j] = T[seen, :3, :3]
        rows_r.append((ps - target[seen, j]).reshape(-1))
        rows_J.append(J.reshape(-1, n + 6 + 3 * k))
    if not rows_r:
        raise InvalidInput("no seen point to fit the joint offsets on", loc=["measurements"])
    return np.concatenate(rows_r), np.vstack(rows_J)


def _step(model: OffsetsModel, dx: Array) -> OffsetsModel:
    n = model.nominal.n_dof
    T = pin.exp6(dx[n : n + 6]).homogeneous @ model.T_corr
    return OffsetsModel(
        model.nominal,
        model.offsets + dx[:n],
        T,
        model.marker_offsets + dx[n + 6 :].reshape(-1, 3),
    )


def fit_offsets(
    start: OffsetsModel,
    q: Array,
    target: Array,
    *,
    max_iterations: int = 100,
    offsets: bool | NDArray[np.bool_] = True,
    setup: bool = True,
) -> OffsetsModel:
    """Levenberg–Marquardt fit of ``start`` to ``target`` (m, k, 3) points (NaN unseen) at
    q (m, n): the joint offsets (``offsets``: all, none, or a mask (n,)), ``T_corr`` and the
    tool points (``setup``)."""
    model = start
    lam = 1e-3
    r, J = _residuals_and_jacobian(model, q, target)
    cost = float(r @ r)
    n = model.nominal.n_dof
    free = np.ones(J.shape[1], dtype=bool)
    free[:n] = offsets
    free[n:] = setup
    done = False
    for _ in range(max_iterations):
        Jf = J[:, free]
        A = Jf.T @ Jf
        g = Jf.T @ r
        scale = np.sqrt(np.maximum(np.diag(A), 1e-30))
        As = A / np.outer(scale, scale)
        gs = g / scale
        improved = False
        for _ in range(20):
            try:
                h = -np.linalg.solve(As + lam * np.eye(len(gs)), gs) / scale
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            dx = np.zeros(J.shape[1])
            dx[free] = h
            trial = _step(model, dx)
            r2, J2 = _residuals_and_jacobian(trial, q, target)
            c2 = float(r2 @ r2)
            if c2 < cost:
                model, r, J = trial, r2, J2
                done = cost - c2 < 1e-14 * max(cost, 1e-30) or float(np.abs(h).max()) < 1e-13
                cost = c2
                lam = max(lam / 10, 1e-12)
                improved = True
                break
            lam *= 10
        if not improved or done:
            break
    return model


def _summary(errors: Array) -> dict[str, Any]:
    return error_statistics(errors).to_json()


@dataclass(frozen=True)
class JointOffsets:
    """The joint offsets of a calibration and the accuracy they give.

    Attributes:
        joint_names, kinds: the joints (n).
        offsets: (n,) rad (revolute) / m (prismatic): nominal model at ``q + offsets``.
        model: the fitted offsets model (base frame of the robot).
        fit_on: which configurations the fit used.
        vs_model: deviation offsets model − full model on the fit configurations (m).
        vs_model_validation: the same on the held-out configurations, or None.
        undetermined: joints whose offset the tool points do not see (held at 0).
        vs_measurements: per set (``train``, ``validation``): error statistics of the offsets
            model (its registration and TCP fitted again on the training points), of the full
            model as identified and of the nominal robot (registration and TCP fitted on the
            training points, no offsets); None without measurements.
    """

    joint_names: tuple[str, ...]
    kinds: tuple[str, ...]
    offsets: Array
    model: OffsetsModel
    fit_on: str
    vs_model: ErrorStatistics
    vs_model_validation: ErrorStatistics | None
    vs_measurements: dict[str, dict[str, ErrorStatistics]] | None
    undetermined: tuple[str, ...] = ()

    def to_json(self) -> dict[str, Any]:
        """Lengths mm, angles deg (units named in the document)."""
        joints = []
        for name, kind, v in zip(self.joint_names, self.kinds, self.offsets, strict=True):
            if kind == "prismatic":
                joints.append({"name": name, "type": kind, "offset": v * 1e3, "unit": "mm"})
            else:
                joints.append(
                    {"name": name, "type": kind, "offset": math.degrees(v), "unit": "deg"}
                )
        accuracy: dict[str, Any] = {
            "vs_full_model": {
                "configurations": self.fit_on,
                "fit": self.vs_model.to_json(),
                "validation": None
                if self.vs_model_validation is None
                else self.vs_model_validation.to_json(),
            },
            "vs_measurements": None
            if self.vs_measurements is None
            else {
                name: {model: st.to_json() for model, st in row.items()}
                for name, row in self.vs_measurements.items()
            },
        }
        return {
            "joint_offsets": joints,
            "angle_unit": "deg",
            "length_unit": "mm",
            "convention": "the real arm at joint reading q behaves like the nominal model at "
            "q + offset (add the offset to the reading before the nominal kinematics)",
            "tcp_mm": [[float(c) * 1e3 for c in row] for row in self.model.marker_offsets],
            "tcp_note": "the calibrated marker offsets (tool frame) the offsets were fitted with",
            "accuracy": accuracy,
            "undetermined": list(self.undetermined),
        }

    def to_csv(self) -> str:
        """``joint,type,offset,unit`` rows, the accuracy as ``#`` comment lines first."""
        lines = [f"# {line}" for line in self.accuracy_lines()]
        lines.append("joint,type,offset,unit")
        for row in self.to_json()["joint_offsets"]:
            lines.append(f"{row['name']},{row['type']},{row['offset']!r},{row['unit']}")
        return "\n".join(lines) + "\n"

    def accuracy_lines(self) -> list[str]:
        """The accuracy statement in words (mm)."""
        out = [
            "joint zero offsets: the real arm at joint reading q behaves like the nominal "
            "model at q + offset",
            f"offsets alone vs the full calibrated model ({self.fit_on}): mean "
            f"{self.vs_model.mean * 1e3:.4g} mm, max {self.vs_model.max * 1e3:.4g} mm",
        ]
        if self.undetermined:
            out.append(
                "not determined by the tool points (every point within 0.1 mm of the joint's "
                "axis), held at 0: " + ", ".join(self.undetermined)
            )
        if self.vs_model_validation is not None:
            v = self.vs_model_validation
            out.append(
                f"offsets alone vs the full model on the held-out configurations: mean "
                f"{v.mean * 1e3:.4g} mm, max {v.max * 1e3:.4g} mm"
            )
        for name, row in (self.vs_measurements or {}).items():
            parts = ", ".join(
                f"{label} mean {st.mean * 1e3:.4g} mm (max {st.max * 1e3:.4g})"
                for label, st in row.items()
            )
            out.append(f"{name} measurements: {parts}")
        return out


def _full_points(corrected: RobotModel, T: Array, markers: Array, q: Array) -> Array:
    Tq = T @ corrected.fk(np.atleast_2d(q))
    return np.einsum("mij,kj->mki", Tq[:, :3, :3], markers) + Tq[:, None, :3, 3]


def _fit_configurations(nominal: RobotModel, q_fit: Array | None) -> tuple[Array, str]:
    """The fit configurations (m, n) and their description: ``q_fit``, else seeded uniform
    ones within the joint limits."""
    if q_fit is None:
        q = nominal.random_configurations(DEFAULT_FIT_POSES, np.random.default_rng(0))
        return q, f"{DEFAULT_FIT_POSES} configurations uniform within the joint limits (seed 0)"
    q = np.atleast_2d(np.asarray(q_fit, dtype=float))
    return q, f"the {q.shape[0]} training configurations"


def _check_marker_counts(markers: Array, measurements: Any, validation: Any) -> None:
    """Refuse measurement sets with another number of markers than the calibration's."""
    for ms, what in ((measurements, "measurements"), (validation, "validation")):
        if ms is not None and np.shape(ms.points)[1] != markers.shape[0]:
            raise InvalidInput(
                f"the {what} have {np.shape(ms.points)[1]} marker(s), the calibration "
                f"{markers.shape[0]}: give the measurement sets it was identified from",
                loc=[what],
            )


def _fit_to_full_model(
    nominal: RobotModel, corrected: RobotModel, markers: Array, q: Array
) -> tuple[OffsetsModel, Array, NDArray[np.bool_]]:
    """The offsets model fitted to the full model's points at q (offsets only, the joints the
    tool points do not see held at 0): (fitted model, full model's points, seen joints)."""
    n = nominal.n_dof
    start = OffsetsModel(nominal, np.zeros(n), np.eye(4), markers)
    target = _full_points(corrected, np.eye(4), markers, q)
    _, J0 = _residuals_and_jacobian(start, q, target)
    rms = np.sqrt(np.sum(J0[:, :n] ** 2, axis=0) / max(J0.shape[0] / 3, 1))
    seen = rms >= UNDETERMINED_M_PER_RAD
    fitted = fit_offsets(start, q, target, offsets=seen, setup=False)
    return fitted, target, seen


def _vs_measurements(
    nominal: RobotModel,
    corrected: RobotModel,
    fitted: OffsetsModel,
    markers: Array,
    Tm: Array,
    measurements: Any,
    validation: Any,
    outliers: NDArray[np.bool_] | None,
    reported: dict[str, ErrorStatistics] | None,
) -> dict[str, dict[str, ErrorStatistics]]:
    """Per set (``train``, ``validation``): the offsets model's, the full model's and the
    nominal robot's error statistics against the measurements (``Tm`` the registration)."""
    pts = np.array(measurements.points, dtype=float)
    if outliers is not None and outliers.shape == pts.shape[:2]:
        pts[outliers] = np.nan
    qt = np.asarray(measurements.q, dtype=float)
    # the setup (registration, TCP) fitted again for the exported offsets, and for none
    start_m = OffsetsModel(nominal, fitted.offsets, Tm @ fitted.T_corr, fitted.marker_offsets)
    in_frame = fit_offsets(start_m, qt, pts, offsets=False)
    zero = OffsetsModel(nominal, np.zeros(nominal.n_dof), Tm, markers)
    plain = fit_offsets(zero, qt, pts, offsets=False)
    vs_meas: dict[str, dict[str, ErrorStatistics]] = {}
    for name, ms in (("train", measurements), ("validation", validation)):
        if ms is None:
            continue
        qm = np.asarray(ms.q, dtype=float)
        p = np.array(ms.points, dtype=float)
        if name == "train":
            p = pts
        vs_meas[name] = {
            "offsets_only": error_statistics(in_frame.points(qm) - p),
            "full_model": error_statistics(_full_points(corrected, Tm, markers, qm) - p),
            "nominal": error_statistics(plain.points(qm) - p),
        }
        if reported is not None and reported.get(name) is not None:
            vs_meas[name]["calibration_reported"] = reported[name]
    return vs_meas


def joint_offsets(
    nominal: RobotModel,
    corrected: RobotModel,
    *,
    marker_offsets: Array,
    T_tracker_base: Array,
    q_fit: Array | None = None,
    q_validation: Array | None = None,
    measurements: Any = None,
    validation: Any = None,
    outliers: NDArray[np.bool_] | None = None,
    reported: dict[str, ErrorStatistics] | None = None,
) -> JointOffsets:
    """The joint offsets of the calibrated robot ``corrected`` (of ``nominal``) and their
    accuracy (module docstring).

    Args:
        marker_offsets: (k, 3) calibrated tool points, m. T_tracker_base: (4, 4) calibrated
            registration (identity for points in the base frame).
        q_fit: (m, n) fit configurations (default: seeded, uniform within the joint limits).
        q_validation: held-out configurations for the model comparison.
        measurements, validation: :class:`MeasurementSet` s (training, held-out) or None.
        outliers: (m, k) training points left out of the fit (the calibration's outliers).
        reported: the calibration's own statistics after the fit per set (``train``,
            ``validation``), stated beside.
    """
    markers = np.asarray(marker_offsets, dtype=float).reshape(-1, 3)
    if q_fit is None and measurements is not None:
        q_fit = np.asarray(measurements.q, dtype=float)
    if q_validation is None and validation is not None:
        q_validation = np.asarray(validation.q, dtype=float)
    q, fit_on = _fit_configurations(nominal, q_fit)
    _check_marker_counts(markers, measurements, validation)
    fitted, target, seen = _fit_to_full_model(nominal, corrected, markers, q)
    vs_model = error_statistics(fitted.points(q) - target)
    vs_val = None
    if q_validation is not None:
        qv = np.atleast_2d(np.asarray(q_validation, dtype=float))
        vs_val = error_statistics(
            fitted.points(qv) - _full_points(corrected, np.eye(4), markers, qv)
        )
    vs_meas = None
    if measurements is not None:
        vs_meas = _vs_measurements(
            nominal,
            corrected,
            fitted,
            markers,
            np.asarray(T_tracker_base, dtype=float),
            measurements,
            validation,
            outliers,
            reported,
        )
    return JointOffsets(
        joint_names=nominal.joint_names,
        kinds=nominal.kinds,
        offsets=np.array(fitted.offsets),
        model=fitted,
        fit_on=fit_on,
        vs_model=vs_model,
        vs_model_validation=vs_val,
        vs_measurements=vs_meas,
        undetermined=tuple(
            name for name, ok in zip(nominal.joint_names, seen, strict=True) if not ok
        ),
    )
