"""``GET /v1/health``: database, runner and job counts."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from ... import __version__
from ...store import JobRepository
from ...store.db import current_revision, head_revision
from ..deps import DatabaseDep, RunnerDep
from ..schemas import HealthPublic

router = APIRouter(prefix="/v1", tags=["health"])


@router.get(
    "/health",
    response_model=HealthPublic,
    responses={503: {"model": HealthPublic, "description": "Database or runner down."}},
)
def get_health(db: DatabaseDep, runner: RunnerDep) -> JSONResponse:
    """Liveness and readiness: the database answers and the runner has workers."""
    database: dict[str, object] = {"ok": db.ping(), "backend": db.engine.dialect.name}
    counts: dict[str, int] = {}
    if database["ok"]:
        database["revision"] = current_revision(db.engine)
        database["head"] = head_revision()
        with db.session() as session:
            counts = JobRepository(session).counts()
    runner_state = runner.health()
    ok = bool(database["ok"]) and bool(runner_state.get("ok"))
    body = HealthPublic(
        status="ok" if ok else "degraded",
        version=__version__,
        database=database,
        runner=runner_state,
        jobs={
            s: counts.get(s, 0) for s in ("queued", "running", "succeeded", "failed", "canceled")
        },
    )
    return JSONResponse(body.model_dump(mode="json"), status_code=200 if ok else 503)
