"""The downloads of a calibration job: the corrected model (URDF, DH table, UR kinematics
YAML, joint zero offsets) and the HTML report, routes of ``/v1/jobs`` (included into
:data:`kinecal.api.routes.jobs.router` where they stand in its route order).

Each needs a succeeded job; the model downloads refuse (409, with the reasons) a job whose
verdict is rejected unless ``accept_suspect=true``.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Query, Request
from fastapi.responses import HTMLResponse, Response

from ...calib.errors import CalibError, InvalidInput
from ...catalog import RobotNotFound
from ...jobs.pipeline import JobSpec, build
from ...store import JobRow, MeasurementRepository
from ..auth import Principal, PrincipalDep
from ..deps import DatabaseDep, SettingsDep
from ..errors import ApiError, not_found
from ..schemas import DHTablePublic
from .job_lookup import _succeeded

#: No prefix nor tags of its own: the jobs router's (``/v1/jobs``, ``jobs``) once included.
router = APIRouter()


AcceptSuspect = Annotated[
    bool,
    Query(
        description="Hand out the corrected model of a job whose verdict is rejected (you "
        "checked the reasons and take the model anyway)."
    ),
]


def _exportable(
    db: DatabaseDep, job_id: str, principal: Principal, accept_suspect: bool
) -> tuple[JobRow, str]:
    """The succeeded job and its verdict status; 409 with the reasons when it is rejected and
    ``accept_suspect`` is not set."""
    row = _succeeded(db, job_id, principal)
    verdict = (row.result or {}).get("verdict") or {}
    status = str(verdict.get("status", "accepted"))
    if status == "rejected" and not accept_suspect:
        reasons = [r for r in verdict.get("reasons") or [] if r.get("severity") == "rejected"]
        raise ApiError(
            409,
            f"job {job_id!r} ended with verdict rejected: "
            + "; ".join(str(r.get("message")) for r in reasons)
            + " (add ?accept_suspect=true to download it anyway)",
            code="verdict-rejected",
            errors=[
                {"loc": ["result", "verdict"], "msg": str(r.get("message")), "code": r.get("code")}
                for r in reasons
            ]
            or [{"loc": ["result", "verdict"], "msg": "rejected"}],
        )
    return row, status


@router.get(
    "/{job_id}/urdf",
    response_class=Response,
    responses={200: {"content": {"application/xml": {}}}, 404: {}, 409: {}},
)
def get_job_urdf(
    job_id: str, db: DatabaseDep, principal: PrincipalDep, accept_suspect: AcceptSuspect = False
) -> Response:
    """The corrected URDF: the input URDF with corrected joint origins (names, limits,
    inertias, visuals, meshes kept) and the calibrated marker frames; 409 unless succeeded,
    and 409 with the reasons when the verdict is rejected (unless `accept_suspect=true`).
    Header `Kinecal-Verdict`: the verdict's status."""
    row, status = _exportable(db, job_id, principal, accept_suspect)
    return Response(
        row.corrected_urdf or "",
        media_type="application/xml",
        headers={
            "Content-Disposition": f'attachment; filename="{job_id}.urdf"',
            "Kinecal-Verdict": status,
        },
    )


DHConvention = Annotated[
    Literal["standard", "modified"] | None,
    Query(
        description="Convention of the table (default: the robot's table's, else standard). "
        "Another convention than the identified table's gives the DH form of the corrected "
        "chain."
    ),
]
DHPlain = Annotated[
    bool,
    Query(
        description="Plain four-parameter rows (no Hayati beta): refused (409) where "
        "consecutive axes are parallel but tilted (an ill-conditioned common normal)."
    ),
]


_STATS = {"type": ["object", "null"], "description": "error statistics (mm): mean_mm, max_mm, ..."}
#: The JSON document of ``GET /v1/jobs/{id}/joint-offsets``.
JOINT_OFFSETS_SCHEMA: dict[str, Any] = {
    "type": "object",
    "required": ["joint_offsets", "angle_unit", "length_unit", "convention", "accuracy"],
    "properties": {
        "joint_offsets": {
            "type": "array",
            "items": {
                "type": "object",
                "required": ["name", "type", "offset", "unit"],
                "properties": {
                    "name": {"type": "string"},
                    "type": {"type": "string", "enum": ["revolute", "prismatic"]},
                    "offset": {"type": "number"},
                    "unit": {"type": "string", "enum": ["deg", "mm"]},
                },
            },
        },
        "angle_unit": {"type": "string", "const": "deg"},
        "length_unit": {"type": "string", "const": "mm"},
        "convention": {"type": "string"},
        "tcp_mm": {"type": "array", "items": {"type": "array", "items": {"type": "number"}}},
        "tcp_note": {"type": "string"},
        "undetermined": {
            "type": "array",
            "items": {"type": "string"},
            "description": "joints whose offset the tool points cannot see (held at 0): every"
            " point within 0.1 mm of the joint's axis",
        },
        "accuracy": {
            "type": "object",
            "properties": {
                "vs_full_model": {
                    "type": "object",
                    "properties": {
                        "configurations": {"type": "string"},
                        "fit": _STATS,
                        "validation": _STATS,
                    },
                },
                "vs_measurements": {
                    "type": ["object", "null"],
                    "description": "per set (train, validation): offsets_only, full_model, "
                    "nominal, calibration_reported statistics",
                    "additionalProperties": {
                        "type": "object",
                        "additionalProperties": _STATS,
                    },
                },
            },
        },
    },
}


