"""Calibration jobs: submit (202 + Location), list, get, cancel, delete; the corrected model (URDF,
DH table, UR kinematics YAML, joint zero offsets) and the HTML report are
:mod:`kinecal.api.routes.exports`, included here.

A job is validated completely before it is queued (robot, measurement sets and their robot,
method and options, error model, and the problem itself: too few poses for the identifiable
parameters is a 422 that says how many are needed), then written ``queued`` and handed to the
runner by id. Routes never run a job.
"""

from __future__ import annotations

import logging
import math
from typing import Annotated, Any

from fastapi import APIRouter, Query, Request
from fastapi.responses import JSONResponse, Response
from sqlalchemy.exc import IntegrityError

from ... import logs
from ...calib.errors import CalibError, InvalidInput, UnknownMethod
from ...calib.identify.robust_fit import robust_by_default
from ...calib.problem.error_model import default_kind
from ...jobs.pipeline import JOB_FIELDS, JobSpec, validate
from ...store import TERMINAL_STATUSES, JobRepository, JobRow, MeasurementRepository
from ...store.repositories import document_bytes, new_id
from ..auth import PrincipalDep
from ..convert import job_document, job_public, located
from ..deps import DatabaseDep, RunnerDep, SettingsDep
from ..errors import conflict, not_found
from ..polling import poll_job
from ..schemas import JobCreate, JobList, JobPublic, JobStatus
from ..tenancy import check_job_quota, visible_robot
from . import exports
from .job_lookup import _job_or_404

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])
log = logging.getLogger("kinecal.api.jobs")

#: Bounds of the paging parameters (a 64-bit offset overflows the database's integers).
MAX_OFFSET = 1_000_000_000
MAX_LIMIT = 1_000_000


def _problem_locs(exc: CalibError) -> CalibError:
    """Locations of ``build_problem`` errors in terms of the job request."""
    fields = {"measurements": "measurement_id", "validation": "validation_measurement_id"}
    items = []
    for item in exc.errors or ({"loc": [], "msg": exc.message},):
        loc = list(item.get("loc", []))
        if loc and loc[0] in fields:
            loc = [fields[loc[0]], *loc[1:]]
        items.append({**item, "loc": ["body", *loc]})
    exc.errors = tuple(items)
    return exc


def _error_model_options(body: JobCreate, kind: str) -> dict[str, Any] | None:
    """The job's error model options as stored: the core's JSON, marker offsets in m."""
    from ...calib.problem.error_model import ErrorModelOptions
    from ...calib.units import length_scale

    em = body.error_model_options
    if em is None:
        return None
    data = em.model_dump(exclude={"marker_offsets", "length_unit", "marker_rotations_deg"})
    with located("body"):
        ErrorModelOptions.from_json(data, kind=kind)  # the core's checks
    if em.marker_offsets:
        scale = length_scale(em.length_unit)
        data["marker_offsets"] = {
            name: [float(v) * scale for v in xyz] for name, xyz in em.marker_offsets.items()
        }
        data["length_unit"] = "m"
    if em.marker_rotations_deg:
        data["marker_rotations_rpy_rad"] = {
            name: [math.radians(float(v)) for v in rpy]
            for name, rpy in em.marker_rotations_deg.items()
        }
    return data


def _check_measurement_sets(repo: MeasurementRepository, body: JobCreate, tenant: Any) -> None:
    """The job's measurement sets exist for this tenant and belong to the job's robot."""
    for field in ("measurement_id", "validation_measurement_id"):
        ident = getattr(body, field)
        if ident is None:
            continue
        owner = repo.robot_of(ident, tenant)
        if owner is None:
            raise not_found("measurement set", ident, loc=["body", field])
        if owner != body.robot_id:
            raise InvalidInput(
                f"measurement set {ident!r} belongs to robot {owner!r}, not to {body.robot_id!r}",
                loc=["body", field],
            )


def _error_model_kind(body: JobCreate, model: Any) -> str:
    """The job's error model kind (default: the robot's), once the method is known and a DH
    model has a DH table."""
    from ...calib.identify import method_names

    error_model = body.error_model or default_kind(model)
    if error_model == "dh" and getattr(model, "dh", None) is None:
        raise InvalidInput(
            f"robot {body.robot_id!r} has no DH table: use error_model 'joint-placement'",
            loc=["body", "error_model"],
        )
    if body.method not in method_names():
        raise UnknownMethod(
            f"unknown method {body.method!r}; expected one of {method_names()}",
            loc=["body", "method"],
        )
    return error_model


