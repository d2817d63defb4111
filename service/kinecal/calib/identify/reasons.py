"""The vocabulary of a verdict (:mod:`kinecal.calib.identify.verdict`): a :class:`Reason` (code,
severity, message, details with units in their keys), the :class:`Verdict` and its gates'
bounds (:class:`VerdictOptions`, SI), and the robot's reach that scales them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from ..errors import InvalidInput

FloatArray = NDArray[np.float64]


Status = Literal["accepted", "suspect", "rejected"]
Severity = Literal["suspect", "rejected"]
STATUSES: tuple[str, ...] = ("accepted", "suspect", "rejected")

#: Every reason code the gates can give (documented in the module docstring).
CODES: tuple[str, ...] = (
    "angles-look-like-degrees",
    "angles-look-like-radians",
    "joint-values-impossible",
    "joints-outside-limits",
    "lengths-look-like-millimetres",
    "lengths-look-like-metres",
    "length-scale-mismatch",
    "frame-looks-like-tracker",
    "correction-too-large",
    "residual-above-noise",
    "rotation-residual-above-noise",
    "validation-above-training",
    "not-converged",
)

DEG_PER_RAD = 180.0 / math.pi
#: Smallest largest |value| (rad) of a degree column declared as rad: 540° of joint motion.
DEG_AS_RAD_MIN = 3.0 * math.pi
#: Largest |value| a radian column declared as degrees can reach: 2π read as degrees, in rad.
RAD_AS_DEG_MAX = 2.0 * math.pi * math.pi / 180.0


@dataclass(frozen=True)
class Reason:
    """One finding: ``code`` (:data:`CODES`), ``severity``, a ``message`` for people (naming
    the likely mistake and the fix), ``details`` (JSON-safe, units in the key names)."""

    code: str
    severity: Severity
    message: str
    details: Mapping[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            "code": self.code,
            "severity": self.severity,
            "message": self.message,
            "details": dict(self.details),
        }

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> Reason:
        sev = str(d.get("severity", "suspect"))
        if sev not in ("suspect", "rejected"):
            raise InvalidInput(f"unknown verdict severity {sev!r}", loc=["verdict", "reasons"])
        return cls(
            code=str(d["code"]),
            severity=sev,  # type: ignore[arg-type]
            message=str(d.get("message", "")),
            details=dict(d.get("details") or {}),
        )


@dataclass(frozen=True)
class Verdict:
    """``status``: ``accepted`` (no reason), ``suspect`` (reasons an expert should look at)
    or ``rejected`` (at least one rejecting reason: do not hand this model to a controller)."""

    status: Status
    reasons: tuple[Reason, ...] = ()

    @classmethod
    def of(cls, reasons: Sequence[Reason]) -> Verdict:
        """The verdict of ``reasons``: the worst severity, rejecting reasons first."""
        ordered = tuple(
            sorted(reasons, key=lambda r: 0 if r.severity == "rejected" else 1)
        )  # stable: the gates' order within a severity
        if any(r.severity == "rejected" for r in ordered):
            return cls("rejected", ordered)
        return cls("suspect" if ordered else "accepted", ordered)

    @property
    def accepted(self) -> bool:
        return self.status == "accepted"

    @property
    def rejected(self) -> bool:
        return self.status == "rejected"

    @property
    def codes(self) -> tuple[str, ...]:
        return tuple(r.code for r in self.reasons)

    def summary(self) -> str:
        """One line: the status and the reasons' messages."""
        if not self.reasons:
            return self.status
        return f"{self.status}: " + "; ".join(r.message for r in self.reasons)

    def to_json(self) -> dict[str, Any]:
        return {"status": self.status, "reasons": [r.to_json() for r in self.reasons]}

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> Verdict:
        status = str(d.get("status", ""))
        if status not in STATUSES:
            raise InvalidInput(f"unknown verdict status {status!r}", loc=["verdict", "status"])
        reasons = tuple(Reason.from_json(r) for r in d.get("reasons") or ())
        return cls(status, reasons)  # type: ignore[arg-type]


