"""``kinecal serve [--host] [--port] [--workers]`` and ``kinecal openapi [--out FILE]``."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def register(sub: Any) -> None:
    serve = sub.add_parser(
        "serve",
        help="run the REST service (uvicorn) on the embedded default",
        description="Run the kinecal REST service. Configuration: KINECAL_* environment "
        "variables (KINECAL_DATABASE_URL, default sqlite:///./kinecal.db; KINECAL_WORKERS, "
        "default the number of cores; KINECAL_JOB_TIME_LIMIT_S; KINECAL_MAX_REQUEST_BYTES).",
    )
    serve.add_argument("--host", default=None, help="bind address (default 127.0.0.1)")
    serve.add_argument("--port", type=int, default=None, help="port (default 8000; 0 = any)")
    serve.add_argument("--workers", type=int, default=None, help="job worker processes")
    serve.add_argument("--database-url", default=None, help="SQLAlchemy URL of the database")
    serve.set_defaults(handler=run_serve)

    openapi = sub.add_parser("openapi", help="write the OpenAPI document (openapi.yaml)")
    openapi.add_argument(
        "--out",
        type=Path,
        default=None,
        help="file to write (default: ./openapi.yaml of the source tree; '-' for stdout)",
    )
    openapi.set_defaults(handler=run_openapi)


def run_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from ..api import create_app
    from ..settings import Settings

    overrides: dict[str, Any] = {}
    for key in ("host", "port", "workers", "database_url"):
        value = getattr(args, key)
        if value is not None:
            overrides[key] = value
    settings = Settings(**overrides)
    app = create_app(settings)
    uvicorn.run(
        app,
        host=settings.host,
        port=settings.port,
        log_level=settings.log_level,
        timeout_graceful_shutdown=10,
    )
    return 0


def run_openapi(args: argparse.Namespace) -> int:
    from ..api.openapi import write

    return write(args.out)