@router.post(
    "",
    response_model=JobPublic,
    status_code=202,
    responses={404: {}, 422: {}},
)
def create_job(
    body: JobCreate,
    db: DatabaseDep,
    runner: RunnerDep,
    settings: SettingsDep,
    principal: PrincipalDep,
) -> JSONResponse:
    """Submit a calibration job; 202 with `Location: /v1/jobs/{id}`. Poll the job until its
    status is `succeeded`, `failed` or `canceled`."""
    tenant = principal.tenant
    error_model = _check_inputs(db, body, tenant, settings)
    spec = _job_spec(body, settings, error_model)
    try:
        with db.session() as session:
            # buildable: identifiable, consistent
            validate(session, spec, key=db.url, robots_dir=settings.robots_dir)
    except CalibError as exc:
        raise _problem_locs(exc) from None
    row = JobRow(
        id=new_id("job"),
        tenant=tenant,
        **spec.row_fields(),
        status="queued",
        cancel_requested=False,
        attempts=0,
        size_bytes=document_bytes(dict(body.options), spec.compliance),
    )
    _insert_job(db, row, settings)
    runner.submit(row.id)
    with logs.bound(job_id=row.id):  # the line that ties the request id to the job id
        log.info("job %s queued: %s on robot %s", row.id, row.method, row.robot_id)
    return JSONResponse(
        job_document(row), status_code=202, headers={"Location": f"/v1/jobs/{row.id}"}
    )


def _check_inputs(db: DatabaseDep, body: JobCreate, tenant: Any, settings: Any) -> str:
    """The robot and measurement sets of the job exist for ``tenant``, its method is known and
    its options' work fits the set; the job's error model kind."""
    from ...calib.identify import check_work, options_from_dict

    with db.session() as session:
        model = visible_robot(
            session,
            body.robot_id,
            tenant,
            loc=["body", "robot_id"],
            robots_dir=settings.robots_dir,
        )
        _check_measurement_sets(MeasurementRepository(session), body, tenant)
    error_model = _error_model_kind(body, model)
    with db.session() as session:
        ms = MeasurementRepository(session).get(body.measurement_id, tenant)
        n_points = ms.n_poses * ms.n_markers if ms is not None else 0
    with located("body"):  # the core's locations start with "options"
        check_work(options_from_dict(body.method, body.options), n_points)
    return error_model


def _job_spec(body: JobCreate, settings: Any, error_model: str) -> JobSpec:
    """The job as it will be stored (options checked by the core, defaults filled in)."""
    compliance = _compliance_request(body.compliance)
    residual_model = _residual_request(body.residual_model)
    em_options = _error_model_options(body, error_model)
    verdict_options = body.verdict_options.model_dump() if body.verdict_options else None
    if verdict_options is not None:
        from ...calib.identify.verdict import VerdictOptions

        with located("body"):
            VerdictOptions.from_json(verdict_options)  # the bounds' order
    time_limit = min(body.time_limit_s or settings.job_time_limit_s, settings.job_time_limit_s)
    given = {name: getattr(body, name) for name in JOB_FIELDS}
    return JobSpec(
        job_id="",
        **{
            **given,
            "error_model": error_model,
            "options": dict(body.options),
            "compliance": compliance,
            "robust": body.robust
            if body.robust is not None
            else robust_by_default(body.method, body.options),
            "time_limit_s": time_limit,
            "error_model_options": em_options,
            "verdict_options": verdict_options,
            "residual_model": residual_model,
        },
    )


def _insert_job(db: DatabaseDep, row: JobRow, settings: Any) -> None:
    """Store the queued job within the tenant's quota; 409 when a measurement set of it was
    deleted meanwhile (nothing stored)."""
    try:
        with db.session() as session:
            check_job_quota(session, row.tenant, settings)
            JobRepository(session).add(row)
    except IntegrityError:
        # a measurement set deleted between the checks above and this insert (its foreign
        # key): nothing was stored
        raise conflict(
            "a measurement set of this job was deleted while the job was submitted; nothing "
            "was stored: upload it again and resubmit",
            loc=["body", "measurement_id"],
        ) from None


