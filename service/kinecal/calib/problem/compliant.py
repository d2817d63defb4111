"""The compliant problem: a calibration problem with joint compliances appended to its parameters
(:func:`with_compliance`), and what a result reports of them (:func:`compliance_report`,
:func:`compliance_document`).

The model of compliance (options, gravity torques, the default choice of joints) is
:mod:`kinecal.calib.problem.compliance`; the compliant problem is a
:class:`~kinecal.calib.problem.views.ProblemView` of the geometric one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..data.measurements import MeasurementSet
from ..errors import InvalidInput, NotIdentifiable
from ..robot.model import RobotModel
from .calibration_problem import CalibrationProblem
from .compliance import DEFLECTION_BOX, DEFLECTION_SCALE, ComplianceOptions, gravity_torques
from .error_model import ParameterSpec
from .identifiability import Identifiability, analyze
from .views import CachedJacobian, ProblemView, forwarded

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class CompliantProblem(ProblemView, CachedJacobian):
    """A calibration problem with joint compliances appended to its parameters.

    Same interface as :class:`~kinecal.calib.problem.build.CalibrationProblem`; ``x (P + c,)`` is
    the base problem's vector followed by one compliance per joint of ``options.joints``.
    """

    base: CalibrationProblem
    options: ComplianceOptions
    joint_index: tuple[int, ...]
    torques: Array  # (m, c) gravity torque of the compliant joints at the training poses
    parameters: tuple[ParameterSpec, ...]
    x0: Array
    free: NDArray[np.bool_]
    lower: Array
    upper: Array
    scales: Array
    identifiability: Identifiability
    warnings: tuple[str, ...]
    _flat: NDArray[np.int64] = field(repr=False)
    _jcache: dict[bytes, Array] = field(repr=False, default_factory=dict)

    # ------------------------------------------------------------------ delegated facts
    measurements = forwarded("measurements", "The training set of the base problem.")
    weights = forwarded("weights", "(R,) per-residual weights of the base problem.")
    n_measurement_residuals = forwarded("n_measurement_residuals", "Measurement rows.")
    n_residuals = forwarded("n_residuals", "R = measurement rows + ridge rows.")
    row_pose = forwarded("row_pose", "(R_meas,) pose index of each measurement row.")
    row_marker = forwarded("row_marker", "(R_meas,) marker index of each measurement row.")
    row_axis = forwarded("row_axis", "(R_meas,) axis (0 x, 1 y, 2 z) of each measurement row.")

    @property
    def n_geometric(self) -> int:
        return self.base.n_parameters

    # ------------------------------------------------------------------ helpers
    def base_x(self, x: ArrayLike) -> Array:
        """The geometric part (P,) of ``x``: the corrected robot, registration and marker offsets
        are the base problem's there (compliance is not part of the URDF)."""
        return self.split(x)[0]

    def split(self, x: ArrayLike) -> tuple[Array, Array]:
        """(geometric x (P,), compliances (c,))."""
        xa = np.asarray(x, dtype=float)
        if xa.shape != (self.n_parameters,):
            raise InvalidInput(
                f"x must have shape ({self.n_parameters},), got {xa.shape}", loc=["x"]
            )
        return xa[: self.n_geometric], xa[self.n_geometric :]

    def compliances(self, x: ArrayLike) -> Array:
        """(c,) compliances rad/(N·m) (m/N for prismatic joints) at x."""
        return self.split(x)[1].copy()

    def effective_q(self, x: ArrayLike, q: ArrayLike, torques: Array | None = None) -> Array:
        """Joint values after the deflection, q (N, n) → (N, n), rad / m."""
        _, c = self.split(x)
        Q = np.array(np.atleast_2d(np.asarray(q, dtype=float)))
        tau = (
            gravity_torques(self.model, Q, self.options)[:, list(self.joint_index)]
            if torques is None
            else torques
        )
        Q[:, list(self.joint_index)] -= tau * c[None, :]
        return Q

    def _shifted(self, x: ArrayLike) -> tuple[CalibrationProblem, Array]:
        """The base problem at the deflected training joint values, and the geometric x."""
        xb, _ = self.split(x)
        q_eff = self.effective_q(x, self.base.measurements.q, self.torques)
        return self.base.at_joint_values(q_eff), xb

    def joint_axes(self, x: ArrayLike, q: ArrayLike) -> tuple[Array, Array]:
        """Axis points and directions of every joint in the measurement frame at ``q`` (N, n)
        of the corrected model: ``(o (N, n, 3) m, w (N, n, 3) unit)``."""
        xb, _ = self.split(x)
        Q = np.atleast_2d(np.asarray(q, dtype=float))
        placements, _ = self.base.error_model.placements(xb)
        N = Q.shape[0]
        T = np.broadcast_to(np.asarray(self.base.T_tracker_base(xb)), (N, 4, 4)).copy()
        o = np.empty((N, self.model.n_dof, 3))
        w = np.empty((N, self.model.n_dof, 3))
        for i, (Pi, joint) in enumerate(zip(placements, self.model.joints, strict=True)):
            T = T @ np.asarray(Pi)
            axis = np.asarray(joint.axis, dtype=float)
            o[:, i] = T[:, :3, 3]
            w[:, i] = T[:, :3, :3] @ axis
            M = np.broadcast_to(np.eye(4), (N, 4, 4)).copy()
            if joint.kind == "prismatic":
                M[:, :3, 3] = Q[:, i, None] * axis
            else:
                K = np.array(
                    [[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]]
                )
                s, c = np.sin(Q[:, i])[:, None, None], np.cos(Q[:, i])[:, None, None]
                M[:, :3, :3] = np.eye(3) + s * K + (1 - c) * (K @ K)
            T = T @ M
        return o, w

    # ------------------------------------------------------------------ evaluation
    def predict(self, x: ArrayLike, q: ArrayLike | None = None) -> Array:
        """(N, k, 3) marker positions in the measurement frame, m (default: training poses)."""
        xb, _ = self.split(x)
        Q = self.base.measurements.q if q is None else np.atleast_2d(np.asarray(q, dtype=float))
        if Q.shape[1] != self.model.n_dof:
            raise InvalidInput(f"q must have {self.model.n_dof} columns", loc=["q"])
        torques = self.torques if q is None else None
        return self.base.predict(xb, self.effective_q(x, Q, torques))

    def rotation_errors(self, x: ArrayLike, measurements: MeasurementSet | None = None) -> Array:
        """(m, k, 3) rotation errors (rad) of measured orientations at the deflected joints
        (:meth:`CalibrationProblem.rotation_errors`)."""
        xb, _ = self.split(x)
        ms = self.base.measurements if measurements is None else measurements
        torques = self.torques if ms is self.base.measurements else None
        return self.base.rotation_errors(xb, measurements, q=self.effective_q(x, ms.q, torques))

    def residuals(self, x: ArrayLike, *, weighted: bool = False) -> Array:
        """(R,) model − measured (m), the base problem's rows (ridge rows last)."""
        shifted, xb = self._shifted(x)
        return shifted.residuals(xb, weighted=weighted)

    def jacobian(self, x: ArrayLike, *, weighted: bool = False) -> Array:
        """(R, P + c) analytic Jacobian (read-only); compliance columns ``−τ_i · ∂p/∂q_i`` at
        the deflected q, from the same forward pass as the geometric columns
        (:meth:`CalibrationProblem.jacobian_joints`)."""
        return self._cached_jacobian(np.asarray(x, dtype=float), self._jacobian, weighted)

    def _jacobian(self, xa: Array) -> Array:
        shifted, xb = self._shifted(xa)
        Jg, Jq = shifted.jacobian_joints(xb, self.joint_index)
        n_meas = self.base.n_measurement_residuals
        Jc = np.zeros_like(Jq)
        Jc[:n_meas] = -Jq[:n_meas] * self.torques[self.base.row_pose]
        out: Array = np.hstack([Jg, Jc])
        return out

    def residuals_batch(self, X: ArrayLike, *, weighted: bool = False) -> Array:
        """(S, R) residuals of a swarm, vectorised over particles and poses (each particle's
        deflection enters as a per-particle joint shift, :meth:`ChainEvaluator.predict_h`)."""
        Xa = np.atleast_2d(np.asarray(X, dtype=float))
        if Xa.ndim != 2 or Xa.shape[1] != self.n_parameters:
            raise InvalidInput(
                f"X must have shape (S, {self.n_parameters}), got {Xa.shape}", loc=["X"]
            )
        g = self.n_geometric
        shift = -Xa[:, g:, None] * self.torques.T[None]  # (S, c, m)
        return self.base.residuals_shifted(Xa[:, :g], shift, self.joint_index, weighted=weighted)


