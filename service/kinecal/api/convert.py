"""Converters between API schemas and the core / store (units to SI at the boundary)."""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any, TypeVar

from ..calib.errors import CalibError
from ..jobs.pipeline import job_fields
from ..store.models import JobRow, MeasurementRow, RobotRow
from .schemas import (
    DHTablePublic,
    JobError,
    JobLinks,
    JobProgress,
    JobPublic,
    MeasurementPublic,
    RobotJointPublic,
    RobotPublic,
)

if TYPE_CHECKING:
    from sqlalchemy import Row

    from ..calib.robot.model import RobotModel

T = TypeVar("T")


def prefix_locs(exc: CalibError, prefix: Sequence[str | int]) -> CalibError:
    """``exc`` with ``prefix`` put in front of every error ``loc`` (e.g. ``["body", "dh"]``)."""
    items = []
    for item in exc.errors or ({"loc": [], "msg": exc.message},):
        loc = list(item.get("loc", []))
        if loc[: len(prefix)] != list(prefix):
            loc = [*prefix, *loc]
        items.append({**item, "loc": loc})
    exc.errors = tuple(items)
    return exc


@contextmanager
def located(*prefix: str | int) -> Iterator[None]:
    """Re-raise any ``CalibError`` from the block with ``prefix`` on its error locations."""
    try:
        yield
    except CalibError as exc:
        raise prefix_locs(exc, prefix) from None


def _limit(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def public_joints(model: RobotModel) -> list[dict[str, Any]]:
    """The chain's joints as the API shows them (stored with an uploaded robot's row)."""
    return [
        {
            "name": j.name,
            "type": j.kind,
            "lower": _limit(j.lower),
            "upper": _limit(j.upper),
            "unit": "rad" if j.kind == "revolute" else "m",
        }
        for j in model.joints
    ]


def robot_public_from_row(row: RobotRow) -> RobotPublic | None:
    """The public view of an uploaded robot from its row alone (no model built); None for rows
    of older versions, which do not store their joints."""
    if row.joints is None:
        return None
    return RobotPublic(
        id=row.id,
        name=row.name,
        source=row.source,  # type: ignore[arg-type]
        description="",
        sha256=row.sha256,
        base_frame=row.base_frame,
        tool_frame=row.tool_frame,
        n_dof=len(row.joints),
        joints=[RobotJointPublic(**j) for j in row.joints],
        dh=DHTablePublic.model_validate(dict(row.dh)) if row.dh is not None else None,
        warnings=list(row.warnings or []),
        created_at=row.created_at,
        urdf_url=f"/v1/robots/{row.id}/urdf",
    )


def robot_public(
    robot_id: str,
    model: RobotModel,
    *,
    source: str,
    row: RobotRow | None = None,
    description: str = "",
) -> RobotPublic:
    joints = [
        RobotJointPublic(
            name=j.name,
            type=j.kind,
            lower=_limit(j.lower),
            upper=_limit(j.upper),
            unit="rad" if j.kind == "revolute" else "m",
        )
        for j in model.joints
    ]
    dh: dict[str, Any] | None = None
    if row is not None and row.dh is not None:
        dh = dict(row.dh)
    elif model.dh is not None:
        dh = model.dh.to_dict(length_unit="mm", angle_unit="deg")
    return RobotPublic(
        id=robot_id,
        name=row.name if row is not None else model.name,
        source=source,  # type: ignore[arg-type]
        description=description,
        sha256=row.sha256 if row is not None else None,
        base_frame=model.base_frame,
        tool_frame=model.tool_frame,
        n_dof=model.n_dof,
        joints=joints,
        dh=DHTablePublic.model_validate(dh) if dh is not None else None,
        warnings=list(model.warnings),
        created_at=row.created_at if row is not None else None,
        urdf_url=f"/v1/robots/{robot_id}/urdf",
    )


def measurement_public(row: MeasurementRow, *, with_data: bool = False) -> MeasurementPublic:
    data = row.data
    return MeasurementPublic(
        id=row.id,
        robot_id=row.robot_id,
        sha256=row.sha256,
        n_poses=row.n_poses,
        n_markers=row.n_markers,
        n_orientations=_orientation_count(data.get("orientations")),
        sigma_rotation_unit="rad" if data.get("sigma_rotation") is not None else None,
        frame=row.frame,  # type: ignore[arg-type]
        markers=list(data.get("markers") or []),
        joint_names=list(data.get("joint_names") or []),
        warnings=list(row.warnings or []),
        created_at=row.created_at,
        data=data if with_data else None,
    )


def _orientation_count(orientations: Any) -> int:
    """Measured orientations of a stored set (``to_dict``: per pose a quaternion or None per
    marker)."""
    if not isinstance(orientations, list):
        return 0
    return sum(q is not None for pose in orientations for q in pose)


def job_links(job_id: str) -> dict[str, str]:
    base = f"/v1/jobs/{job_id}"
    return {
        "self": base,
        "cancel": f"{base}/cancel",
        "urdf": f"{base}/urdf",
        "dh": f"{base}/dh",
        "report": f"{base}/report",
    }


def job_public(row: JobRow | Row[Any], *, with_result: bool = True) -> JobPublic:
    """The public job without its result; ``row`` is a :class:`JobRow` or a column row with
    the same attribute names (``JobRepository.get_state``). :func:`job_document` adds the stored
    result as it is (documented by ``CalibrationResultPublic``, never re-validated)."""
    # rows written by older versions may carry a traceback: never shown to clients
    error = (
        JobError(**{k: v for k, v in row.error.items() if k != "traceback"}) if row.error else None
    )
    return JobPublic(
        id=row.id,
        status=row.status,  # type: ignore[arg-type]
        **job_fields(row),
        attempts=row.attempts,
        cancel_requested=bool(row.cancel_requested),
        progress=JobProgress(phase=row.phase, iteration=row.iteration, cost=row.cost),
        created_at=row.created_at,
        started_at=row.started_at,
        finished_at=row.finished_at,
        updated_at=row.updated_at,
        error=error,
        result=None,
        links=JobLinks(**job_links(row.id)),
    )


def job_document(row: JobRow) -> dict[str, Any]:
    """The JSON of ``JobPublic`` for ``row``, with the (large, already JSON-safe) result inserted
    as stored rather than re-validated."""
    document = job_public(row, with_result=False).model_dump(mode="json")
    document["result"] = row.result
    return document
