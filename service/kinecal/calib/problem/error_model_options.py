"""The options of a geometric error model (which parameters to identify, how to select them)
and the default model kind of a robot. SI inside; JSON with ``parallel_tolerance_deg``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

from ..errors import InvalidInput
from ..robot.model import RobotModel

ErrorKind = Literal["dh", "joint-placement"]


def default_kind(model: RobotModel) -> ErrorKind:
    """The error model of ``model`` when none is asked for: ``"dh"`` for a robot with a DH table,
    ``"joint-placement"`` for any other (URDF) robot. The one place of this rule (REST jobs, the
    CLI, plans, simulation and selection call it)."""
    return "dh" if getattr(model, "dh", None) is not None else "joint-placement"


@dataclass(frozen=True)
class ErrorModelOptions:
    """Which geometric parameters to identify.

    Attributes:
        kind: ``"dh"`` (DH robots only) or ``"joint-placement"`` (any robot).
        registration: identify ``T_tracker_base`` (6 params); None = iff the measurements are in
            the tracker frame.
        markers: identify the marker offsets (3 per marker) and the rotations of markers with
            measured orientations (3 each); False = hold them at the given values (default
            the tool frame's origin and orientation).
        fixed: parameter names, group names (``dh``, ``joint``, ``registration``, ``marker``) or
            glob patterns (``"theta*"``, ``"joint_1.*"``) held at nominal.
        selection: ``"identifiable"`` (free = the subset chosen by QR with column pivoting) or
            ``"all-ridge"`` (all non-fixed parameters free, with ridge rows toward x0).
        ridge: weight of the ridge rows (dimensionless): a deviation of one column scale
            (1 mm / 1 mrad) costs like a residual of ``sqrt(ridge)`` mm.
        hayati: use Hayati's beta instead of d on (nearly) parallel-axis DH rows.
        parallel_tolerance: angle (rad) under which two consecutive axes count as parallel.
        rank_rtol: singular values below ``rank_rtol · σ_max`` of the scaled Jacobian are zero.
            The default 1e-3 keeps the condition number of the identified subset under 1000 in
            1 mm / 1 mrad units: a direction 1000× weaker than the strongest would be fitted to
            noise (e.g. d5 and α6 of a marker a millimetre off the last axis, σ ≈ 100 mm),
            and is held at nominal and reported instead.
    """

    kind: ErrorKind = "dh"
    registration: bool | None = None
    markers: bool = True
    fixed: tuple[str, ...] = ()
    selection: Literal["identifiable", "all-ridge"] = "identifiable"
    ridge: float = 1e-6
    hayati: bool = True
    parallel_tolerance: float = math.radians(5.0)
    rank_rtol: float = 1e-3

    def __post_init__(self) -> None:
        if self.kind not in ("dh", "joint-placement"):
            raise InvalidInput(
                f"error model kind must be 'dh' or 'joint-placement', got {self.kind!r}",
                loc=["error_model", "kind"],
            )
        if self.selection not in ("identifiable", "all-ridge"):
            raise InvalidInput(
                f"selection must be 'identifiable' or 'all-ridge', got {self.selection!r}",
                loc=["error_model", "selection"],
            )
        if not (math.isfinite(self.ridge) and self.ridge > 0):
            raise InvalidInput("ridge must be positive", loc=["error_model", "ridge"])
        if not (0 < self.parallel_tolerance < math.pi / 2):
            raise InvalidInput(
                "parallel_tolerance must be in (0, π/2) rad",
                loc=["error_model", "parallel_tolerance"],
            )
        if not (0 < self.rank_rtol < 1):
            raise InvalidInput("rank_rtol must be in (0, 1)", loc=["error_model", "rank_rtol"])
        object.__setattr__(self, "fixed", tuple(str(f) for f in self.fixed))

    def to_json(self) -> dict[str, Any]:
        """JSON-safe (``parallel_tolerance`` in degrees: ``parallel_tolerance_deg``)."""
        return {
            "kind": self.kind,
            "registration": self.registration,
            "markers": self.markers,
            "fixed": list(self.fixed),
            "selection": self.selection,
            "ridge": self.ridge,
            "hayati": self.hayati,
            "parallel_tolerance_deg": math.degrees(self.parallel_tolerance),
            "rank_rtol": self.rank_rtol,
        }

    @classmethod
    def from_json(
        cls, d: Mapping[str, Any] | None, *, kind: str | None = None
    ) -> ErrorModelOptions:
        """Inverse of :meth:`to_json`; missing keys take the defaults, ``kind`` (when given)
        overrides, unknown keys raise :class:`InvalidInput` naming the key."""
        data = dict(d or {})
        known = set(cls().to_json())
        unknown = sorted(set(data) - known)
        if unknown:
            raise InvalidInput(
                f"unknown error model option {unknown[0]!r}; expected one of {sorted(known)}",
                loc=["error_model_options", unknown[0]],
            )
        if "parallel_tolerance_deg" in data:
            data["parallel_tolerance"] = math.radians(float(data.pop("parallel_tolerance_deg")))
        if "fixed" in data:
            data["fixed"] = tuple(data["fixed"] or ())
        if kind is not None:
            data["kind"] = kind
        return cls(**data)