def with_compliance(
    problem: CalibrationProblem, options: ComplianceOptions | None
) -> CalibrationProblem | CompliantProblem:
    """``problem`` with compliance parameters for ``options.joints`` (unchanged when off)."""
    if options is None or not options.enabled:
        return problem
    model = problem.model
    unknown = [j for j in options.joints if j not in model.joint_names]
    if unknown:
        raise InvalidInput(
            f"compliance joints {unknown} are not joints of {model.name!r} "
            f"{list(model.joint_names)}",
            loc=["compliance", "joints"],
        )
    index = tuple(model.joint_names.index(j) for j in options.joints)
    tau_all = gravity_torques(model, problem.measurements.q, options)
    tau = np.ascontiguousarray(tau_all[:, list(index)])
    peak = np.max(np.abs(tau), axis=0)
    dead = [options.joints[i] for i in np.flatnonzero(peak < 1e-9)]
    if dead:
        raise NotIdentifiable(
            f"gravity torque of joint(s) {dead} is zero on every training pose (vertical axis, "
            "or no mass beyond them): their compliance has no effect",
            loc=["compliance", "joints"],
        )
    specs = _compliance_parameters(model, options, index, peak)
    params = tuple(problem.parameters) + tuple(specs)
    c = len(specs)
    ms = problem.measurements
    k = ms.n_markers
    flat = (problem.row_pose * k + problem.row_marker) * 3 + problem.row_axis
    scales = np.concatenate([problem.scales, [s.scale for s in specs]])
    half = DEFLECTION_BOX / peak
    x0 = np.concatenate([problem.x0, np.zeros(c)])
    stub = CompliantProblem(
        base=problem,
        options=options,
        joint_index=index,
        torques=tau,
        parameters=params,
        x0=x0,
        free=np.concatenate([problem.free, np.ones(c, dtype=bool)]),
        lower=np.concatenate([problem.lower, -half]),
        upper=np.concatenate([problem.upper, half]),
        scales=scales,
        identifiability=problem.identifiability,
        warnings=problem.warnings,
        _flat=np.asarray(flat, dtype=np.int64),
    )
    # identifiability of the geometry and the compliances together, at x0
    J0 = stub.jacobian(x0, weighted=True)[: problem.n_measurement_residuals]
    candidates = np.concatenate([problem.free, np.ones(c, dtype=bool)])
    info, ident = analyze(
        J0,
        scales,
        [p.name for p in params],
        candidates,
        n_poses=ms.n_poses,
        rtol=problem.options.rank_rtol,
    )
    warnings = list(problem.warnings)
    lost = [p.name for p, a, b in zip(params, candidates, ident, strict=True) if a and not b]
    if lost:
        warnings.append(
            f"with compliance, {lost} are not identifiable together with the rest; held at nominal"
        )
    for arr in (x0, stub.lower, stub.upper, scales, tau):
        arr.flags.writeable = False
    free = ident & candidates
    free.flags.writeable = False
    object.__setattr__(stub, "free", free)
    object.__setattr__(stub, "identifiability", info)
    object.__setattr__(stub, "warnings", tuple(dict.fromkeys(warnings)))
    return stub


