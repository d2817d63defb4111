"""The outcome of an identification: :class:`CalibrationResult` (frozen) and its JSON.

SI inside (m, rad). :meth:`CalibrationResult.to_json` converts at the boundary: lengths in mm,
angles in deg, every value next to its unit field.

Uncertainty: the covariance of the free parameters is ``σ² (JᵀWJ)⁻¹`` at the solution (J the
identification Jacobian of the free columns, W the weights, including a robust loss's IRLS
weights). With the measurements' σ given (weights ∝ 1/σ) the covariance is absolute,
``σ_ref² (JᵀWJ)⁻¹`` with ``σ_ref`` the σ of a residual of weight 1; without, σ² is estimated
from the residuals, ``Σ r² / (R − p)``. Parameters the data cannot determine are held at
nominal and reported with ``identifiable: false``, ``identified: null`` and no std; the value
the corrected model uses is ``value`` (the nominal one). Every result carries a
:class:`~kinecal.calib.identify.verdict.Verdict` (``verdict``; :mod:`.verdict`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .base import (
    FloatArray,
    IdentifiabilityLike,
    Problem,
)
from .iso9283 import AccuracyTest, accuracy_test_from_json
from .metrics import (
    ErrorStatistics,
    error_norms,
    error_statistics_from_json,
)
from .residual_model import ResidualModel
from .rotation_result import RotationStatistics, rotation_json, rotations_from_json
from .stored_result import (
    StoredProblem,
    float_or_nan,
    stored_covariance,
    stored_error_model,
    stored_field,
    stored_identifiability,
    stored_markers,
    stored_registration,
    stored_residuals,
)
from .verdict import Verdict, VerdictOptions, assess

_UNIT_JSON = {"m": ("mm", 1e3), "rad": ("deg", 180.0 / math.pi)}


def _num(v: float | None, factor: float = 1.0) -> float | None:
    if v is None or not math.isfinite(v):
        return None
    return float(v) * factor


@dataclass(frozen=True)
class ParameterResult:
    """One parameter, SI (``unit`` is ``"m"`` or ``"rad"``).

    ``nominal`` value of the model, ``delta`` the correction (delta coordinates), ``value =
    nominal + delta`` the value the corrected model uses; ``identified``: ``value`` when the data
    determined it (identifiable and estimated), else None; ``std`` its standard deviation (None
    when not estimated); ``identifiable``: False when the data cannot determine it;
    ``estimated``: it was free in the solve (False when unidentifiable or fixed by the user).
    """

    name: str
    group: str
    unit: str
    nominal: float
    identified: float | None
    delta: float
    std: float | None
    identifiable: bool
    estimated: bool

    @property
    def value(self) -> float:
        """The value in the corrected model (SI): ``nominal + delta``."""
        return self.nominal + self.delta

    def to_json(self) -> dict[str, Any]:
        """Lengths in mm, angles in deg, with the ``unit`` field saying which; ``identified``
        is null for a parameter the data did not determine (``value`` is the one the corrected
        model uses, ``delta`` the correction applied: 0 when held at nominal)."""
        unit, f = _UNIT_JSON.get(self.unit, (self.unit, 1.0))
        determined = self.identified is not None
        return {
            "name": self.name,
            "group": self.group,
            "unit": unit,
            "nominal": _num(self.nominal, f),
            "identified": _num(self.identified, f) if determined else None,
            "delta": _num(self.delta, f),
            "value": _num(self.value, f),
            "std": _num(self.std, f),
            "identifiable": self.identifiable,
            "estimated": self.estimated,
        }

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> ParameterResult:
        """Inverse of :meth:`to_json` (mm / deg back to SI)."""
        unit = str(d["unit"])
        si, f = {"mm": ("m", 1e-3), "deg": ("rad", math.pi / 180.0)}.get(unit, (unit, 1.0))
        nominal = float(d["nominal"]) * f
        value = d.get("value")
        if value is None:
            value = d["identified"] if d.get("identified") is not None else d["nominal"]
        delta = float(value) * f - nominal
        return cls(
            name=str(d["name"]),
            group=str(d["group"]),
            unit=si,
            nominal=nominal,
            identified=None if d.get("identified") is None else nominal + delta,
            delta=delta,
            std=None if d.get("std") is None else float(d["std"]) * f,
            identifiable=bool(d["identifiable"]),
            estimated=bool(d["estimated"]),
        )


@dataclass(frozen=True)
class Statistics:
    """Error statistics before (``x0``: nominal robot, registration guess) and after, on the
    training set and, when given, on the validation set; ``validation_compensated``: the
    validation errors of the geometric + learned residual prediction (a residual model only,
    :mod:`.residual_fit`; equal to ``after`` when the model was not used)."""

    train_before: ErrorStatistics
    train_after: ErrorStatistics
    validation_before: ErrorStatistics | None
    validation_after: ErrorStatistics | None
    validation_compensated: ErrorStatistics | None = None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "train": {"before": self.train_before.to_json(), "after": self.train_after.to_json()}
        }
        if self.validation_before is not None and self.validation_after is not None:
            out["validation"] = {
                "before": self.validation_before.to_json(),
                "after": self.validation_after.to_json(),
            }
            if self.validation_compensated is not None:
                out["validation"]["compensated"] = self.validation_compensated.to_json()
        else:
            out["validation"] = None
        return out


def robot_fingerprint(model: Any) -> str:
    """SHA-256 of the nominal robot's URDF text: which robot a result belongs to."""
    import hashlib

    return hashlib.sha256(str(model.urdf).encode("utf-8")).hexdigest()


