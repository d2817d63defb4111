"""The distributed setup for real: two API processes (uvicorn, ``KINECAL_RUNNER=celery``) and
``kinecal worker`` processes on PostgreSQL and Redis. Workers are killed with SIGKILL in the
middle of jobs, an API is killed and restarted; every job must end ``succeeded`` exactly once.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Iterator
from datetime import datetime
from pathlib import Path

import httpx
import pytest
import redis
from sqlalchemy import create_engine, text

from kinecal.jobs.broker import LEASE_PREFIX
from kinecal.store import Database, JobRepository
from tests.support.cluster import ROBOT_ID, Cluster

FINISHED = re.compile(r"job (job_[0-9a-f]+) attempt (\d+): (succeeded|failed|canceled)")


@pytest.fixture
def cluster(tmp_path: Path, postgres_url: str, redis_url: str) -> Iterator[Cluster]:
    c = Cluster(tmp_path, postgres_url, redis_url)
    try:
        yield c
    finally:
        c.stop()


class Rows:
    """Direct reads of the jobs table (what the REST API does not show: the attempt's worker)."""

    def __init__(self, database_url: str) -> None:
        self.engine = create_engine(database_url)

    def running_on(self, pids: list[int]) -> dict[str, int]:
        """Running jobs whose attempt is in one of the pool processes ``pids``: {job id: pid}."""
        with self.engine.connect() as connection:
            rows = connection.execute(
                text("SELECT id, worker FROM jobs WHERE status = 'running'")
            ).all()
        out = {}
        for job_id, worker in rows:
            parts = (worker or "").split(":")
            if len(parts) == 4 and parts[2].isdigit() and int(parts[2]) in pids:
                out[job_id] = int(parts[2])
        return out

    def get(self, job_id: str) -> tuple[str, int, str | None, int | None]:
        """(status, attempts, worker, pid of the process that wrote the result)."""
        with self.engine.connect() as connection:
            status, attempts, worker, result = connection.execute(
                text("SELECT status, attempts, worker, result FROM jobs WHERE id = :id"),
                {"id": job_id},
            ).one()
        pid = result["job"]["worker_pid"] if result else None
        return str(status), int(attempts), worker, pid

    def wait_sessions_closed(self, client_ports: set[int], timeout: float = 30.0) -> None:
        """Until the server has no session left from these client TCP ports (the sessions of a
        killed process end once the server has applied what it had sent)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.engine.connect() as connection:
                ports = set(
                    connection.execute(
                        text("SELECT client_port FROM pg_stat_activity WHERE client_port > 0")
                    ).scalars()
                )
            if not ports & client_ports:
                return
            time.sleep(0.01)
        raise AssertionError(f"database sessions of ports {client_ports} still open")

    def close(self) -> None:
        self.engine.dispose()


def _state(pid: int) -> str | None:
    """The process state letter of ``/proc/<pid>/stat`` (None once it is gone)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return None


def _wait_gone(pid: int, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if _state(pid) in (None, "Z", "X"):
            return
        time.sleep(0.005)
    raise AssertionError(f"process {pid} survived SIGKILL")


def _wait_stopped(pid: int, timeout: float = 10.0) -> None:
    """Until SIGSTOP has taken effect (``kill`` returns before the target stops)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if _state(pid) in ("T", "t", None, "Z", "X"):
            return
        time.sleep(0.001)
    raise AssertionError(f"process {pid} did not stop")


def _socket_inodes(pid: int) -> set[str]:
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    return inodes


def _tcp_client_ports(pid: int) -> set[int]:
    """Local ports of the TCP sockets that process ``pid`` holds and its parent does not (its
    own database connections among them; a forked pool process also holds copies of the
    parent's sockets, which outlive it), from ``/proc/<pid>/fd`` and ``/proc/<pid>/net/tcp*``."""
    parent = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
    inodes = _socket_inodes(pid) - _socket_inodes(parent)
    ports = set()
    for table in ("tcp", "tcp6"):
        try:
            lines = Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            if fields[9] in inodes:
                ports.add(int(fields[1].rsplit(":", 1)[1], 16))
    return ports


def kill_in_the_middle_of_a_job(
    cluster: Cluster,
    rows: Rows,
    name: str,
    *,
    pool_only: bool,
    killed: list[int],
    timeout: float = 60.0,
) -> str:
    """SIGKILL worker ``name`` (its main process, or only its pool process) in the middle of a
    job and return that job's id. The appended pid is the killed pool process.

    The pool process is frozen (SIGSTOP) while it runs a job and the row is read: still
    ``running`` on that process means the job was not finished when the process stopped, except
    for a commit already sent and not yet applied by the server. So the verdict comes after the
    kill, once the server has ended every session of the killed process (a backend applies what
    its client sent before it sees the connection close): a row still unfinished by that attempt
    is a job killed in its middle. Otherwise the kill landed just after the job's end; the worker
    (or its pool) is started again and the next job is tried."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        busy = rows.running_on(cluster.pool_pids(name))
        if not busy:
            time.sleep(0.005)
            continue
        job_id, pid = next(iter(busy.items()))
        os.kill(pid, signal.SIGSTOP)
        _wait_stopped(pid)
        status, attempts, worker, _ = rows.get(job_id)
        if status != "running" or worker is None or f":{pid}:" not in worker:
            os.kill(pid, signal.SIGCONT)
            continue
        ports = _tcp_client_ports(pid)
        if pool_only:
            os.kill(pid, signal.SIGKILL)
        else:
            cluster.kill_worker(name)  # the frozen pool process follows (PR_SET_PDEATHSIG)
        _wait_gone(pid)
        rows.wait_sessions_closed(ports)
        status, attempts_after, _, result_pid = rows.get(job_id)
        if status in ("succeeded", "failed", "canceled") and result_pid == pid:
            # Its final commit was in flight: not a kill in the middle of the job.
            if not pool_only:
                cluster.start_worker(name)
            continue
        assert attempts_after >= attempts, (job_id, attempts, attempts_after)
        killed.append(pid)
        return job_id
    raise AssertionError(f"could not kill worker {name} in the middle of a job")


def test_jobs_survive_killed_workers_and_an_api_restart(
    cluster: Cluster, postgres_url: str, redis_url: str
) -> None:
    (replica_url,) = cluster.start_api_and_replicas(1)
    replica = httpx.Client(base_url=replica_url, timeout=30.0)
    measurement_ids = [cluster.upload_measurements(45, seed) for seed in range(4)]
    # A backlog first (queued in Redis, no worker yet), so that the kills below land mid-run;
    # half of it through a second API replica.
    jobs = [cluster.submit(measurement_ids[i % 4], "lm", seed=i) for i in range(0, 80, 2)]
    for i in range(1, 80, 2):
        body = {"robot_id": ROBOT_ID, "measurement_id": measurement_ids[i % 4], "method": "lm"}
        r = replica.post("/v1/jobs", json={**body, "seed": i})
        assert r.status_code == 202, r.text
        jobs.append(r.json()["id"])
    cluster.start_worker("a")
    cluster.start_worker("b")
    cluster.wait_workers(2)

    # 1. Machine loss: SIGKILL worker a's main process (its pool process dies with it).
    rows = Rows(postgres_url)
    killed: list[int] = []
    machine_victim = kill_in_the_middle_of_a_job(cluster, rows, "a", pool_only=False, killed=killed)
    # 2. Process loss: SIGKILL worker b's pool process (Celery: WorkerLostError, re-delivery).
    process_victim = kill_in_the_middle_of_a_job(cluster, rows, "b", pool_only=True, killed=killed)
    # A supervisor (systemd, compose restart policy) brings worker a back.
    cluster.start_worker("a2")

    # 3. Kill the API in the middle and restart it; clients retry, then submit more.
    cluster.kill_api()
    cluster.start_api()
    jobs += [cluster.submit(measurement_ids[i % 4], "lm", seed=i) for i in range(80, 100)]
    assert len(set(jobs)) == 100
    rows.close()

    docs = cluster.wait_all(jobs, timeout=150.0)
    # The replica saw the same jobs all along (one database).
    assert replica.get(f"/v1/jobs/{jobs[-1]}").json()["status"] == "succeeded"
    replica.close()
    statuses = Counter(doc["status"] for doc in docs.values())
    assert statuses == {"succeeded": 100}, {
        j: (d["status"], d["error"]) for j, d in docs.items() if d["status"] != "succeeded"
    }
    for job_id, doc in docs.items():
        assert doc["error"] is None
        assert doc["result"]["job"]["attempt"] == doc["attempts"], job_id
        assert doc["result"]["export_check"]["passed"] is True
        # One extra attempt per kill that landed in the middle of this job.
        expected = 1 + [machine_victim, process_victim].count(job_id)
        assert doc["attempts"] == expected, (job_id, doc["attempts"])
    # Exactly one attempt of each job wrote a terminal state (the pipeline logs each write that
    # owned the row), across every worker that ever ran.
    finishes: Counter[str] = Counter()
    for path in cluster.logs:
        for job_id, attempt, status in FINISHED.findall(path.read_text(errors="replace")):
            assert status == "succeeded"
            assert int(attempt) == docs[job_id]["attempts"]
            finishes[job_id] += 1
    assert set(finishes) == set(jobs) and set(finishes.values()) == {1}
    assert len(killed) == 2
    # Nothing stuck or lost: the database holds exactly these jobs, all finished; uploads kept.
    # (read from the database: the public health body counts no tenant's jobs)
    db = Database(cluster.env["KINECAL_DATABASE_URL"])
    with db.session() as session:
        counts = JobRepository(session).counts()
    db.dispose()
    assert counts == {"succeeded": 100}
    for measurement_id in measurement_ids:
        assert cluster.request("GET", f"/v1/measurements/{measurement_id}").status_code == 200
    # The killed attempts' leases expire; live workers hold none once idle.
    client = redis.Redis.from_url(redis_url)
    deadline = time.monotonic() + 10.0
    while list(client.scan_iter(match=LEASE_PREFIX + "*")) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not list(client.scan_iter(match=LEASE_PREFIX + "*"))
    client.close()


def test_cancel_and_time_limits_reach_jobs_on_any_worker(
    cluster: Cluster, postgres_url: str
) -> None:
    cluster.start_api()
    cluster.start_worker("a")
    cluster.start_worker("b")
    cluster.wait_workers(2)
    # The workers' health check (compose) sees both.
    ping = subprocess.run(
        [str(Path(sys.executable).with_name("kinecal")), "worker", "--ping"],
        env=cluster.env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert ping.returncode == 0 and ping.stdout.count("alive") == 2, ping.stdout + ping.stderr
    measurement_id = cluster.upload_measurements(45, seed=11)
    long_pso = {"iterations": 1_000_000, "particles": 40}

    def submit(**extra: object) -> str:
        body = {"robot_id": "space-manipulator", "measurement_id": measurement_id}
        r = cluster.request("POST", "/v1/jobs", json={**body, "method": "pso", **extra})
        assert r.status_code == 202, r.text
        job_id: str = r.json()["id"]
        return job_id

    first, second = submit(options=long_pso, seed=1), submit(options=long_pso, seed=2)
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline:
        docs = [cluster.job(first), cluster.job(second)]
        if all(d["status"] == "running" and (d["progress"]["iteration"] or 0) > 0 for d in docs):
            break
        time.sleep(0.1)
    else:
        raise AssertionError(f"long jobs did not start: {docs}")
    # One job on each worker process.
    rows = Rows(postgres_url)
    pids = {str(rows.get(j)[2]).split(":")[2] for j in (first, second)}
    rows.close()
    assert len(pids) == 2
    t0 = time.monotonic()
    for job_id in (first, second):
        assert cluster.request("POST", f"/v1/jobs/{job_id}/cancel").status_code == 202
    docs = cluster.wait_all([first, second], timeout=20.0)
    assert time.monotonic() - t0 < 5.0
    for doc in docs.values():
        assert doc["status"] == "canceled" and doc["error"]["code"] == "canceled"
        assert doc["result"] is None

    limited = submit(options=long_pso, seed=3, time_limit_s=1.5)
    doc = cluster.wait_all([limited], timeout=30.0)[limited]
    assert doc["status"] == "failed" and doc["error"]["code"] == "time-limit", doc["error"]
    started = datetime.fromisoformat(doc["started_at"])
    ran_s = (datetime.fromisoformat(doc["finished_at"]) - started).total_seconds()
    assert 1.5 <= ran_s < 1.5 + 2.0  # stopped at its limit, before the grace (2 s) ran out
    # The workers are still serving.
    lm = cluster.submit(measurement_id, "lm")
    assert cluster.wait_all([lm], timeout=30.0)[lm]["status"] == "succeeded"
