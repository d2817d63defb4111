"""The ``JobRunner`` seam between the REST routes and whatever executes jobs.

Routes never run a job. They write the job row (``queued``) in the database, which is the source
of truth for state, progress and results, and then call :meth:`JobRunner.submit` with the id
only. A runner executes jobs in worker processes (never in the event loop) through
:func:`kinecal.jobs.pipeline.run_job`, and must

- claim a job with ``JobRepository.claim`` / ``claim_next`` (exactly one attempt owns it),
- let cancellation work through the database flag (``JobRepository.request_cancel``, which the
  route calls; :meth:`cancel` is only a hint to speed it up),
- enforce each job's ``time_limit_s``,
- re-queue jobs whose worker died (``JobRepository.requeue_running``) at :meth:`start`.

The embedded default is :class:`kinecal.jobs.local.LocalRunner`; a distributed runner (Celery on
Redis) is selected by ``KINECAL_RUNNER=celery`` and implements the same protocol, so switching
runners changes configuration only.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

if TYPE_CHECKING:
    from ..settings import Settings
    from ..store import Database


@runtime_checkable
class JobRunner(Protocol):
    """Executes queued jobs of one database."""

    #: Short name shown by ``GET /v1/health`` (``"local"``, ``"celery"``).
    name: str

    def start(self) -> None:
        """Recover after a crash (re-queue running jobs of dead workers) and start executing
        queued jobs. Called once when the service starts."""

    def submit(self, job_id: str) -> None:
        """The job row ``job_id`` was committed as ``queued``: execute it soon."""

    def cancel(self, job_id: str) -> None:
        """Cancellation of ``job_id`` was requested in the database (a hint; optional)."""

    def stop(self) -> None:
        """Stop executing; jobs left running are re-queued (now or at the next start)."""

    def health(self) -> dict[str, Any]:
        """JSON-safe state of the runner for ``GET /v1/health`` (must contain ``"ok"``)."""


#: ``KINECAL_RUNNER`` value -> ``module:factory``; the factory takes ``(settings, database)``.
RUNNERS: dict[str, str] = {
    "local": "kinecal.jobs.local:LocalRunner",
    "celery": "kinecal.jobs.celery:CeleryRunner",
}


def create_runner(settings: Settings, database: Database) -> JobRunner:
    """The runner ``settings.runner`` names, for ``database``."""
    try:
        target = RUNNERS[settings.runner]
    except KeyError:
        raise ValueError(
            f"unknown runner {settings.runner!r}; expected one of {sorted(RUNNERS)}"
        ) from None
    module_name, _, attr = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise RuntimeError(
            f"runner {settings.runner!r} is not available ({exc}); install kinecal[distributed]"
        ) from exc
    factory = getattr(module, attr)
    runner: JobRunner = factory(settings, database)
    return runner
