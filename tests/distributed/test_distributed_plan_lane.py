"""The plan lane on the distributed runner: plans go to a Celery queue of their own that the
worker takes from in turn with the calibration queue, so a calibration job submitted behind a
burst of plans runs after the first of them, not after all; the admission bound is the same
as embedded (429 + ``Retry-After``), and each plan is stopped inside its pool process at its
limit (the pool process lives on)."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx

from tests.support.cluster import Cluster
from tests.support.databases import plan_lane

HEAVY = {"length_unit": "mm", "angle_unit": "deg", "points": 4180, "criterion": "condition"}


def test_plans_take_turns_with_calibration_jobs_on_celery(
    tmp_path: Path, postgres_url: str, redis_url: str
) -> None:
    cluster = Cluster(
        tmp_path,
        postgres_url,
        redis_url,
        KINECAL_PLAN_WAIT_S="0",
        KINECAL_PLAN_CONCURRENCY="1",
        KINECAL_PLAN_QUEUE="2",
        KINECAL_PLAN_TIME_LIMIT_S="3",
        # Celery's soft limit (time limit + grace) and the reaper's kill come far later
        KINECAL_JOB_KILL_GRACE_S="30",
    )
    try:
        cluster.start_api()
        cluster.start_worker("lane", concurrency=1)
        cluster.wait_workers(1)
        measurement = cluster.upload_measurements(30, seed=3)
        pool = cluster.pool_pids("lane")

        def post(_: int) -> httpx.Response:
            with httpx.Client(base_url=cluster.url, timeout=60.0) as c:
                return c.post("/v1/robots/z1/plans", json=HEAVY)

        with ThreadPoolExecutor(5) as executor:
            answers = list(executor.map(post, range(5)))
        codes = sorted(a.status_code for a in answers)
        assert codes == [202, 202, 202, 429, 429], [(a.status_code, a.text) for a in answers]
        for refused in (a for a in answers if a.status_code == 429):
            assert refused.json()["type"] == "urn:kinecal:problem:plan-lane-full"
            assert int(refused.headers["retry-after"]) >= 1
        # a calibration job behind three plans of 3 s each, on one pool process
        job = cluster.submit(measurement)
        done = cluster.wait_all([job], timeout=120)[job]
        assert done["status"] == "succeeded", done
        queued, _ = plan_lane(cluster.env["KINECAL_DATABASE_URL"])
        assert queued >= 1, "the job waited for every plan (one queue, first in first out)"
        for answer in (a for a in answers if a.status_code == 202):
            plan = cluster.plan_done(answer.headers["location"], timeout=120)
            assert plan["status"] == "failed", plan
            assert plan["error"]["code"] == "time-limit", plan
            assert "killed" not in plan["error"]["message"], plan
            assert "SoftTimeLimitExceeded" not in plan["error"]["message"], plan
        assert cluster.pool_pids("lane") == pool  # stopped inside, not killed
    finally:
        cluster.stop()