def _stored_result(
    db: DatabaseDep, row: JobRow, settings: Any, *, with_problem: bool = False
) -> tuple[Any, Any]:
    """The job's result read back on its nominal robot, and (``with_problem``) its problem
    rebuilt from the stored inputs (None when they are no longer loadable)."""
    from ...calib.data.export import geometric_document
    from ...calib.identify.result import CalibrationResult
    from ...catalog import bundled_names, load_robot, model_from_row
    from ...store import RobotRepository

    with db.session() as session:
        if row.robot_id in bundled_names(settings.robots_dir):
            model = load_robot(session, row.robot_id, robots_dir=settings.robots_dir)
        else:
            # built from the stored row, as the worker builds it (the upload's cached model may
            # carry the table's own name, and the result is bound to the URDF text)
            robot = RobotRepository(session).get(row.robot_id)
            if robot is None:
                raise not_found("robot", row.robot_id, loc=["path", "job_id"])
            model = model_from_row(robot)
    try:
        result = CalibrationResult.from_json(geometric_document(row.result or {}), model)
    except InvalidInput as exc:  # e.g. a bundled robot changed since the job ran
        raise _not_exportable(row.id, exc, "exportable result") from None
    if not with_problem:
        return result, None
    try:
        with db.session() as session:
            problem = build(session, JobSpec.from_row(row), robots_dir=settings.robots_dir)
    except (CalibError, RobotNotFound):
        problem = None
    return result, problem


def _not_exportable(job_id: str, exc: CalibError, what: str) -> ApiError:
    return ApiError(
        409,
        f"job {job_id!r} has no {what}: {exc.message}",
        code="not-exportable",
        loc=["path", "job_id"],
    )


@router.get(
    "/{job_id}/dh",
    response_model=DHTablePublic,
    response_model_exclude_unset=True,
    responses={404: {}, 409: {}},
)
def get_job_dh(
    job_id: str,
    db: DatabaseDep,
    principal: PrincipalDep,
    settings: SettingsDep,
    accept_suspect: AcceptSuspect = False,
    convention: DHConvention = None,
    plain: DHPlain = False,
) -> dict[str, Any]:
    """The corrected DH table (the robot upload's schema, units inside): the identified table
    of a DH robot calibrated with the `dh` error model, else the DH form of the corrected chain
    (any serial chain has one with Hayati's beta where consecutive axes are parallel; its FK
    equals the corrected model's within 1e-9 m). 409 unless succeeded, when the verdict is
    rejected (unless `accept_suspect=true`), or when `plain=true` meets a tilted parallel
    pair."""
    from ...calib.data.export import corrected_dh_table

    row, _ = _exportable(db, job_id, principal, accept_suspect)
    stored = row.corrected_dh
    if stored is not None and not plain and convention in (None, stored.get("convention")):
        return dict(stored)
    result, _ = _stored_result(db, row, settings)
    try:
        out = corrected_dh_table(result, convention=convention, hayati=not plain)
    except InvalidInput as exc:
        raise _not_exportable(job_id, exc, "DH table of that kind") from None
    return out.table


@router.get(
    "/{job_id}/ur-kinematics",
    response_class=Response,
    responses={
        200: {"content": {"application/yaml": {"schema": {"type": "string"}}}},
        404: {},
        409: {},
    },
)
def get_job_ur_kinematics(
    job_id: str,
    db: DatabaseDep,
    principal: PrincipalDep,
    settings: SettingsDep,
    accept_suspect: AcceptSuspect = False,
) -> Response:
    """The UR kinematics YAML of a calibrated Universal Robots arm: the `kinematics:` block
    (`shoulder`, `upper_arm`, `forearm`, `wrist_1`, `wrist_2`, `wrist_3`, each `x, y, z` in m
    and `roll, pitch, yaw` in rad, and `hash`) that ur_description's `ur.urdf.xacro` loads as
    `kinematics_params`; loaded through that chain its FK equals the corrected model's within
    1e-9 m. 409 unless succeeded, when the verdict is rejected (unless `accept_suspect=true`),
    when the robot is not a UR arm, or when the calibration moved the tool frame off the wrist_3
    axis (the YAML cannot carry that; the message states the residual)."""
    from ...calib.data.export import ur_kinematics_of

    row, status = _exportable(db, job_id, principal, accept_suspect)
    result, _ = _stored_result(db, row, settings)
    try:
        ur = ur_kinematics_of(result)
    except InvalidInput as exc:
        raise _not_exportable(job_id, exc, "UR kinematics") from None
    return Response(
        ur.text,
        media_type="application/yaml",
        headers={
            "Content-Disposition": f'attachment; filename="{job_id}_kinematics.yaml"',
            "Kinecal-Verdict": status,
            "Kinecal-Max-Deviation-M": f"{ur.max_deviation_m:.3e}",
        },
    )


