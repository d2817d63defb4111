"""Run one calibration job from the store, calling the calibration core only.

The database row is the source of truth. A runner (local process pool, Celery, ...) claims a job
(``JobRepository.claim`` / ``claim_next``, which returns the attempt number) and hands it to
:func:`run_job`, which

1. loads the robot (bundled registry name or uploaded row) and the measurement sets,
2. builds the problem and solves it with the job's method, options and seed, writing progress
   (phase, iteration, cost) at most every ``progress_interval_s`` and polling the cancel flag and
   the time limit through the solver's cooperative ``cancel`` callback,
3. exports the corrected URDF (and DH table), reloads it in Pinocchio (export check) and stores
   result, URDF and DH in one transaction, conditional on the attempt still owning the job.

Any exception ends the job ``failed`` with a JSON error; a cancel ends it ``canceled``.
"""

from __future__ import annotations

import contextvars
import json
import logging
import os
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .. import logs
from ..calib.errors import CalibError, Canceled
from ..catalog import RobotNotFound, load_measurements, load_robot
from ..store import Database, JobRepository
from ..store.db import json_safe
from .monitor import JobMonitor

if TYPE_CHECKING:
    from sqlalchemy.orm import Session


log = logging.getLogger("kinecal.jobs")

#: Largest deviation (m) the reloaded corrected URDF may show against the identified model.
EXPORT_CHECK_TOLERANCE_M = 1e-9


#: Names of exceptions a runner raises asynchronously inside a job past its time limit
#: (Celery's soft time limit): the job ends ``failed`` with code ``time-limit``.
RUNNER_TIME_LIMIT_ERRORS: frozenset[str] = frozenset({"SoftTimeLimitExceeded"})


@dataclass(frozen=True)
class JobSpec:
    """What a job asks for: the one declaration of a job's option fields.

    The REST request (``JobCreate``) and response (``JobPublic``) and the store's job row carry
    these fields under the same names (:data:`JOB_FIELDS`; a test checks all three), and are
    filled from / read into a spec by name (:meth:`from_row`, :meth:`row_fields`,
    :func:`job_fields`) instead of field by field.
    """

    job_id: str
    robot_id: str
    measurement_id: str
    validation_measurement_id: str | None
    method: str
    error_model: str
    options: dict[str, Any]
    seed: int | None
    time_limit_s: float
    robust: bool = False
    compliance: dict[str, Any] | None = None
    error_model_options: dict[str, Any] | None = None
    verdict_options: dict[str, Any] | None = None
    residual_model: dict[str, Any] | None = None

    @classmethod
    def from_row(cls, row: Any) -> JobSpec:
        """The spec of a job row (``kinecal.store.models`` job)."""
        return cls(job_id=row.id, **job_fields(row))

    def row_fields(self) -> dict[str, Any]:
        """The job row's columns of this spec (:data:`JOB_FIELDS`)."""
        return {name: getattr(self, name) for name in JOB_FIELDS}


#: The option fields of a job (every :class:`JobSpec` field but its id).
JOB_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(JobSpec) if f.name != "job_id")

_NORMALISE: dict[str, Callable[[Any], Any]] = {
    "options": lambda v: dict(v or {}),
    "time_limit_s": float,
    "robust": bool,
    "compliance": lambda v: dict(v) if v else None,
    "error_model_options": lambda v: dict(v) if v else None,
    "verdict_options": lambda v: dict(v) if v else None,
    "residual_model": lambda v: dict(v) if v else None,
}


def job_fields(row: Any) -> dict[str, Any]:
    """The :data:`JOB_FIELDS` of a job row (or a column row with the same names), normalised
    (options a dict, time limit a float, robust a bool, compliance a dict or None)."""
    out = {}
    for name in JOB_FIELDS:
        value = getattr(row, name)
        convert = _NORMALISE.get(name)
        out[name] = convert(value) if convert is not None else value
    return out


def error_model_of(spec: JobSpec) -> tuple[Any, dict[str, Any] | None]:
    """The job's ``ErrorModelOptions`` and its marker offsets ({name: xyz}, m) or None."""
    from ..calib.problem.error_model import ErrorModelOptions

    data = dict(spec.error_model_options or {})
    offsets = data.pop("marker_offsets", None)
    data.pop("length_unit", None)  # the offsets are stored in m
    data.pop("marker_rotations_rpy_rad", None)  # marker_rotations_of
    return ErrorModelOptions.from_json(data, kind=spec.error_model), offsets


