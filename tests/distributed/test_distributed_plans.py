"""Plans on the distributed runner: computed by a Celery worker (never the API process), within
the plan time limit (Celery's soft limit stops a plan that never checks in)."""

from __future__ import annotations

import time
from pathlib import Path

from tests.support.cluster import ROBOT_ID, Cluster


def test_plans_run_on_celery_workers_within_their_limit(
    tmp_path: Path, postgres_url: str, redis_url: str
) -> None:
    cluster = Cluster(
        tmp_path,
        postgres_url,
        redis_url,
        KINECAL_PLAN_WAIT_S="0",
        KINECAL_PLAN_TIME_LIMIT_S="10",
        KINECAL_JOB_KILL_GRACE_S="1",
    )
    try:
        cluster.start_api()
        cluster.start_worker("planner")
        cluster.wait_workers(1)
        small = {"length_unit": "mm", "angle_unit": "deg", "points": 12, "layers": 2}
        r = cluster.request("POST", f"/v1/robots/{ROBOT_ID}/plans", json=small)
        assert r.status_code == 202, r.text
        plan = cluster.plan_done(r.headers["location"], timeout=120)
        assert plan["status"] == "succeeded", plan
        assert len(plan["poses"]) >= 12
        heavy = {"length_unit": "mm", "angle_unit": "deg", "points": 4180, "criterion": "condition"}
        r = cluster.request("POST", "/v1/robots/z1/plans", json=heavy)
        assert r.status_code == 202, r.text
        t0 = time.monotonic()
        plan = cluster.plan_done(r.headers["location"], timeout=120)
        assert plan["status"] == "failed", plan
        assert plan["error"]["code"] == "time-limit", plan
        assert time.monotonic() - t0 < 90
    finally:
        cluster.stop()
