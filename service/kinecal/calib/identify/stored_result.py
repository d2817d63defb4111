"""A calibration result read back from its JSON document
(:meth:`~kinecal.calib.identify.result.CalibrationResult.from_json`): the problem it stands on
(:class:`StoredProblem`: robot, error model, stored registration and marker offsets), the stored
identifiability figures, and the residuals and outlier flags (mm in the document, m here).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .base import FloatArray


@dataclass(frozen=True)
class StoredIdentifiability:
    """The identifiability summary read back from a result document."""

    rank: int
    n_parameters: int
    condition_number: float
    o1: float
    unidentifiable: tuple[str, ...]
    combinations: tuple[str, ...]


@dataclass(frozen=True, eq=False)
class StoredProblem:
    """What a result read back from its JSON (:meth:`CalibrationResult.from_json`) needs of a
    problem: the nominal robot, the error model (for :meth:`apply`), the parameters, and the
    stored registration and marker offsets. It has no measurements: a loaded result keeps its
    stored statistics and verdict."""

    model: Any
    error_model: Any
    parameters: tuple[Any, ...]
    T_tracker_base_value: FloatArray
    marker_offsets_value: FloatArray
    measurements: None = None
    validation: None = None

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters)

    @property
    def options(self) -> Any:
        """The error model options (``ErrorModelOptions``)."""
        return self.error_model.options

    def apply(self, x: FloatArray) -> Any:
        return self.error_model.apply(np.asarray(x, dtype=float))

    def T_tracker_base(self, x: FloatArray) -> FloatArray:
        return self.T_tracker_base_value

    def marker_offsets(self, x: FloatArray) -> FloatArray:
        return self.marker_offsets_value


def float_or_nan(v: Any) -> float:
    """``v`` as a float, NaN for None (a figure the document does not state)."""
    return float("nan") if v is None else float(v)


def stored_field(doc: dict[str, Any], key: str) -> Any:
    """``doc[key]``, else :class:`~kinecal.calib.errors.InvalidInput` naming the field."""
    from ..errors import InvalidInput

    if key not in doc or doc[key] is None:
        raise InvalidInput(f"the result document has no {key!r}", loc=["result", key])
    return doc[key]


def stored_markers(doc: dict[str, Any]) -> tuple[tuple[str, ...], FloatArray]:
    """The marker names and their stored offsets (k, 3) m, tool frame (``marker_offsets``,
    mm)."""
    markers = tuple(str(m) for m in stored_field(doc, "markers"))
    offsets_mm = stored_field(doc, "marker_offsets")
    offsets = np.array([offsets_mm[m] for m in markers], dtype=float).reshape(-1, 3) * 1e-3
    return markers, offsets


def stored_registration(doc: dict[str, Any]) -> FloatArray:
    """The stored registration ``T_tracker_base`` (4, 4), translation in m (mm stored)."""
    reg = stored_field(doc, "registration")
    T = np.array(reg["T_tracker_base"], dtype=float)
    T[:3, 3] *= 1e-3
    return T


def stored_covariance(
    params: tuple[Any, ...],
) -> tuple[FloatArray, tuple[str, ...], FloatArray]:
    """The solution ``x`` (the parameters' deltas), the free parameters' names and their
    covariance: the stored standard deviations squared on its diagonal (0 where none), both
    read-only."""
    x = np.array([p.delta for p in params], dtype=float)
    x.flags.writeable = False
    free = tuple(p.name for p in params if p.estimated)
    std = [p.std if p.std is not None else 0.0 for p in params if p.estimated]
    cov = np.diag(np.square(np.asarray(std, dtype=float)))
    cov.flags.writeable = False
    return x, free, cov


def stored_residuals(
    doc: dict[str, Any], pose_ids: tuple[str, ...], markers: tuple[str, ...]
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """The stored per-pose residuals (m, k, 3) m (NaN where unseen) and outlier flags (m, k)
    of a result document (``pose_residuals``, mm)."""
    rows = doc.get("pose_residuals") or []
    res = np.full((len(pose_ids), len(markers), 3), np.nan)
    out = np.zeros((len(pose_ids), len(markers)), dtype=bool)
    for j, pr in enumerate(rows[: len(pose_ids)]):
        for k, r in enumerate((pr.get("residual_mm") or [])[: len(markers)]):
            res[j, k] = [np.nan if v is None else float(v) * 1e-3 for v in r]
        out[j, : len(markers)] = [bool(b) for b in (pr.get("outlier") or [])[: len(markers)]]
    res.flags.writeable = False
    out.flags.writeable = False
    return res, out


def stored_identifiability(doc: dict[str, Any]) -> StoredIdentifiability:
    """The stored identifiability figures of a result document."""
    ident = doc.get("identifiability") or {}
    f = float_or_nan
    return StoredIdentifiability(
        rank=int(ident.get("rank") or 0),
        n_parameters=int(ident.get("n_parameters") or 0),
        condition_number=f(ident.get("condition_number")),
        o1=f(ident.get("o1")),
        unidentifiable=tuple(ident.get("unidentifiable") or ()),
        combinations=tuple(ident.get("combinations") or ()),
    )


def stored_error_model(
    model: Any,
    options: Any,
    params: tuple[Any, ...],
    markers: tuple[str, ...],
    offsets: FloatArray,
    T: FloatArray,
    rotations: Mapping[str, FloatArray] | None = None,
) -> Any:
    """The error model a stored result was identified with, rebuilt on ``model``; raises
    :class:`~kinecal.calib.errors.InvalidInput` when its parameters are not the stored ones.
    ``rotations``: the stored marker frames ``{marker: R_tool_marker}`` of the oriented markers
    (6-DoF): they get their rotation parameters back, started where the stored deltas lead to
    the stored rotation."""
    from ..errors import InvalidInput
    from ..problem.error_model import build_error_model

    oriented, R0 = _stored_marker_frames(params, markers, rotations or {})
    em = build_error_model(
        model,
        options,
        markers=markers,
        marker_p0=offsets,
        T_tracker_base0=T,
        registration=any(p.group == "registration" for p in params),
        oriented=oriented,
        marker_R0=R0,
    )
    names = tuple(p.name for p in params)
    if tuple(em.names) != names:
        raise InvalidInput(
            f"the result's parameters do not belong to robot {model.name!r} with the "
            f"{options.kind!r} error model (expected {list(em.names)[:4]}..., got "
            f"{list(names)[:4]}...)",
            loc=["result", "parameters"],
        )
    return em


def _stored_marker_frames(
    params: tuple[Any, ...], markers: tuple[str, ...], rotations: Mapping[str, FloatArray]
) -> tuple[tuple[int, ...], FloatArray | None]:
    """The oriented markers (indices, marker order) and the starting rotations R0 (o, 3, 3)
    with ``exp([r]×) · R0`` the stored rotation at the stored rotation vector r (rad)."""
    import pinocchio as pin

    from ..errors import InvalidInput

    unknown = sorted(set(rotations) - set(markers))
    if unknown:
        raise InvalidInput(
            f"marker_rotations names marker {unknown[0]!r}, which is not among the markers",
            loc=["result", "marker_rotations", unknown[0]],
        )
    oriented = tuple(j for j, name in enumerate(markers) if name in rotations)
    if not oriented:
        return (), None
    value = {p.name: float(p.value) for p in params}
    R0 = []
    for j in oriented:
        name = markers[j]
        r = np.array([value.get(f"{name}.r{c}", 0.0) for c in "xyz"])
        R0.append(pin.exp3(r).T @ np.asarray(rotations[name], dtype=float))
    return oriented, np.array(R0)
