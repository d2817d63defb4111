"""The app factory: ``create_app(settings) -> FastAPI``.

Configuration flows one way: ``Settings`` (from ``KINECAL_*``) -> ``create_app`` -> ``app.state``
-> dependencies. At startup the database is migrated to the newest revision and the job runner
is started (it re-queues jobs a crash left running); at shutdown the runner stops.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import AsyncIterator

from fastapi import FastAPI
from fastapi.routing import APIRoute

from .. import __version__
from ..jobs.runner import JobRunner, create_runner
from ..settings import Settings
from ..store import Database
from .errors import BodySizeLimit, install_error_handlers
from .routes import health, jobs, measurements, plans, robots

log = logging.getLogger("kinecal.api")

DESCRIPTION = """\
Kinematic calibration of serial robot arms: upload a robot (URDF or DH table), plan where to
measure, upload tracker measurements, run an asynchronous calibration job, download the
corrected URDF or DH table.

Units are explicit everywhere: request fields name their unit (`length_unit`, `angle_unit`,
`*_mm`); stored data is SI (m, rad). Errors are RFC 9457 `application/problem+json` with a
field-level `errors` list (`loc` is the path of the field, row or unit at fault).
"""


def _operation_id(route: APIRoute) -> str:
    return route.name


def create_app(settings: Settings | None = None, *, runner: JobRunner | None = None) -> FastAPI:
    """The kinecal REST service for ``settings`` (default: read ``KINECAL_*``).

    ``runner`` replaces the runner ``settings.runner`` names (tests, embedding).
    """
    settings = settings if settings is not None else Settings()
    db = Database(settings.database_url)

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        db.migrate()
        active = runner if runner is not None else create_runner(settings, db)
        app.state.runner = active
        active.start()
        log.info(
            "kinecal %s serving (database %s, runner %s)",
            __version__,
            db.engine.url.render_as_string(hide_password=True),
            active.name,
        )
        try:
            yield
        finally:
            active.stop()
            db.dispose()

    app = FastAPI(
        title="kinecal",
        version=__version__,
        summary="Kinematic calibration service for serial robot arms",
        description=DESCRIPTION,
        lifespan=lifespan,
        generate_unique_id_function=_operation_id,
    )
    app.state.settings = settings
    app.state.db = db
    app.state.runner = runner
    install_error_handlers(app)
    app.add_middleware(BodySizeLimit, limit=settings.max_request_bytes)
    for module in (health, robots, plans, measurements, jobs):
        app.include_router(module.router)
    return app