def marker_rotations_of(spec: JobSpec) -> dict[str, Any] | None:
    """The job's given rotations of 6-DoF marker frames ({name: rpy}, rad) or None."""
    rotations = (spec.error_model_options or {}).get("marker_rotations_rpy_rad")
    return dict(rotations) if rotations else None


def build(session: Session, spec: JobSpec, *, robots_dir: Path | None = None) -> Any:
    """Build the calibration problem of ``spec`` (robot, bundled ones from ``robots_dir``,
    measurements, error model, and the joint compliances when asked for)."""
    from ..calib.problem.build import build_problem
    from ..calib.problem.compliance import resolve_compliance
    from ..calib.problem.compliant import with_compliance

    model = load_robot(session, spec.robot_id, robots_dir=robots_dir)
    measurements = load_measurements(session, spec.measurement_id)
    validation = (
        load_measurements(session, spec.validation_measurement_id)
        if spec.validation_measurement_id
        else None
    )
    options, offsets = error_model_of(spec)
    problem = build_problem(
        model, measurements, error_model=options, validation=validation, marker_guess=offsets,
        marker_rotation_guess=marker_rotations_of(spec),
    )  # fmt: skip
    if spec.compliance is None:  # jobs stored before compliance had a default: geometry only
        return problem
    options = resolve_compliance(model, problem.measurements.q, spec.compliance)
    return with_compliance(problem, options)


_VALIDATED: OrderedDict[tuple[str, ...], bool] = OrderedDict()
_VALIDATED_SIZE = 4096
_VALIDATED_LOCK = threading.Lock()


def validate(
    session: Session, spec: JobSpec, *, key: str = "", robots_dir: Path | None = None
) -> None:
    """Check that ``spec``'s problem can be built (robot, measurement sets, error model,
    identifiability), raising the core's ``CalibError``. Inputs are immutable, so a combination
    that built once is remembered (``key`` separates databases)."""
    ident = (
        key,
        str(robots_dir),
        spec.robot_id,
        spec.measurement_id,
        spec.validation_measurement_id or "",
        spec.error_model,
        json.dumps(spec.compliance, sort_keys=True),
        json.dumps(spec.error_model_options, sort_keys=True),
    )
    with _VALIDATED_LOCK:
        if ident in _VALIDATED:
            _VALIDATED.move_to_end(ident)
            return
    build(session, spec, robots_dir=robots_dir)
    with _VALIDATED_LOCK:
        _VALIDATED[ident] = True
        while len(_VALIDATED) > _VALIDATED_SIZE:
            _VALIDATED.popitem(last=False)


def run_job(
    db: Database,
    job_id: str,
    attempt: int,
    *,
    progress_interval_s: float = 0.1,
    alive: Callable[[], bool] | None = None,
    robots_dir: Path | None = None,
    handing_back: Callable[[], bool] | None = None,
) -> str:
    """Run attempt ``attempt`` of the claimed job ``job_id``; returns the final status
    (``"succeeded"``, ``"failed"``, ``"canceled"``, ``"lost"`` when the attempt no longer owns
    the job and wrote nothing, or ``"handed-back"`` when ``handing_back()`` turned true (an
    orderly stop of the service) and the job went back to the queue without counting the
    attempt). Every log line of the attempt names the job and its tenant (:mod:`kinecal.logs`,
    bound in a context of the attempt's own)."""
    return contextvars.copy_context().run(
        _attempt, db, job_id, attempt, progress_interval_s, alive, robots_dir, handing_back
    )


