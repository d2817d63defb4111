"""The plan lane in the store, on SQLite and on the real PostgreSQL: ``claim_in_lanes`` never
lets more than ``plan_slots`` plans run, even when workers race; a worker that just computed a
plan takes a queued calibration job first; ``plan_lane`` and ``recent_plan_seconds`` count what
the API's admission reads."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from datetime import timedelta
from pathlib import Path

import pytest

from kinecal.store import Database, JobRepository, JobRow
from kinecal.store.models import utcnow
from kinecal.store.repositories import new_id
from tests.support.databases import migrated_database, stored_measurement


@pytest.fixture(params=["sqlite", "postgresql"])
def db(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Database]:
    with migrated_database(request.param, tmp_path, "kinecal_lane") as database:
        yield database


def _add(db: Database, kind: str, n: int, measurement: str | None = None) -> list[str]:
    ids = []
    with db.session() as s:
        for _ in range(n):
            row = JobRow(
                id=new_id("pl" if kind == "plan" else "job"),
                kind=kind,
                robot_id="ur5",
                measurement_id=measurement if kind != "plan" else None,
                method="plan" if kind == "plan" else "lm",
                error_model="",
                options={"length_unit": "mm", "angle_unit": "deg"},
                time_limit_s=60.0,
                status="queued",
                cancel_requested=False,
                attempts=0,
            )
            s.add(row)
            s.flush()
            ids.append(row.id)
    return ids


def _claim(db: Database, worker: str, slots: int, plans_first: bool = True) -> tuple | None:
    with db.session() as s:
        return JobRepository(s).claim_in_lanes(worker, plan_slots=slots, plans_first=plans_first)


def test_plans_first_within_their_slots_then_calibration(db: Database) -> None:
    ms = stored_measurement(db)
    plans = _add(db, "plan", 3)
    jobs = _add(db, "calibration", 2, ms)
    with db.session() as s:
        assert JobRepository(s).plan_lane() == (3, 0)
    first = _claim(db, "w1", slots=1)
    assert first is not None and first[0] == plans[0] and first[2] == "plan"
    # the one plan slot is taken: the next worker gets the oldest calibration job
    second = _claim(db, "w2", slots=1)
    assert second is not None and second[0] == jobs[0] and second[2] == "calibration"
    with db.session() as s:
        assert JobRepository(s).plan_lane() == (2, 1)
    # a worker that just computed a plan takes a calibration job first, plans waiting or not
    with db.session() as s:
        assert JobRepository(s).finish(plans[0], 1, "succeeded")
    third = _claim(db, "w1", slots=1, plans_first=False)
    assert third is not None and third[0] == jobs[1]
    # no calibration job left: it takes the next plan
    fourth = _claim(db, "w2", slots=1, plans_first=False)
    assert fourth is not None and fourth[0] == plans[1]
    # the slot is taken again and only plans are queued: nothing for this worker
    assert _claim(db, "w3", slots=1) is None
    with db.session() as s:
        assert JobRepository(s).plan_lane() == (1, 1)
    # two slots: the last plan runs next to the first
    fifth = _claim(db, "w3", slots=2)
    assert fifth is not None and fifth[0] == plans[2]


def test_racing_workers_never_exceed_the_plan_slots(db: Database) -> None:
    _add(db, "plan", 12)
    claimed: list[str] = []
    lock = threading.Lock()
    barrier = threading.Barrier(8)

    def worker(k: int) -> None:
        barrier.wait()
        for _ in range(3):
            got = _claim(db, f"w{k}", slots=2)
            if got is not None:
                with lock:
                    claimed.append(got[0])

    threads = [threading.Thread(target=worker, args=(k,)) for k in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(claimed) == 2, claimed
    with db.session() as s:
        assert JobRepository(s).plan_lane() == (10, 2)


def test_recent_plan_seconds_are_the_succeeded_plans(db: Database) -> None:
    done, failed = _add(db, "plan", 2)
    now = utcnow()
    with db.session() as s:
        for plan_id, status in ((done, "succeeded"), (failed, "failed")):
            row = s.get(JobRow, plan_id)
            assert row is not None
            row.status = status
            row.started_at = now - timedelta(seconds=2.5)
            row.finished_at = now
    with db.session() as s:
        seconds = JobRepository(s).recent_plan_seconds()
    assert len(seconds) == 1 and seconds[0] == pytest.approx(2.5, abs=1e-3)