@dataclass(frozen=True)
class VerdictOptions:
    """Bounds of the plausibility gates (SI).

    Attributes:
        max_length_correction: largest plausible correction of one geometric length parameter,
            m; None = max(5 mm, 2 % of the robot's reach, :func:`reach`).
        max_angle_correction: largest plausible correction of one geometric angle, rad (2°).
        assumed_sigma: per-axis measurement noise assumed when the measurements give none, m
            (0.05 mm, a laser tracker at arm distance).
        residual_suspect, residual_reject: training residual after the fit (RMS per axis)
            over the noise σ above which the result is suspect / rejected.
        validation_suspect, validation_reject: validation mean error over the training mean
            error (after the fit) above which the result is suspect / rejected.
        limit_tolerance: how far a revolute joint value may lie outside its limits before it
            counts, rad (1°); prismatic joints: the same number in mm.
    """

    max_length_correction: float | None = None
    max_angle_correction: float = math.radians(2.0)
    assumed_sigma: float = 5e-5
    residual_suspect: float = 3.0
    residual_reject: float = 30.0
    validation_suspect: float = 2.0
    validation_reject: float = 5.0
    limit_tolerance: float = math.radians(1.0)

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None and f.name == "max_length_correction":
                continue
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise InvalidInput(
                    f"{f.name} must be a positive number", loc=["verdict_options", f.name]
                )
        for lo, hi in (
            ("residual_suspect", "residual_reject"),
            ("validation_suspect", "validation_reject"),
        ):
            if getattr(self, lo) > getattr(self, hi):
                raise InvalidInput(f"{lo} must be <= {hi}", loc=["verdict_options", lo])

    def length_bound(self, model: Any) -> float:
        """The length bound for ``model`` (m)."""
        if self.max_length_correction is not None:
            return float(self.max_length_correction)
        return max(5e-3, 0.02 * reach(model))

    def to_json(self) -> dict[str, Any]:
        """Lengths in mm, angles in deg (the REST and CLI units)."""
        mlc = self.max_length_correction
        return {
            "max_length_correction_mm": None if mlc is None else mlc * 1e3,
            "max_angle_correction_deg": self.max_angle_correction * DEG_PER_RAD,
            "assumed_sigma_mm": self.assumed_sigma * 1e3,
            "residual_suspect": self.residual_suspect,
            "residual_reject": self.residual_reject,
            "validation_suspect": self.validation_suspect,
            "validation_reject": self.validation_reject,
            "limit_tolerance_deg": self.limit_tolerance * DEG_PER_RAD,
        }

    @classmethod
    def from_json(cls, d: Mapping[str, Any] | None) -> VerdictOptions:
        """Inverse of :meth:`to_json` (missing keys: defaults; unknown keys raise)."""
        d = dict(d or {})
        known = set(cls().to_json())
        unknown = sorted(set(d) - known)
        if unknown:
            raise InvalidInput(
                f"unknown verdict option {unknown[0]!r}; expected one of {sorted(known)}",
                loc=["verdict_options", unknown[0]],
            )
        kw: dict[str, Any] = {}
        scale = {"_mm": 1e-3, "_deg": 1.0 / DEG_PER_RAD}
        for key, value in d.items():
            if value is None and key != "max_length_correction_mm":
                continue
            name, factor = key, 1.0
            for suffix, f in scale.items():
                if key.endswith(suffix):
                    name, factor = key[: -len(suffix)], f
            if value is None:
                kw[name] = None
                continue
            if not isinstance(value, int | float) or isinstance(value, bool):
                raise InvalidInput(f"{key} must be a number", loc=["verdict_options", key])
            kw[name] = float(value) * factor
        return cls(**kw)


def reach(model: Any) -> float:
    """An upper bound of the robot's reach (m): the sum of its link translations (joint
    placements and the tool transform) — the arm stretched out."""
    total = sum(float(np.linalg.norm(j.T_parent_joint[:3, 3])) for j in model.joints)
    return total + float(np.linalg.norm(np.asarray(model.T_last_tool)[:3, 3]))