def _attempt(
    db: Database,
    job_id: str,
    attempt: int,
    progress_interval_s: float,
    alive: Callable[[], bool] | None,
    robots_dir: Path | None,
    handing_back: Callable[[], bool] | None,
) -> str:
    logs.bind(job_id=job_id)  # this context is the attempt's (run_job): nothing to undo
    with db.session() as session:
        row = JobRepository(session).get(job_id)
        if row is None or row.status != "running" or row.attempts != attempt:
            return "lost"
        spec = JobSpec.from_row(row)
        kind, tenant = row.kind, row.tenant
    logs.bind(tenant=tenant)
    monitor = JobMonitor(
        db,
        job_id,
        attempt,
        time_limit_s=spec.time_limit_s,
        interval_s=progress_interval_s,
        alive=alive,
        handing_back=handing_back,
    )
    t0 = time.perf_counter()
    try:
        monitor.phase("loading")
        if kind == "plan":
            return _plan(db, spec, tenant, attempt, monitor, robots_dir)
        with db.session() as session:
            problem = build(session, spec, robots_dir=robots_dir)
        result, urdf, dh, check, robust, flange = _solve_and_export(problem, spec, monitor)
    except Canceled as exc:
        return _stopped(db, spec, job_id, attempt, monitor, exc)
    except CalibError as exc:
        error: dict[str, Any] = {
            "code": exc.code,
            "message": exc.message,
            "errors": list(exc.errors),
        }
        if kind == "plan":  # the API answers a plan refused by the core with a 4xx of its code
            error["rejected"] = True
        return _finish(db, spec, attempt, "failed", error=error)
    except RobotNotFound:
        error = {
            "code": "not-found",
            "message": f"robot {spec.robot_id!r} does not exist",
            "errors": [{"loc": ["robot_id"], "msg": "unknown robot"}],
        }
        return _finish(db, spec, attempt, "failed", error=error)
    except Exception as exc:
        return _unexpected(db, spec, job_id, attempt, exc)
    document = _result_document(result, spec, robust, check, flange, job_id, attempt, t0)
    if not check["passed"]:
        error = _export_check_error(check)
        return _finish(db, spec, attempt, "failed", error=error, result=document)
    last: dict[str, Any] = {}
    if result.history:  # the final progress: the solver's last iteration and cost
        _, iteration, cost = result.history[-1]
        last = {"iteration": int(iteration), "cost": float(cost)}
    documents = {"result": document, "corrected_urdf": urdf, "corrected_dh": dh}
    return _finish(db, spec, attempt, "succeeded", **documents, **last)


def _export_check_error(check: dict[str, Any]) -> dict[str, Any]:
    """The job error of a corrected model whose exported URDF failed the reload check."""
    return {
        "code": "export-check-failed",
        "message": (
            f"the exported URDF, reloaded in Pinocchio, deviates by "
            f"{check['max_deviation_m']:.3e} m from the "
            f"identified model (tolerance {EXPORT_CHECK_TOLERANCE_M:g} m)"
        ),
    }


def _stopped(
    db: Database, spec: JobSpec, job_id: str, attempt: int, monitor: JobMonitor, exc: Canceled
) -> str:
    """The end of an attempt the monitor stopped: lost (nothing written), handed back to the
    queue, out of time (``failed``) or canceled."""
    if monitor.reason == "lost":
        # the supervisor is gone: leave the job running, a restart re-queues it
        log.warning("job %s attempt %d abandoned: %s", job_id, attempt, exc)
        return "lost"
    if monitor.reason == "handback":
        with db.session() as session:
            returned = JobRepository(session).hand_back(job_id, attempt)
        log.info("job %s attempt %d handed back to the queue: %s", job_id, attempt, returned)
        return "handed-back" if returned else "lost"
    status = "failed" if monitor.reason == "time-limit" else "canceled"
    code = "time-limit" if monitor.reason == "time-limit" else "canceled"
    # the monitor knows why it stopped the solver (the solver only knows it was stopped)
    message = monitor.message() if monitor.stop else str(exc)
    return _finish(db, spec, attempt, status, error={"code": code, "message": message})


def _unexpected(db: Database, spec: JobSpec, job_id: str, attempt: int, exc: Exception) -> str:
    """The end of an attempt that raised anything else: the runner's time limit, or an internal
    error (the traceback goes to the server log only)."""
    if type(exc).__name__ in RUNNER_TIME_LIMIT_ERRORS:
        message = f"time limit of {spec.time_limit_s:g} s exceeded ({type(exc).__name__})"
        error = {"code": "time-limit", "message": message}
        return _finish(db, spec, attempt, "failed", error=error)
    # the traceback (server paths, code) goes to the server log only; the job's error
    # names the kind of failure and where to look
    log.exception("job %s failed with an internal error", job_id)
    error = {
        "code": "internal-error",
        "message": f"internal error ({type(exc).__name__}); the details are in the server"
        f" log under job {job_id}",
    }
    return _finish(db, spec, attempt, "failed", error=error)


def _result_document(
    result: Any,
    spec: JobSpec,
    robust: Any,
    check: dict[str, Any],
    flange: Any,
    job_id: str,
    attempt: int,
    t0: float,
) -> dict[str, Any]:
    """The stored result document of a calibration job: the result's JSON with the robust
    fit, compliance, residual structure, export check, flange and the attempt's facts."""
    document = dict(result.to_json())
    if robust is not None:
        document["robust"] = robust
    if spec.compliance is not None:
        from ..calib.problem.compliant import compliance_document

        document["compliance"] = json_safe(compliance_document(result))
    from ..calib.identify.residual_structure import residual_structure

    structure = residual_structure(result)
    if structure is not None:
        document["residual_structure"] = json_safe(structure.to_json())
    document["export_check"] = check
    document["flange"] = flange
    document["job"] = {
        "id": job_id,
        "attempt": attempt,
        "worker_pid": os.getpid(),
        "pipeline_s": time.perf_counter() - t0,
    }
    return document


