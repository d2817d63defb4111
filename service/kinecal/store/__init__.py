"""Persistence: SQLAlchemy 2 models, repositories and packaged Alembic migrations.

SQLite is the embedded default (``sqlite:///./kinecal.db``); PostgreSQL works with the same code
by URL (``postgresql+psycopg://user@host/db``). The database is the source of truth for job state,
progress and results; uploads (robots, measurement sets) are immutable and content-addressed.
"""

from .db import Database, migrate
from .models import JOB_STATUSES, TERMINAL_STATUSES, JobRow, MeasurementRow, PlanRow, RobotRow
from .repositories import (
    JobRepository,
    MeasurementRepository,
    PlanRepository,
    RobotRepository,
)

__all__ = [
    "JOB_STATUSES",
    "TERMINAL_STATUSES",
    "Database",
    "JobRepository",
    "JobRow",
    "MeasurementRepository",
    "MeasurementRow",
    "PlanRepository",
    "PlanRow",
    "RobotRepository",
    "RobotRow",
    "migrate",
]
