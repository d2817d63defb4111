"""The plan lane against a real server (2 workers, 1 plan slot, 2 places in the plan queue):

- a burst of 8 plan requests that each run to the time limit: exactly the lane's capacity (3)
  is accepted (202 + ``Location``), the other 5 answer 429 problem+json with ``Retry-After``
  and store nothing;
- while the lane is full, a calibration job is submitted and succeeds (the other worker is the
  calibration lane's), and GETs are answered;
- every accepted plan is stopped at its time limit inside its worker (``failed`` /
  ``time-limit``): the kill grace is far longer than the test waits, and the worker processes
  are the same ones at the end (no worker was killed);
- once the lane has drained, a plan request is accepted again and its plan computed.
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import httpx
import pytest

from kinecal.store import Database
from tests.support.bodies import ROBOT_ID, simulated_measurement_body
from tests.support.databases import plan_lane
from tests.support.server import Server, wait_terminal

HEAVY = {"length_unit": "mm", "angle_unit": "deg", "points": 4180, "criterion": "condition"}
SMALL = {"length_unit": "mm", "angle_unit": "deg", "points": 12, "layers": 2, "validation": 2}
ENV = {
    "KINECAL_PLAN_WAIT_S": "0",
    "KINECAL_PLAN_CONCURRENCY": "1",
    "KINECAL_PLAN_QUEUE": "2",
    "KINECAL_PLAN_TIME_LIMIT_S": "3",
    # a worker kill would come long after this test gave up: only the stop inside the worker
    # can end the plans in time
    "KINECAL_JOB_KILL_GRACE_S": "600",
}


def _until_done(client: httpx.Client, location: str, timeout: float) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        plan: dict[str, Any] = client.get(location).json()
        if plan["status"] not in ("queued", "running"):
            return plan
        time.sleep(0.1)
    raise AssertionError(f"plan {location} still {plan['status']} after {timeout} s")


def test_the_plan_lane_is_bounded_and_leaves_calibration_alone(tmp_path: Path) -> None:
    with Server(tmp_path / "kinecal.db", workers=2, env=ENV) as server:
        client = server.client(timeout=60.0)
        workers = sorted(server.worker_pids())
        assert len(workers) == 2
        body = simulated_measurement_body(30, 1)
        r = client.post(f"/v1/robots/{ROBOT_ID}/measurements", json=body)
        assert r.status_code == 201, r.text
        measurement = r.json()["id"]

        def post(_: int) -> httpx.Response:
            with server.client(timeout=60.0) as c:
                return c.post("/v1/robots/z1/plans", json=HEAVY)

        with ThreadPoolExecutor(8) as pool:
            answers = list(pool.map(post, range(8)))
        codes = sorted(a.status_code for a in answers)
        assert codes == [202] * 3 + [429] * 5, [(a.status_code, a.text[:200]) for a in answers]
        accepted = [a for a in answers if a.status_code == 202]
        for refused in (a for a in answers if a.status_code == 429):
            assert refused.headers["content-type"].startswith("application/problem+json")
            problem = refused.json()
            assert problem["type"] == "urn:kinecal:problem:plan-lane-full", problem
            assert problem["status"] == 429
            assert "KINECAL_PLAN_QUEUE" in problem["detail"]
            assert int(refused.headers["retry-after"]) >= 1
            assert "location" not in refused.headers
        assert sum(plan_lane(server.database_url)) == 3  # nothing stored for the refused ones

        # the calibration lane keeps going while the plan lane is full
        r = client.post(
            "/v1/jobs", json={"robot_id": ROBOT_ID, "measurement_id": measurement, "method": "lm"}
        )
        assert r.status_code == 202, r.text
        job = wait_terminal(client, r.json()["id"], timeout=120)
        assert job["status"] == "succeeded", job
        queued, running = plan_lane(server.database_url)
        assert queued + running >= 1, "the plans drained before the calibration job ended"
        assert client.get("/v1/health/ready").status_code == 200
        assert client.get(f"/v1/jobs/{job['id']}").status_code == 200
        first = client.get(accepted[0].headers["location"])
        assert first.status_code == 200
        assert first.json()["status"] in ("queued", "running", "failed")

        # each plan is stopped at its limit inside its worker; no worker was killed
        for answer in accepted:
            plan = _until_done(client, answer.headers["location"], timeout=120)
            assert plan["status"] == "failed", plan
            assert plan["error"]["code"] == "time-limit", plan
            assert "worker killed" not in plan["error"]["message"], plan
            assert plan["poses"] == []
        assert sorted(server.worker_pids()) == workers
        assert client.get("/v1/health").json()["runner"]["restarts"] == 0
        assert plan_lane(server.database_url) == (0, 0)

        # the lane has room again
        r = client.post(f"/v1/robots/{ROBOT_ID}/plans", json=SMALL)
        assert r.status_code in (201, 202), r.text
        plan = _until_done(client, r.headers["location"], timeout=120)
        assert plan["status"] == "succeeded", plan
        assert len(plan["poses"]) >= 12


def test_a_plan_that_succeeds_between_the_two_reads_is_the_plan(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The plan row and the job's end commit together; a reader that looked for the plan row
    just before that commit and at the job just after it answers the plan, never a
    ``succeeded`` plan without poses."""
    from kinecal.api.routes import plans as route
    from kinecal.store import JobRow, PlanRepository, PlanRow

    db = Database(f"sqlite:///{tmp_path / 'kinecal.db'}")
    db.migrate()
    with db.session() as s:
        s.add(
            JobRow(
                id="pl_1",
                kind="plan",
                robot_id="ur5",
                measurement_id=None,
                method="plan",
                error_model="",
                options={},
                time_limit_s=60.0,
                status="succeeded",
                cancel_requested=False,
                attempts=1,
            )
        )
        s.add(PlanRow(id="pl_1", robot_id="ur5", options={}, document={"poses": []}, csv=""))
    real = PlanRepository.get
    calls: list[int] = []

    def late(self: PlanRepository, plan_id: str, tenant: str | None = None) -> PlanRow | None:
        calls.append(1)
        return None if len(calls) == 1 else real(self, plan_id, tenant)

    monkeypatch.setattr(PlanRepository, "get", late)
    with db.session() as s:
        state = route._plan_state(s, "pl_1", "default")
    assert state is not None and state[0] == "plan" and len(calls) == 2
    db.dispose()
