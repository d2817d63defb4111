"""Scratch databases for the tests: a PostgreSQL schema of its own per test (dropped after), or
a SQLite file, migrated. PostgreSQL is the machine's (``KINECAL_TEST_POSTGRES_URL``, default
the local server's ``test`` database)."""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from sqlalchemy import create_engine, text

from kinecal.store import Database

PG_URL = os.environ.get(
    "KINECAL_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test"
)


@contextmanager
def postgres_schemas(prefix: str, count: int = 1) -> Iterator[list[str]]:
    """``count`` new, empty PostgreSQL schemas (their database URLs), dropped afterwards."""
    schemas = [f"{prefix}_{uuid.uuid4().hex[:12]}" for _ in range(count)]
    admin = create_engine(PG_URL, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        for schema in schemas:
            conn.execute(text(f'CREATE SCHEMA "{schema}"'))
    try:
        yield [f"{PG_URL}?options=-csearch_path%3D{s}" for s in schemas]
    finally:
        with admin.connect() as conn:
            for schema in schemas:
                conn.execute(text(f'DROP SCHEMA "{schema}" CASCADE'))
        admin.dispose()


@contextmanager
def migrated_database(
    backend: str, folder: Path, prefix: str = "kinecal_test"
) -> Iterator[Database]:
    """A migrated :class:`Database` of ``backend`` (``"sqlite"``: a file in ``folder``;
    ``"postgresql"``: a schema of its own), disposed (and dropped) afterwards."""
    if backend == "sqlite":
        database = Database(f"sqlite:///{folder / 'kinecal.db'}")
        database.migrate()
        try:
            yield database
        finally:
            database.dispose()
        return
    with postgres_schemas(prefix) as (url,):
        database = Database(url)
        try:
            database.migrate()
            yield database
        finally:
            database.dispose()


def plan_lane(database_url: str) -> tuple[int, int]:
    """``(queued, running)`` plans of the plan lane of the database at ``database_url`` (a
    service's, read from outside it)."""
    from kinecal.store import JobRepository

    db = Database(database_url)
    try:
        with db.session() as session:
            return JobRepository(session).plan_lane()
    finally:
        db.dispose()


def stored_measurement(db: Database, robot_id: str = "ur5") -> str:
    """A placeholder measurement set row (one pose) for jobs that never read it; its id."""
    from kinecal.store import MeasurementRow
    from kinecal.store.repositories import new_id

    row = MeasurementRow(
        id=new_id("ms"),
        robot_id=robot_id,
        sha256="0" * 64,
        frame="base",
        n_poses=1,
        n_markers=1,
        data={"q": [[0.0] * 6]},
        warnings=[],
    )
    with db.session() as s:
        s.add(row)
    return row.id