@router.get("", response_model=JobList)
def list_jobs(
    db: DatabaseDep,
    settings: SettingsDep,
    principal: PrincipalDep,
    status: Annotated[list[JobStatus] | None, Query(description="Repeatable.")] = None,
    robot_id: Annotated[str | None, Query()] = None,
    limit: Annotated[
        int, Query(ge=1, le=MAX_LIMIT, description="Page size (capped at the service's).")
    ] = 100,
    offset: Annotated[int, Query(ge=0, le=MAX_OFFSET)] = 0,
) -> JobList:
    """Jobs, newest first, filtered by status (repeatable) and robot; without results."""
    limit = min(limit, settings.max_page_size)
    with db.session() as session:
        rows, total = JobRepository(session).list(
            status=status,
            robot_id=robot_id,
            kind="calibration",
            limit=limit,
            offset=offset,
            tenant=principal.tenant,
        )
    return JobList(
        items=[job_public(r, with_result=False) for r in rows],
        total=total,
        limit=limit,
        offset=offset,
    )


@router.get("/{job_id}", response_model=JobPublic, responses={404: {}})
async def get_job(job_id: str, request: Request, principal: PrincipalDep) -> Response:
    """Status, progress (phase, iteration, cost), timestamps, error, and the result JSON."""
    # The polling hot path (kinecal.api.polling; PollFastPath usually answers before routing).
    body = await poll_job(
        request.app.state.db, request.app.state.job_cache, job_id, principal.tenant
    )
    if body is None:
        raise not_found("job", job_id, loc=["path", "job_id"])
    return Response(body, media_type="application/json")


@router.post(
    "/{job_id}/cancel",
    response_model=JobPublic,
    status_code=202,
    responses={404: {}, 409: {"description": "The job already ended."}},
)
def cancel_job(
    job_id: str, db: DatabaseDep, runner: RunnerDep, principal: PrincipalDep
) -> JSONResponse:
    """Cancel a queued job (at once) or a running one (it stops at its next iteration)."""
    with db.session() as session:
        repo = JobRepository(session)
        before = repo.get(job_id, principal.tenant)
        if before is None:
            raise not_found("job", job_id, loc=["path", "job_id"])
        if before.status in ("succeeded", "failed", "canceled"):
            raise conflict(
                f"job {job_id!r} already ended ({before.status}); nothing to cancel",
                loc=["path", "job_id"],
            )
        repo.request_cancel(job_id)
    runner.cancel(job_id)
    row = _job_or_404(db, job_id, principal)
    return JSONResponse(job_document(row), status_code=202)


# the downloads (URDF, DH table, UR kinematics, joint offsets, report), here in the route order
router.include_router(exports.router)


@router.delete(
    "/{job_id}",
    status_code=204,
    response_class=Response,
    responses={404: {}, 409: {"description": "The job is queued or running: cancel it first."}},
)
def delete_job(job_id: str, request: Request, db: DatabaseDep, principal: PrincipalDep) -> Response:
    """Delete an ended job with its result, corrected URDF / DH table and report (admin);
    refused (409) while it is queued or running: cancel it first."""
    with db.session() as session:
        repo = JobRepository(session)
        row = repo.get_state(job_id, principal.tenant)
        if row is None:
            raise not_found("job", job_id, loc=["path", "job_id"])
        if row.status not in TERMINAL_STATUSES:
            raise conflict(
                f"job {job_id!r} is {row.status}: cancel it first (POST /v1/jobs/{job_id}/cancel)",
                loc=["path", "job_id"],
            )
        repo.delete(job_id)
    request.app.state.job_cache.discard(job_id)
    request.app.state.report_cache.discard(job_id)
    return Response(status_code=204)


def _residual_request(given: Any) -> dict[str, Any] | None:
    """The job's ``residual_model`` column: the options as the core reads them back (a kind
    alone: its defaults), or None."""
    if given is None:
        return None
    from ...calib.identify.residual_model import ResidualModelOptions
    from ...calib.option_data import from_mapping, to_mapping

    data = {"kind": given} if isinstance(given, str) else given.model_dump(exclude_unset=True)
    with located("body"):
        return to_mapping(from_mapping(ResidualModelOptions, data))


def _compliance_request(given: Any) -> dict[str, Any]:
    """The job's ``compliance`` column: ``{"auto": true, ...}`` (default, or an object without
    joints: the joints with the largest gravity torques, where they can be computed),
    ``{"joints": []}`` (geometry only) or the options given."""
    if given is None:
        return {"auto": True}
    data: dict[str, Any] = given.model_dump(exclude_unset=True)
    if data.get("joints") is None:
        data.pop("joints", None)
    if "joints" not in data:
        data["auto"] = True
    return data