@dataclass(frozen=True)
class JointCompliance:
    """Identified compliance of one joint: ``compliance`` rad/(N·m) (m/N prismatic) and its
    standard deviation, ``stiffness = 1/compliance`` (N·m/rad or N/m; None when ≤ 0),
    the largest |deflection| over the training poses (rad or m) and the largest torque."""

    joint: str
    unit: str
    compliance: float
    std: float | None
    stiffness: float | None
    max_deflection: float
    max_torque: float
    identified: bool

    def to_json(self) -> dict[str, Any]:
        revolute = self.unit == "rad/(N*m)"
        return {
            "joint": self.joint,
            "compliance": self.compliance,
            "compliance_unit": self.unit,
            "std": self.std,
            "stiffness": self.stiffness,
            "stiffness_unit": "N*m/rad" if revolute else "N/m",
            "max_deflection": self.max_deflection * 1e3,
            "max_deflection_unit": "mrad" if revolute else "mm",
            "max_torque": self.max_torque,
            "max_torque_unit": "N*m" if revolute else "N",
            "identified": self.identified,
        }


def compliance_report(result: Any) -> tuple[JointCompliance, ...]:
    """Per compliant joint of a result whose problem is a :class:`CompliantProblem`
    (an empty tuple otherwise)."""
    problem = _compliant_problem(result)
    if problem is None:
        return ()
    c = problem.compliances(result.x)
    out = []
    by_name = {p.name: p for p in result.parameters}
    for col, (j, _) in enumerate(zip(problem.options.joints, problem.joint_index, strict=True)):
        pr = by_name[f"{j}.compliance"]
        tau = problem.torques[:, col]
        value = float(c[col])
        out.append(
            JointCompliance(
                joint=j,
                unit=pr.unit,
                compliance=value,
                std=pr.std,
                stiffness=1.0 / value if value > 0 else None,
                max_deflection=float(np.max(np.abs(value * tau))),
                max_torque=float(np.max(np.abs(tau))),
                identified=bool(pr.estimated),
            )
        )
    return tuple(out)


