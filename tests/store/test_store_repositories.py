"""The store on SQLite and on the real PostgreSQL (127.0.0.1:5432, database ``test``, a
throwaway schema per run): migrations, job transitions under concurrency, ownership, JSON."""

from __future__ import annotations

import asyncio
import math
import sqlite3
import threading
import uuid
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pytest
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import inspect, text
from sqlalchemy.orm import Session

from kinecal.store import (
    Database,
    JobRepository,
    JobRow,
    RobotRepository,
    RobotRow,
)
from kinecal.store.db import current_revision, head_revision
from kinecal.store.models import Base
from kinecal.store.repositories import content_sha256, new_id
from tests.support.databases import migrated_database, stored_measurement


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def db(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[Database]:
    with migrated_database(request.param, tmp_path_factory.mktemp("store")) as database:
        yield database


@pytest.fixture(scope="module")
def measurement(db: Database) -> str:
    return stored_measurement(db)


def add_jobs(db: Database, measurement: str, n: int, **fields: object) -> list[str]:
    ids = []
    with db.session() as s:
        for _ in range(n):
            row = JobRow(
                id=new_id("job"),
                robot_id="ur5",
                measurement_id=measurement,
                method="lm",
                error_model="joint-placement",
                options={},
                seed=0,
                time_limit_s=60.0,
                status="queued",
                cancel_requested=False,
                attempts=0,
                **fields,
            )
            s.add(row)
            ids.append(row.id)
    return ids


def test_migrations_match_the_models(db: Database) -> None:
    assert current_revision(db.engine) == head_revision() == "0007"
    db.migrate()  # idempotent
    with db.engine.connect() as conn:
        diffs = compare_metadata(MigrationContext.configure(conn), Base.metadata)
        assert diffs == []
        tables = set(inspect(conn).get_table_names())
    assert {"robots", "plans", "measurements", "jobs", "tokens", "alembic_version"} <= tables


def test_concurrent_claims_take_each_job_once(db: Database, measurement: str) -> None:
    ids = add_jobs(db, measurement, 30)
    claimed: list[tuple[str, str]] = []
    lock = threading.Lock()

    def worker(name: str) -> None:
        while True:
            with db.session() as s:
                got = JobRepository(s).claim_next(name)
            if got is None:
                return
            with lock:
                claimed.append((got[0], name))

    threads = [threading.Thread(target=worker, args=(f"w{i}",)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    mine = [c for c in claimed if c[0] in set(ids)]
    assert sorted(c[0] for c in mine) == sorted(ids)  # every job, exactly once
    with db.session() as s:
        rows = [JobRepository(s).get(i) for i in ids]
        assert all(r is not None and r.status == "running" and r.attempts == 1 for r in rows)


def test_only_the_owning_attempt_finishes(db: Database, measurement: str) -> None:
    (job_id,) = add_jobs(db, measurement, 1)
    with db.session() as s:
        repo = JobRepository(s)
        assert repo.claim(job_id, "a") == 1
        assert repo.claim(job_id, "b") is None  # already running
        assert repo.requeue_running(max_attempts=3, workers=["a"], reason="test") == {
            job_id: "queued"
        }
        assert repo.claim(job_id, "b") == 2
        assert not repo.finish(job_id, 1, "succeeded", result={"x": 1})  # stale attempt
        assert repo.should_stop(job_id, 1) and not repo.should_stop(job_id, 2)
        assert repo.finish(job_id, 2, "succeeded", result={"x": 2.5, "bad": math.nan})
        assert not repo.finish(job_id, 2, "failed", error={"code": "x", "message": "y"})
    with db.session() as s:
        row = JobRepository(s).get(job_id)
        assert row is not None
        assert row.status == "succeeded" and row.result == {"x": 2.5, "bad": None}
        assert row.worker is None and row.finished_at is not None
        assert row.finished_at.tzinfo is not None
        assert abs((datetime.now(UTC) - row.finished_at).total_seconds()) < 60


def test_cancel_and_progress(db: Database, measurement: str) -> None:
    queued, running, done = add_jobs(db, measurement, 3)
    with db.session() as s:
        repo = JobRepository(s)
        assert repo.claim(running, "w") == 1
        assert repo.claim(done, "w") == 1
        assert repo.finish(done, 1, "succeeded", result={})
        assert not repo.report_progress(running, 1, "lm", 3, 1.5e-6)
        assert repo.request_cancel(queued) == "canceled"
        assert repo.request_cancel(running) == "running"
        assert repo.request_cancel(done) == "succeeded"
        assert repo.request_cancel("job_unknown") is None
        assert repo.report_progress(running, 1, "lm", 4, math.inf)  # stop now
    with db.session() as s:
        repo = JobRepository(s)
        r = repo.get(running)
        assert r is not None and r.phase == "lm" and r.iteration == 4 and r.cost is None
        q = repo.get(queued)
        assert q is not None and q.started_at is None and q.finished_at is not None
        d = repo.get(done)
        assert d is not None and d.status == "succeeded" and not d.cancel_requested


def test_requeue_gives_up_after_max_attempts(db: Database, measurement: str) -> None:
    young, old = add_jobs(db, measurement, 2)
    with db.session() as s:
        repo = JobRepository(s)
        repo.claim(young, "gone")
        repo.claim(old, "gone")
    with db.session() as s:
        row = JobRepository(s).get(old)
        assert row is not None
        row.attempts = 3
    with db.session() as s:
        out = JobRepository(s).requeue_running(max_attempts=3, workers=["gone"], reason="died")
    assert out == {young: "queued", old: "failed"}
    with db.session() as s:
        row = JobRepository(s).get(old)
        assert row is not None and row.error is not None
        assert row.error["code"] == "worker-lost" and "3 attempt" in row.error["message"]


def test_list_filters_and_counts(db: Database, measurement: str) -> None:
    add_jobs(db, measurement, 2)
    with db.session() as s:
        repo = JobRepository(s)
        rows, total = repo.list(status=["queued"], robot_id="ur5", limit=1)
        assert len(rows) == 1 and total >= 2
        _, none = repo.list(robot_id="nobody")
        assert none == 0
        counts = repo.counts()
        assert counts["queued"] >= 2 and sum(counts.values()) >= total


def _tiny_robot(sha: str, **fields: Any) -> RobotRow:
    """A robot row of the content hash ``sha`` (a fresh object each call); ``fields`` override
    or add columns."""
    columns: dict[str, Any] = {
        "id": f"rb_{sha[:24]}",
        "sha256": sha,
        "name": "x",
        "source": "urdf",
        "urdf": "<robot/>",
        "dh": None,
        "base_frame": "a",
        "tool_frame": "b",
        "joint_names": [],
        "warnings": [],
    }
    return RobotRow(**{**columns, **fields})


def test_a_failed_transaction_stores_nothing(db: Database) -> None:
    sha = content_sha256({"robot": "x", "n": 1})
    row = _tiny_robot(sha)
    with pytest.raises(RuntimeError), db.session() as s:
        RobotRepository(s).add(row)
        raise RuntimeError("boom")
    with db.session() as s:
        assert RobotRepository(s).get(row.id) is None
    with db.session() as s:
        _, created = RobotRepository(s).add(row)
        assert created
    copy = _tiny_robot(sha)
    with db.session() as s:
        again, created = RobotRepository(s).add(copy)
        assert not created and again.id == row.id  # same tenant, same content: the same row


def test_content_hash_is_canonical() -> None:
    assert content_sha256({"a": 1, "b": [1.0, 2]}) == content_sha256({"b": [1.0, 2], "a": 1})
    assert content_sha256({"a": 1}) != content_sha256({"a": 2})


def test_read_for_async_callers_inline_on_sqlite_in_a_thread_elsewhere(
    db: Database, measurement: str
) -> None:
    """``Database.read`` gives what a session gives; on a SQLite file it runs on the caller's
    thread (no hand-over), on PostgreSQL in a worker thread (the event loop never waits)."""
    (job_id,) = add_jobs(db, measurement, 1)
    threads: list[int] = []

    def state(session: Session) -> Any:
        threads.append(threading.get_ident())
        return JobRepository(session).get_state(job_id)

    async def main() -> Any:
        threads.append(threading.get_ident())
        return await db.read(state)

    row = asyncio.run(main())
    assert row is not None and row.id == job_id and row.status == "queued"
    assert db.reads_inline is (db.engine.dialect.name == "sqlite")
    assert (threads[0] == threads[1]) is db.reads_inline
    assert asyncio.run(db.read(lambda s: JobRepository(s).get_state("job_missing"))) is None


def test_inline_read_goes_to_a_thread_while_sqlite_is_locked(tmp_path: Path) -> None:
    """A locked SQLite file (another process holds an exclusive lock) must not stall the event
    loop for the 30 s busy timeout: the inline read gives up after ``INLINE_BUSY_TIMEOUT_S`` and
    waits in a worker thread, while other coroutines keep running."""
    path = tmp_path / "locked.db"
    database = Database(f"sqlite:///{path}")
    database.migrate()
    database.dispose()  # no pooled connection keeps the WAL index open
    locker = sqlite3.connect(path, isolation_level=None)
    locker.execute("PRAGMA locking_mode=EXCLUSIVE")
    locker.execute("BEGIN EXCLUSIVE")
    locker.execute("DELETE FROM jobs")
    threads: list[int] = []

    def count(session: Session) -> int:
        threads.append(threading.get_ident())
        return int(session.scalar(text("SELECT count(*) FROM jobs")) or 0)

    async def main() -> tuple[int, int]:
        ticks = 0

        async def ticker() -> None:
            nonlocal ticks
            while True:
                await asyncio.sleep(0.01)
                ticks += 1

        task = asyncio.create_task(ticker())
        asyncio.get_running_loop().call_later(0.5, locker.close)  # the lock goes away
        try:
            value = await database.read(count)
        finally:
            task.cancel()
        return value, ticks

    try:
        value, ticks = asyncio.run(main())
    finally:
        locker.close()
        database.dispose()
    assert value == 0
    # The loop ran the ticker during the wait (0.5 s / 10 ms ≈ 50 ticks; a stalled loop gives 0).
    assert ticks >= 10, ticks
    # First the inline attempt on the loop's thread, then the read in a worker thread.
    assert len(threads) == 2 and threads[0] != threads[1]


def test_rows_belong_to_tenants(db: Database) -> None:
    """The same content in two tenants is two rows; a tenant's lookups never see the other's;
    tokens resolve to their tenant and role until revoked."""
    from kinecal.store import PlanRepository, PlanRow, TokenRepository, stored_bytes

    sha = content_sha256({"robot": "tenants", "n": uuid.uuid4().hex})
    tenants = [f"t{uuid.uuid4().hex[:8]}", f"u{uuid.uuid4().hex[:8]}"]
    ids = []
    for tenant in tenants:
        row = _tiny_robot(sha, id=new_id("rb"), tenant=tenant, size_bytes=8)
        with db.session() as s:
            stored, created = RobotRepository(s).add(row)
            assert created
            ids.append(stored.id)
    assert ids[0] != ids[1]
    with db.session() as s:
        repo = RobotRepository(s)
        assert repo.get(ids[0], tenants[0]) is not None
        assert repo.get(ids[0], tenants[1]) is None
        assert [r.id for r in repo.list(tenants[1])] == [ids[1]]
        plan = PlanRow(
            id=new_id("pl"),
            tenant=tenants[0],
            robot_id=ids[0],
            options={},
            document={},
            csv="",
            size_bytes=100,
        )
        PlanRepository(s).add(plan)
        assert stored_bytes(s, tenants[0]) == 108 and stored_bytes(s, tenants[1]) == 8
    with db.session() as s:
        RobotRepository(s).delete(ids[0])  # with its plans
        assert PlanRepository(s).get(plan.id) is None
        assert stored_bytes(s, tenants[0]) == 0
    with db.session() as s:
        tokens = TokenRepository(s)
        row, secret = tokens.create(tenants[1], "viewer", name="ci")
        assert secret.startswith("kc_") and secret not in (row.secret_sha256, row.id)
    with db.session() as s:
        found = TokenRepository(s).authenticate(secret)
        assert found is not None and (found.tenant, found.role) == (tenants[1], "viewer")
        assert TokenRepository(s).authenticate(secret + "x") is None
        TokenRepository(s).revoke(row.id)
    with db.session() as s:
        assert TokenRepository(s).authenticate(secret) is None
        with pytest.raises(ValueError):
            TokenRepository(s).create("Not A Tenant", "viewer")
        with pytest.raises(ValueError):
            TokenRepository(s).create(tenants[0], "root")


def test_jobs_per_tenant_references_and_retention(db: Database, measurement: str) -> None:
    """``tenant_counts``, ``using`` and ``purge_finished`` (the retention period)."""
    from datetime import timedelta

    tenant = f"r{uuid.uuid4().hex[:8]}"
    now = datetime.now(UTC)
    ids = []
    for i, (status, ended) in enumerate(
        [("queued", None), ("succeeded", 7200.0), ("failed", 10.0), ("running", None)]
    ):
        job_id = new_id("job")
        with db.session() as s:
            s.add(
                JobRow(
                    id=job_id,
                    tenant=tenant,
                    robot_id=f"robot-{tenant}",
                    measurement_id=measurement,
                    method="lm",
                    error_model="dh",
                    options={},
                    time_limit_s=60.0,
                    status=status,
                    created_at=now + timedelta(microseconds=i),
                    finished_at=None if ended is None else now - timedelta(seconds=ended),
                    updated_at=now,
                )
            )
        ids.append(job_id)
    with db.session() as s:
        repo = JobRepository(s)
        assert repo.tenant_counts(tenant) == {
            "queued": 1,
            "succeeded": 1,
            "failed": 1,
            "running": 1,
        }
        assert list(repo.using(robot_id=f"robot-{tenant}", limit=10)) == ids
        assert ids[0] in repo.using(measurement_id=measurement, limit=10_000)
        assert repo.get(ids[0], tenant) is not None and repo.get(ids[0], "nobody") is None
        assert repo.get_state(ids[0], "nobody") is None
        rows, total = repo.list(tenant=tenant)
        assert total == 4 and {r.id for r in rows} == set(ids)
    with db.session() as s:  # ended more than an hour ago: only the succeeded one
        purged = JobRepository(s).purge_finished(now - timedelta(hours=1))
    assert ids[1] in purged and not set(purged) & {ids[0], ids[2], ids[3]}
    with db.session() as s:
        assert JobRepository(s).tenant_counts(tenant) == {"queued": 1, "failed": 1, "running": 1}


def test_plans_are_claimed_before_older_calibrations(db: Database, measurement: str) -> None:
    """A plan's client is waiting for it: the worker pool takes it before queued calibrations."""
    older = add_jobs(db, measurement, 2)
    plan_id = new_id("pl")
    with db.session() as s:
        s.add(
            JobRow(
                id=plan_id,
                kind="plan",
                robot_id="ur5",
                measurement_id=None,
                method="plan",
                error_model="",
                options={"length_unit": "mm", "angle_unit": "deg"},
                time_limit_s=60.0,
                status="queued",
                cancel_requested=False,
                attempts=0,
            )
        )
    with db.session() as s:
        got = JobRepository(s).claim_next("w-plan")
    assert got == (plan_id, 1)
    with db.session() as s:
        listed, _ = JobRepository(s).list(kind="calibration", limit=1000)
        assert plan_id not in {r.id for r in listed}
        for job_id in older:  # leave the module's database as the other tests expect
            JobRepository(s).claim(job_id, "w-plan")
            JobRepository(s).finish(job_id, 1, "canceled")
        JobRepository(s).finish(plan_id, 1, "canceled")


def test_hand_back_returns_the_attempt(db: Database, measurement: str) -> None:
    (job_id,) = add_jobs(db, measurement, 1)
    with db.session() as s:
        attempt = JobRepository(s).claim(job_id, "w-hand")
    assert attempt == 1
    with db.session() as s:
        assert JobRepository(s).hand_back(job_id, 2) is False  # not the owning attempt
        assert JobRepository(s).hand_back(job_id, 1) is True
    with db.session() as s:
        row = JobRepository(s).get(job_id)
        assert row is not None
        assert (row.status, row.attempts, row.worker, row.started_at) == ("queued", 0, None, None)
        JobRepository(s).request_cancel(job_id)


def test_calibration_runs_of_a_robot_extract_the_history_fields(
    db: Database, measurement: str
) -> None:
    """``calibration_runs``: a tenant's succeeded calibrations of one robot, oldest first, with
    the result's history fields extracted by the database (never the per-pose residuals)."""
    from datetime import timedelta

    tenant = f"h{uuid.uuid4().hex[:8]}"
    robot = f"robot-{tenant}"
    now = datetime.now(UTC)
    params = [{"name": "theta1", "group": "dh", "unit": "deg", "std": 0.001, "value": 0.1}]

    def add(
        status: str, hours: float, *, who: str = tenant, on: str = robot, kind: str = "calibration"
    ) -> str:
        job_id = new_id("job")
        result = {
            "method": "lm",
            "status": "converged",
            "parameters": params,
            "statistics": {"train": {}, "validation": None},
            "verdict": {"status": "accepted", "reasons": []},
            "error_model_options": {"kind": "dh"},
            "robot_sha256": "f" * 64,
            "noise": {"sigma_mm": 0.01, "source": "given"},
            "pose_residuals": [{"pose_id": "p1", "error_mm": [0.01]}],
        }
        with db.session() as s:
            s.add(
                JobRow(
                    id=job_id,
                    tenant=who,
                    robot_id=on,
                    kind=kind,
                    measurement_id=measurement if kind == "calibration" else None,
                    method="lm",
                    error_model="dh",
                    options={},
                    time_limit_s=60.0,
                    status=status,
                    result=result if status == "succeeded" else None,
                    finished_at=now + timedelta(hours=hours),
                    updated_at=now,
                )
            )
        return job_id

    second = add("succeeded", 2)
    first = add("succeeded", 1)
    third = add("succeeded", 3)
    add("failed", 1.5)
    add("succeeded", 0.5, who="someone-else")
    add("succeeded", 0.5, on="another-robot")
    add("succeeded", 0.5, kind="plan")
    with db.session() as s:
        repo = JobRepository(s)
        rows, total = repo.calibration_runs(robot, tenant)
        assert total == 3 and [r.id for r in rows] == [first, second, third]
        row = rows[0]
        assert row.finished_at == now + timedelta(hours=1)
        assert row.parameters == params and row.method == "lm" and row.status == "converged"
        assert row.verdict == {"status": "accepted", "reasons": []}
        assert row.error_model_options == {"kind": "dh"} and row.robot_sha256 == "f" * 64
        assert row.noise["sigma_mm"] == 0.01 and row.statistics["validation"] is None
        assert not hasattr(row, "pose_residuals")
        rows, total = repo.calibration_runs(robot, tenant, limit=2)
        assert total == 3 and [r.id for r in rows] == [second, third]  # the newest two
        rows, total = repo.calibration_runs(robot, tenant, until=now + timedelta(hours=2))
        assert total == 2 and [r.id for r in rows] == [first, second]
        assert repo.calibration_runs(robot, "nobody") == ([], 0)