def statistics_from_json(d: dict[str, Any]) -> Statistics:
    """Inverse of :meth:`Statistics.to_json`."""
    val = d.get("validation")
    return Statistics(
        train_before=error_statistics_from_json(d["train"]["before"]),
        train_after=error_statistics_from_json(d["train"]["after"]),
        validation_before=error_statistics_from_json(val["before"]) if val else None,
        validation_after=error_statistics_from_json(val["after"]) if val else None,
        validation_compensated=(
            error_statistics_from_json(val["compensated"])
            if val and val.get("compensated")
            else None
        ),
    )


@dataclass(frozen=True)
class PoseResidual:
    """Residuals of one training pose after the solve: ``residuals (k, 3)`` m (predicted −
    measured, NaN unseen), ``errors (k,)`` their norms, ``outlier (k,)`` flags."""

    pose_id: str
    residuals: FloatArray
    errors: FloatArray
    outlier: NDArray[np.bool_]

    def to_json(self) -> dict[str, Any]:
        return {
            "pose_id": self.pose_id,
            "error_mm": [_num(float(v), 1e3) for v in self.errors],
            "residual_mm": [[_num(float(c), 1e3) for c in row] for row in self.residuals],
            "outlier": [bool(b) for b in self.outlier],
        }


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """An identification result (SI). See the module docstring for the uncertainty model.

    ``x (P,)`` final delta coordinates; ``parameters`` per parameter; ``covariance (p, p)`` of
    the free parameters (SI, in the order of ``free_names``); ``sigma`` the per-residual noise
    (m) given or estimated, ``sigma_source`` ``"given"`` or ``"estimated"``; ``residuals
    (m, k, 3)`` predicted − measured on the training poses after the solve (m, NaN unseen),
    ``outliers (m, k)`` flags per training (pose, marker), ``pose_residuals`` both per pose;
    ``history`` (phase, iteration, cost); ``cost_before`` / ``cost_after`` the objective
    (module :mod:`kinecal.calib.identify.base`); ``timing_s`` wall time of solve + result,
    ``solve_s`` of the solver alone. ``residual_model``: the learned residual model fitted on
    top (:func:`~kinecal.calib.identify.residual_fit.fit_residual_model`), or None; the
    corrected model stays geometric. With measured orientations (6-DoF): ``rotation_statistics``
    the rotation errors before and after (rad, :mod:`.rotation_result`; None without) and
    ``marker_rotations`` ``{marker: R_tool_marker (3, 3)}`` the identified marker frames of the
    oriented markers (empty without).
    """

    method: str
    status: str
    message: str
    x: FloatArray
    parameters: tuple[ParameterResult, ...]
    free_names: tuple[str, ...]
    covariance: FloatArray
    sigma: float | None
    sigma_source: str
    statistics: Statistics
    pose_ids: tuple[str, ...]
    residuals: FloatArray
    outliers: NDArray[np.bool_]
    markers: tuple[str, ...]
    identifiability: IdentifiabilityLike
    history: tuple[tuple[str, int, float], ...]
    iterations: int
    cost_before: float
    cost_after: float
    cost_unit: str
    options: dict[str, Any]
    timing_s: float
    solve_s: float
    problem: Problem = field(repr=False)
    verdict: Verdict = field(default=Verdict("accepted"))
    #: ISO 9283-style AP / RP of the validation poses visited more than once (None: no pose of
    #: the validation set is repeated; :mod:`kinecal.calib.identify.iso9283`).
    accuracy_test: AccuracyTest | None = None
    residual_model: ResidualModel | None = None
    rotation_statistics: RotationStatistics | None = None
    marker_rotations: Mapping[str, FloatArray] = field(default_factory=dict)

    def assessed(self, options: VerdictOptions | None = None) -> CalibrationResult:
        """This result with its verdict computed again with ``options`` (bounds)."""
        return replace(self, verdict=assess(self, options))

    @property
    def pose_residuals(self) -> tuple[PoseResidual, ...]:
        """Per training pose: residuals (k, 3), their norms and outlier flags (built on demand
        from :attr:`residuals` (m, k, 3) and :attr:`outliers` (m, k))."""
        norms = error_norms(self.residuals)
        return tuple(
            PoseResidual(pid, self.residuals[j], norms[j], self.outliers[j])
            for j, pid in enumerate(self.pose_ids)
        )

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    @property
    def corrected_model(self) -> Any:
        """The corrected :class:`~kinecal.calib.robot.model.RobotModel` (``problem.apply(x)``)."""
        return self.problem.apply(self.x)

    @property
    def T_tracker_base(self) -> FloatArray:
        """Identified pose of the robot base in the tracker frame (4, 4), m."""
        return np.asarray(self.problem.T_tracker_base(self.x))

    @property
    def marker_offsets(self) -> FloatArray:
        """Identified marker positions in the tool frame (k, 3), m."""
        return np.asarray(self.problem.marker_offsets(self.x))

    def parameter(self, name: str) -> ParameterResult:
        for p in self.parameters:
            if p.name == name:
                return p
        raise KeyError(name)

    def to_json(self) -> dict[str, Any]:
        """JSON-safe dict (issue 3 item 5): lengths mm, angles deg, units explicit."""
        ident = self.identifiability
        poses = self.pose_residuals
        outliers = [
            {
                "pose_id": pr.pose_id,
                "marker": self.markers[j],
                "error_mm": _num(float(pr.errors[j]), 1e3),
            }
            for pr in poses
            for j in np.flatnonzero(pr.outlier)
        ]
        return {
            "method": self.method,
            "status": self.status,
            "message": self.message,
            "length_unit": "mm",
            "angle_unit": "deg",
            "statistics": self.statistics.to_json(),
            "parameters": [p.to_json() for p in self.parameters],
            "identifiability": {
                "rank": int(ident.rank),
                "n_parameters": int(ident.n_parameters),
                "condition_number": _num(float(ident.condition_number)),
                "o1": _num(float(ident.o1)),
                "unidentifiable": list(ident.unidentifiable),
                "combinations": list(getattr(ident, "combinations", ())),
            },
            "noise": {
                "sigma_mm": _num(self.sigma, 1e3) if self.sigma is not None else None,
                "source": self.sigma_source,
            },
            "pose_residuals": [pr.to_json() for pr in poses],
            "outliers": outliers,
            "history": [
                {"phase": ph, "iteration": it, "cost": _num(c)} for ph, it, c in self.history
            ],
            "cost_unit": self.cost_unit,
            "cost_before": _num(self.cost_before),
            "cost_after": _num(self.cost_after),
            "iterations": self.iterations,
            "options": self.options,
            "timing": {"total_s": self.timing_s, "solve_s": self.solve_s},
            "verdict": self.verdict.to_json(),
            "accuracy_test": None if self.accuracy_test is None else self.accuracy_test.to_json(),
            **self._setup_json(),
            **rotation_json(self.rotation_statistics, self.marker_rotations),
            **(
                {"residual_model": self.residual_model.to_json()}
                if self.residual_model is not None
                else {}
            ),
        }

    def _setup_json(self) -> dict[str, Any]:
        """What turns the parameters back into a robot: the error model options, the
        registration and the marker offsets (mm), the poses and markers."""
        T = np.array(self.T_tracker_base, dtype=float)
        T[:3, 3] *= 1e3
        offsets = np.asarray(self.marker_offsets, dtype=float).reshape(-1, 3) * 1e3
        problem: Any = self.problem
        options: Any = getattr(problem, "options", None)
        while not hasattr(options, "rank_rtol") and hasattr(problem, "base"):
            problem = problem.base  # a compliant or masked problem: its geometric base
            options = getattr(problem, "options", None)
        em = options.to_json() if hasattr(options, "rank_rtol") else None
        model = getattr(problem, "model", None)
        return {
            "robot_sha256": None if model is None else robot_fingerprint(model),
            "error_model_options": em,
            "registration": {
                "T_tracker_base": [[_num(float(v)) for v in row] for row in T],
                "length_unit": "mm",
                "identified": any(
                    p.group == "registration" and p.estimated for p in self.parameters
                ),
                "note": "pose of the robot base in the measurement frame (translation in mm); "
                "not part of the robot model",
            },
            "marker_offsets": {
                name: [_num(float(v)) for v in row]
                for name, row in zip(self.markers, offsets, strict=True)
            },
            "marker_offsets_unit": "mm (tool frame)",
            "pose_ids": list(self.pose_ids),
            "markers": list(self.markers),
        }

    @classmethod
    def from_json(cls, doc: dict[str, Any], model: Any) -> CalibrationResult:
        """A result read back from :meth:`to_json` (e.g. ``result.json``) for the nominal robot
        ``model`` it was identified on. Its problem is a :class:`StoredProblem`: the corrected
        model, registration and marker offsets work; the statistics, identifiability and
        verdict are the stored ones; the covariance holds the stored standard deviations on its
        diagonal. Raises :class:`~kinecal.calib.errors.InvalidInput` naming the field when the
        document does not fit the robot."""
        from ..problem.error_model import ErrorModelOptions

        _check_robot(doc, model)
        params = _stored_parameters(doc)
        markers, offsets = stored_markers(doc)
        T = stored_registration(doc)
        options = ErrorModelOptions.from_json(stored_field(doc, "error_model_options"))
        rot_stats, rotations = rotations_from_json(doc)
        em = stored_error_model(model, options, params, markers, offsets, T, rotations)
        x, free, cov = stored_covariance(params)
        pose_ids = tuple(str(i) for i in stored_field(doc, "pose_ids"))
        res, out = stored_residuals(doc, pose_ids, markers)
        noise = doc.get("noise") or {}
        timing = doc.get("timing") or {}
        f = float_or_nan
        return cls(
            method=str(stored_field(doc, "method")),
            status=str(stored_field(doc, "status")),
            message=str(doc.get("message", "")),
            x=x,
            parameters=params,
            free_names=free,
            covariance=cov,
            sigma=None if noise.get("sigma_mm") is None else float(noise["sigma_mm"]) * 1e-3,
            sigma_source=str(noise.get("source", "estimated")),
            statistics=statistics_from_json(stored_field(doc, "statistics")),
            pose_ids=pose_ids,
            residuals=res,
            outliers=out,
            markers=markers,
            identifiability=stored_identifiability(doc),
            history=tuple(
                (str(h["phase"]), int(h["iteration"]), f(h.get("cost")))
                for h in doc.get("history") or ()
            ),
            iterations=int(doc.get("iterations") or 0),
            cost_before=f(doc.get("cost_before")),
            cost_after=f(doc.get("cost_after")),
            cost_unit=str(doc.get("cost_unit", "m^2")),
            options=dict(doc.get("options") or {}),
            timing_s=f(timing.get("total_s")),
            solve_s=f(timing.get("solve_s")),
            problem=StoredProblem(model, em, params, T, offsets),  # type: ignore[arg-type]
            verdict=Verdict.from_json(doc.get("verdict") or {"status": "accepted"}),
            accuracy_test=accuracy_test_from_json(doc["accuracy_test"])
            if doc.get("accuracy_test")
            else None,
            residual_model=(
                None
                if doc.get("residual_model") is None
                else ResidualModel.from_json(doc["residual_model"])
            ),
            rotation_statistics=rot_stats,
            marker_rotations=rotations,
        )


def _check_robot(doc: dict[str, Any], model: Any) -> None:
    """Refuse a result document identified on another nominal robot than ``model``."""
    from ..errors import InvalidInput

    stored = doc.get("robot_sha256")
    if stored is not None and stored != robot_fingerprint(model):
        raise InvalidInput(
            f"the result was identified on another robot than {model.name!r} (its nominal "
            "URDF differs): give the robot it was calibrated from",
            loc=["result", "robot_sha256"],
        )


def _stored_parameters(doc: dict[str, Any]) -> tuple[ParameterResult, ...]:
    """The geometric parameters of a result document in SI.

    The joint compliances (group "compliance") are not geometry: the corrected model read back
    is the geometric one; they stay in the document's "compliance" entry
    (problem.compliance.deflection_of_document turns it into the arm's deflection).
    """
    return tuple(
        ParameterResult.from_json(p)
        for p in stored_field(doc, "parameters")
        if not (isinstance(p, dict) and p.get("group") == "compliance")
    )