@router.get(
    "/{job_id}/joint-offsets",
    response_class=Response,
    responses={
        200: {
            "content": {
                "application/json": {"schema": JOINT_OFFSETS_SCHEMA},
                "text/csv": {"schema": {"type": "string"}},
            }
        },
        404: {},
        409: {},
    },
)
def get_job_joint_offsets(
    job_id: str,
    db: DatabaseDep,
    principal: PrincipalDep,
    settings: SettingsDep,
    accept_suspect: AcceptSuspect = False,
    format: Annotated[
        Literal["json", "csv"], Query(description="`json` (default) or `csv`.")
    ] = "json",
) -> Response:
    """The joint zero offsets alone (deg; mm for prismatic joints), the part of the calibration
    most controllers accept: the real arm at joint reading q behaves like the nominal model at
    q + offset. With the accuracy they give, next to the full model's: against the full model
    (training and held-out configurations) and against the job's measurements (training and
    held-out; registration and TCP fitted again, as a controller's base frame and TCP are set
    apart from its kinematics). CSV: `joint,type,offset,unit`, the accuracy as `#` lines."""
    import json

    from ...calib.data.export import joint_offsets_of

    row, status = _exportable(db, job_id, principal, accept_suspect)
    result, problem = _stored_result(db, row, settings, with_problem=True)
    measurements = getattr(problem, "measurements", None)
    validation = getattr(problem, "validation", None)
    jo = joint_offsets_of(result, measurements=measurements, validation=validation)
    headers = {"Kinecal-Verdict": status}
    if format == "csv":
        headers["Content-Disposition"] = f'attachment; filename="{job_id}_joint_offsets.csv"'
        return Response(jo.to_csv(), media_type="text/csv", headers=headers)
    return Response(
        json.dumps(jo.to_json(), allow_nan=False), media_type="application/json", headers=headers
    )


@router.get(
    "/{job_id}/report",
    response_class=HTMLResponse,
    responses={200: {"content": {"text/html": {}}}, 404: {}, 409: {}},
)
def get_job_report(
    job_id: str,
    request: Request,
    db: DatabaseDep,
    principal: PrincipalDep,
    settings: SettingsDep,
) -> HTMLResponse:
    """The calibration report: one self-contained HTML page (statistics before/after, parameter
    table with uncertainties and identifiability, outliers, export check, inline SVG figures; no
    scripts, nothing loaded from the network; when the robot has earlier calibrations, their
    history and the parameter drift up to this job); 409 unless succeeded."""
    from ...report import ReportContext, render_report
    from ...report.history import history_section
    from ..history import load_history

    row = _succeeded(db, job_id, principal)
    # a succeeded job's report never changes: rendered once per process (seconds of figures)
    cache = request.app.state.report_cache
    cached = cache.get(job_id, principal.tenant)
    if cached is not None:
        return HTMLResponse(cached)
    spec = JobSpec.from_row(row)
    try:  # the job's inputs give the robot and the per-point errors before/after
        with db.session() as session:
            problem = build(session, spec, robots_dir=settings.robots_dir)
    except (CalibError, RobotNotFound):
        problem = None  # inputs no longer loadable: the report of the stored result alone
    with db.session() as session:  # the robot's calibrations up to this one
        history, _ = load_history(session, row.robot_id, principal.tenant, until=row.finished_at)
    context = ReportContext(
        title=f"Calibration report — job {job_id}",
        robot={"name": row.robot_id} if problem is None else None,
        provenance=_provenance(db, row, principal),
        sections=(history_section(history, current=job_id),) if len(history.runs) > 1 else (),
    )
    page = render_report(row.result or {}, problem=problem, context=context, export_check=False)
    cache.put(job_id, principal.tenant, page.encode("utf-8"))
    return HTMLResponse(page)


def _provenance(db: Any, row: JobRow, principal: Principal) -> dict[str, Any]:
    """What the job's report was made from: the job, when it ran, and the stored sets with the
    SHA-256 of their content."""
    inputs: dict[str, str] = {}
    with db.session() as session:
        repo = MeasurementRepository(session)
        for label, ident in (
            ("measurement set", row.measurement_id),
            ("validation set", row.validation_measurement_id),
        ):
            digest = repo.sha256_of(ident, principal.tenant) if ident else None
            if digest is not None:
                inputs[f"{label} {ident}"] = digest
    out: dict[str, Any] = {"job": row.id, "inputs": inputs}
    if row.finished_at is not None:
        out["calibrated (UTC)"] = row.finished_at.replace(microsecond=0).isoformat()
    return out