def _compliant_problem(result: Any) -> CompliantProblem | None:
    problem = getattr(result, "problem", None)
    while problem is not None and not isinstance(problem, CompliantProblem):
        problem = getattr(problem, "base", None)  # e.g. a robust fit's masked problem
    return problem


def compliance_document(result: Any) -> dict[str, Any] | None:
    """The ``compliance`` entry of a result document (None when the result's problem has no
    compliance): the options as applied (SI, defaults filled in) and, per joint, the identified
    compliance with its std, the stiffness and the largest deflection and torque over the
    training poses (:meth:`JointCompliance.to_json`)."""
    problem = _compliant_problem(result)
    if problem is None:
        return None
    return {
        "options": problem.options.to_json(),
        "joints": [c.to_json() for c in compliance_report(result)],
        "note": "not in the corrected URDF (geometry only): a controller that wants it applies "
        "q - compliance x gravity torque to the commanded joints",
    }


def _compliance_parameters(
    model: RobotModel, options: ComplianceOptions, index: tuple[int, ...], peak: Array
) -> list[ParameterSpec]:
    """One parameter per compliant joint (rad/(N·m), m/N prismatic), its column scale the
    compliance that deflects the joint by :data:`DEFLECTION_SCALE` at its largest torque."""
    specs = []
    for j, i, pk in zip(options.joints, index, peak, strict=True):
        prismatic = model.kinds[i] == "prismatic"
        specs.append(
            ParameterSpec(
                name=f"{j}.compliance",
                group=cast(Any, "compliance"),
                unit=cast(Any, "m/N" if prismatic else "rad/(N*m)"),
                nominal=0.0,
                scale=DEFLECTION_SCALE / float(pk),
                link=i + 1,
                note=f"deflection = -compliance × gravity torque ({options.resolved_source}); "
                f"largest training torque {pk:.4g} {'N' if prismatic else 'N*m'}",
            )
        )
    return specs
