"""Engine, sessions and the packaged Alembic migrations.

``Database(url)`` creates the engine (SQLite tuned for several processes: WAL journal, a busy
timeout, foreign keys on) and a session factory; ``migrate(url_or_engine)`` brings the schema to
the newest revision with the migrations shipped inside the package (no ``alembic.ini`` needed).
``Database.read`` runs a short read for an async caller (the API's polling path) without a
thread hop where that is safe.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import json
import math
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.exc import OperationalError
from sqlalchemy.exc import TimeoutError as PoolTimeout
from sqlalchemy.orm import Session, sessionmaker

T = TypeVar("T")

#: SQLite busy timeout of the inline read connection, seconds: past it the read goes to a thread.
INLINE_BUSY_TIMEOUT_S = 0.05

MIGRATIONS_DIR = Path(__file__).with_name("migrations")


def json_safe(value: Any) -> Any:
    """``value`` with every non-finite float replaced by ``None`` (strict JSON, PostgreSQL)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if hasattr(value, "tolist"):  # numpy scalars and arrays
        return json_safe(value.tolist())
    return value


def _json_serializer(value: Any) -> str:
    try:  # fast path: already strict JSON
        return json.dumps(value, allow_nan=False, separators=(",", ":"))
    except (ValueError, TypeError):
        return json.dumps(json_safe(value), allow_nan=False, separators=(",", ":"))


def _is_sqlite_file(url: str) -> bool:
    parsed = make_url(url)
    return parsed.get_backend_name() == "sqlite" and (parsed.database or "") not in ("", ":memory:")


def create_db_engine(url: str, *, busy_timeout_s: float = 30.0, **pool: Any) -> Engine:
    """An engine for ``url``; SQLite files get WAL, a busy timeout (``busy_timeout_s``, seconds)
    and foreign keys. ``pool`` overrides the connection pool's arguments."""
    parsed = make_url(url)
    kwargs: dict[str, Any] = {"json_serializer": _json_serializer, "future": True}
    if parsed.get_backend_name() == "sqlite":
        database = parsed.database or ""
        if database and database != ":memory:" and not database.startswith("file:"):
            Path(database).expanduser().resolve().parent.mkdir(parents=True, exist_ok=True)
        kwargs["connect_args"] = {"check_same_thread": False, "timeout": busy_timeout_s}
        if database not in ("", ":memory:"):
            # a connection per server thread: no reconnect churn under concurrent requests
            kwargs.update(pool_size=20, max_overflow=20)
        engine = create_engine(url, **{**kwargs, **pool})
        busy_ms = int(busy_timeout_s * 1000)

        @event.listens_for(engine, "connect")
        def _sqlite_pragmas(dbapi_conn: Any, _record: Any) -> None:
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA synchronous=NORMAL")
            cur.execute("PRAGMA foreign_keys=ON")
            cur.execute(f"PRAGMA busy_timeout={busy_ms}")
            cur.close()

        return engine
    kwargs.update(pool_pre_ping=True, pool_size=10, max_overflow=20)
    return create_engine(url, **kwargs)


def _alembic_config(url: str) -> Any:
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    cfg.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    return cfg


def migrate(engine: Engine, revision: str = "head") -> None:
    """Upgrade the schema of ``engine``'s database to ``revision`` (packaged migrations)."""
    from alembic import command

    cfg = _alembic_config(engine.url.render_as_string(hide_password=False))
    with engine.begin() as connection:
        cfg.attributes["connection"] = connection
        command.upgrade(cfg, revision)


def current_revision(engine: Engine) -> str | None:
    """The Alembic revision the database is at (``None`` before the first migration)."""
    from alembic.runtime.migration import MigrationContext

    with engine.connect() as connection:
        return MigrationContext.configure(connection).get_current_revision()


@functools.cache
def head_revision() -> str | None:
    """The newest revision shipped in the package."""
    from alembic.script import ScriptDirectory

    return ScriptDirectory.from_config(_alembic_config("sqlite://")).get_current_head()


class Database:
    """An engine and a session factory for one database URL."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.engine = create_db_engine(url)
        self.sessions = sessionmaker(self.engine, expire_on_commit=False)
        # Inline reads (see ``read``): SQLite files only, on connections of their own (never
        # waiting for the main pool) that give up after a short busy timeout.
        self._inline_engine: Engine | None = None
        self._inline: sessionmaker[Session] | None = None
        if _is_sqlite_file(url):
            self._inline_engine = create_db_engine(
                url,
                busy_timeout_s=INLINE_BUSY_TIMEOUT_S,
                pool_size=2,
                max_overflow=0,
                pool_timeout=0,
            )
            self._inline = sessionmaker(self._inline_engine, expire_on_commit=False)

    @property
    def reads_inline(self) -> bool:
        """True when ``read`` runs on the caller's thread (a SQLite file)."""
        return self._inline is not None

    async def read(self, fn: Callable[[Session], T]) -> T:
        """``fn(session)``, a short read-only query, for an async caller (an event loop).

        On a SQLite file a short read is a local file access of a few hundred microseconds that
        never waits for writers (WAL), so it runs right here, on a connection reserved for such
        reads: no hand-over to a worker thread and back, which under load costs more than the
        read. If that database is busy past ``INLINE_BUSY_TIMEOUT_S`` (a checkpoint, a lock
        held), or the reserved connections are taken, the read goes to a worker thread with the
        normal busy timeout. On other databases (PostgreSQL: a network round trip) it always runs
        in a worker thread, so the event loop never waits for the database."""
        if self._inline is not None:
            try:
                with self._inline() as session, session.begin():
                    return fn(session)
            except (OperationalError, PoolTimeout):
                pass

        def in_thread() -> T:
            with self.session() as session:
                return fn(session)

        return await asyncio.to_thread(in_thread)

    def migrate(self) -> None:
        """Bring the schema to the newest revision."""
        migrate(self.engine)

    @contextlib.contextmanager
    def session(self) -> Iterator[Session]:
        """A session in one transaction: committed on success, rolled back on any error."""
        with self.sessions() as session, session.begin():
            yield session

    def ping(self) -> bool:
        """True when the database answers a trivial query."""
        from sqlalchemy import text

        try:
            with self.engine.connect() as connection:
                connection.execute(text("SELECT 1"))
        except Exception:
            return False
        return True

    def dispose(self) -> None:
        self.engine.dispose()
        if self._inline_engine is not None:
            self._inline_engine.dispose()