def _plan(
    db: Database,
    spec: JobSpec,
    tenant: str,
    attempt: int,
    monitor: JobMonitor,
    robots_dir: Path | None,
) -> str:
    """Compute the plan of a ``plan`` job and store it (plan row + job end, one transaction)."""
    from ..store import PlanRepository, PlanRow
    from ..store.repositories import document_bytes
    from .plans import compute_plan, run_interruptible

    with db.session() as session:
        model = load_robot(session, spec.robot_id, robots_dir=robots_dir)
    monitor.phase("planning")
    # the planner has no cancel callback: the time limit and a cancel stop it from outside
    document, csv_text = run_interruptible(
        lambda: compute_plan(model, spec.options), monitor.cancel
    )
    monitor.phase("storing")
    poses = document.get("poses", [])
    summary = {
        "plan_id": spec.job_id,
        "n_poses": len(poses),
        "n_reachable": sum(1 for p in poses if p.get("reachable")),
    }
    with db.session() as session:
        owned = JobRepository(session).finish(spec.job_id, attempt, "succeeded", result=summary)
        if owned:
            PlanRepository(session).add(
                PlanRow(
                    id=spec.job_id,
                    tenant=tenant,
                    robot_id=spec.robot_id,
                    options=dict(spec.options),
                    document=json_safe(document),
                    csv=csv_text,
                    size_bytes=document_bytes(document, csv_text),
                )
            )
    if not owned:
        log.warning("plan %s attempt %d lost ownership; plan dropped", spec.job_id, attempt)
        return "lost"
    log.info("plan %s attempt %d: succeeded", spec.job_id, attempt)
    return "succeeded"


def _solve_and_export(
    problem: Any, spec: JobSpec, monitor: JobMonitor
) -> tuple[Any, str, dict[str, Any] | None, dict[str, Any], dict[str, Any] | None, dict[str, Any]]:
    import numpy as np

    from ..calib.data import export
    from ..calib.identify import options_from_dict, solve

    options = options_from_dict(spec.method, spec.options)
    robust: dict[str, Any] | None = None
    fit = None
    if spec.robust:
        from ..calib.identify.robust_fit import RobustOptions, robust_fit

        fit = robust_fit(
            problem,
            RobustOptions(method=spec.method, solver_options=options, seed=spec.seed),
            progress=monitor.progress,
            cancel=monitor.cancel,
        )
        result, robust = fit.result, fit.to_json()
    else:
        result = solve(
            problem,
            spec.method,
            options,
            progress=monitor.progress,
            cancel=monitor.cancel,
            seed=spec.seed,
        )
    if spec.verdict_options:
        from ..calib.identify.verdict import VerdictOptions

        result = result.assessed(VerdictOptions.from_json(spec.verdict_options))
    if spec.residual_model:
        from ..calib.identify.residual_fit import fit_residual_model, outlier_pose_ids
        from ..calib.identify.residual_model import ResidualModelOptions
        from ..calib.option_data import from_mapping

        monitor.phase("residual-model")
        result = fit_residual_model(
            result,
            from_mapping(ResidualModelOptions, spec.residual_model),
            exclude_poses=outlier_pose_ids(fit) if spec.robust else (),
            cancel=monitor.cancel,
        )
    monitor.phase("export")
    q = np.asarray(problem.measurements.q, dtype=float)
    validation = problem.validation
    if validation is not None:
        q = np.vstack([q, np.asarray(validation.q, dtype=float)])
    out = export.export_result(result, q=q, tolerance_m=EXPORT_CHECK_TOLERANCE_M)
    dh = out.dh if spec.error_model == "dh" else None
    return result, out.urdf, dh, out.check_document(), robust, json_safe(out.flange)


def _finish(
    db: Database,
    spec: JobSpec,
    attempt: int,
    status: str,
    **fields: Any,
) -> str:
    with db.session() as session:
        owned = JobRepository(session).finish(spec.job_id, attempt, status, **fields)
    if not owned:
        log.warning("job %s attempt %d lost ownership; result dropped", spec.job_id, attempt)
        return "lost"
    log.info("job %s attempt %d: %s", spec.job_id, attempt, status)
    return status
