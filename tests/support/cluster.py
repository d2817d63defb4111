"""A real distributed kinecal: throwaway PostgreSQL database, private Redis database number, API
processes (uvicorn, ``KINECAL_RUNNER=celery``) and ``kinecal worker`` processes.

Used by ``tests/distributed`` (fixtures in its conftest) and ``bench/bench_distributed.py``.
PostgreSQL and Redis must be reachable (``KINECAL_TEST_POSTGRES_URL``, default
``postgresql://postgres@127.0.0.1:5432/test``; ``KINECAL_TEST_REDIS_URL``, default
``redis://127.0.0.1:6379``); :class:`ServersUnavailable` says which one is not.
"""

from __future__ import annotations

import contextlib
import os
import random
import signal
import socket
import subprocess
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx

from .bodies import ROBOT_ID, simulated_measurement_body
from .processes import children, cpu_seconds
from .server import (
    TERMINAL,
    create_token,
    free_port,
    kinecal_executable,
    stop_process,
    uvicorn_argv,
    wait_healthy,
    with_token,
)

__all__ = ["ROBOT_ID", "Cluster", "ServersUnavailable", "private_redis_db", "throwaway_postgres"]
POSTGRES_URL = os.environ.get(
    "KINECAL_TEST_POSTGRES_URL", "postgresql://postgres@127.0.0.1:5432/test"
)
REDIS_URL = os.environ.get("KINECAL_TEST_REDIS_URL", "redis://127.0.0.1:6379")
OWNER_KEY = "kinecal:test-owner"


class ServersUnavailable(RuntimeError):
    """PostgreSQL or Redis is not reachable."""


# --- servers ------------------------------------------------------------------------------------


@contextlib.contextmanager
def throwaway_postgres() -> Iterator[str]:
    """A fresh PostgreSQL database for this run (dropped afterwards); yields its SQLAlchemy URL."""
    import psycopg

    try:
        admin = psycopg.connect(POSTGRES_URL, autocommit=True, connect_timeout=5)
    except Exception as exc:
        raise ServersUnavailable(f"PostgreSQL at {POSTGRES_URL} is unreachable: {exc}") from exc
    name = f"kinecal_t_{uuid.uuid4().hex[:12]}"
    base, _, _ = POSTGRES_URL.rpartition("/")
    with admin:
        admin.execute(f'CREATE DATABASE "{name}"')
        try:
            yield base.replace("postgresql://", "postgresql+psycopg://", 1) + "/" + name
        finally:
            admin.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


@contextlib.contextmanager
def private_redis_db() -> Iterator[str]:
    """An empty Redis database number claimed for this run (flushed afterwards); yields its URL."""
    import redis

    try:
        probe = redis.Redis.from_url(REDIS_URL + "/0", socket_connect_timeout=5)
        databases = int(probe.config_get("databases").get("databases", 16))
    except Exception as exc:
        raise ServersUnavailable(f"Redis at {REDIS_URL} is unreachable: {exc}") from exc
    candidates = list(range(1, databases))
    random.shuffle(candidates)
    token = uuid.uuid4().hex
    for number in candidates:
        client = redis.Redis.from_url(f"{REDIS_URL}/{number}")
        if client.dbsize() == 0 and client.set(OWNER_KEY, token, nx=True):
            try:
                yield f"{REDIS_URL}/{number}"
            finally:
                client.flushdb()
                client.close()
            return
    raise ServersUnavailable(f"Redis at {REDIS_URL}: no empty database number left")


class Cluster:
    """API and worker processes sharing one database and one broker."""

    def __init__(self, workdir: Path, database_url: str, broker_url: str, **env: str) -> None:
        self.workdir = workdir
        self.port = free_port()
        # an admin token of tenant "default", carried by the URLs (HTTP Basic) and self.http
        self.token = create_token(database_url, name="test cluster")
        self.url = self.authenticated(f"http://127.0.0.1:{self.port}")
        self.env = {
            **os.environ,
            "KINECAL_RUNNER": "celery",
            "KINECAL_DATABASE_URL": database_url,
            "KINECAL_BROKER_URL": broker_url,
            "KINECAL_LOG_LEVEL": "warning",
            "KINECAL_CELERY_LEASE_S": "3",
            "KINECAL_JOB_TIME_LIMIT_S": "60",
            "KINECAL_JOB_KILL_GRACE_S": "2",
            "PYTHONUNBUFFERED": "1",
            **env,
        }
        self.api: subprocess.Popen[bytes] | None = None
        self.replicas: list[subprocess.Popen[bytes]] = []
        self.workers: dict[str, subprocess.Popen[bytes]] = {}
        self.logs: list[Path] = []
        self.http = httpx.Client(base_url=self.url, timeout=30.0)

    def _spawn(self, argv: list[str], name: str) -> subprocess.Popen[bytes]:
        path = self.workdir / f"{name}.log"
        if path not in self.logs:  # a restarted process appends to its log
            self.logs.append(path)
        log = path.open("ab")
        return subprocess.Popen(
            argv, env=self.env, stdout=log, stderr=subprocess.STDOUT, cwd=self.workdir
        )

    def _start_uvicorn(self, port: int, timeout: float) -> subprocess.Popen[bytes]:
        process = self._spawn(uvicorn_argv(port), f"api-{port}-{len(self.logs)}")
        wait_healthy(f"http://127.0.0.1:{port}", process, timeout, self.log_text)
        return process

    def start_api(self, timeout: float = 60.0) -> None:
        """Start (or restart) the primary API process on ``self.port``."""
        self.api = self._start_uvicorn(self.port, timeout)

    def start_api_and_replicas(self, count: int, timeout: float = 60.0) -> list[str]:
        """Start the primary API process and ``count`` more (other ports, same database and
        broker) side by side, their start-ups overlapping; the replicas' URLs once all are
        healthy."""
        ports = [self.port]
        while len(ports) < 1 + count:
            port = free_port()
            if port not in ports:
                ports.append(port)
        processes = [self._spawn(uvicorn_argv(p), f"api-{p}-{len(self.logs)}") for p in ports]
        self.api = processes[0]
        self.replicas.extend(processes[1:])
        for port, process in zip(ports, processes, strict=True):
            wait_healthy(f"http://127.0.0.1:{port}", process, timeout, self.log_text)
        return [self.authenticated(f"http://127.0.0.1:{port}") for port in ports[1:]]

    def authenticated(self, url: str) -> str:
        """``url`` with the cluster's token as its user info's password."""
        return with_token(url, self.token)

    def kill_api(self) -> None:
        """SIGKILL the API process (no shutdown code runs)."""
        assert self.api is not None
        self.api.send_signal(signal.SIGKILL)
        self.api.wait(timeout=10)

    def start_worker(
        self, name: str, concurrency: int = 1, loglevel: str = "info"
    ) -> subprocess.Popen[bytes]:
        argv = [
            kinecal_executable(),
            "worker",
            f"--concurrency={concurrency}",
            f"--log-level={loglevel}",
            f"--hostname={name}@{socket.gethostname()}",
        ]
        process = self._spawn(argv, f"worker-{name}")
        self.workers[name] = process
        return process

    def wait_workers(self, count: int, timeout: float = 60.0) -> None:
        """Until ``GET /v1/health`` reports ``count`` workers (each announced itself)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for name, process in self.workers.items():
                if process.poll() is not None:
                    raise RuntimeError(f"worker {name} exited early:\n{self.log_text()}")
            with contextlib.suppress(httpx.HTTPError):
                runner = self.http.get("/v1/health").json().get("runner", {})
                if int(runner.get("workers", 0)) >= count:
                    return
            time.sleep(0.2)
        raise RuntimeError(f"{count} workers not up in {timeout} s:\n{self.log_text()}")

    def pool_pids(self, name: str) -> list[int]:
        """Pids of the pool (job) processes of worker ``name``."""
        return children(self.workers[name].pid)

    def job_pids(self) -> list[int]:
        """Pids of the processes that run jobs (children of the API and of the live workers)."""
        parents = [p.pid for p in [self.api, *self.workers.values()] if p and p.poll() is None]
        return [child for parent in parents for child in children(parent)]

    def job_process_cpu_s(self) -> float:
        """CPU seconds (user + system) used so far by the processes that run jobs: the children
        of the API (local runner pool) and of every live worker (Celery pool processes)."""
        return sum(cpu_seconds(child) for child in self.job_pids())

    def kill_worker(self, name: str) -> list[int]:
        """SIGKILL the main process of worker ``name``; returns its pool pids (they die with it,
        ``PR_SET_PDEATHSIG``)."""
        process = self.workers[name]
        pool = self.pool_pids(name)
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=10)
        return pool

    def stop(self) -> None:
        processes = [*self.workers.values(), self.api, *self.replicas]
        for process in processes:  # all at once, then wait for each
            if process is not None and process.poll() is None:
                process.send_signal(signal.SIGTERM)
        for process in processes:
            stop_process(process)
        self.http.close()

    def plan_done(self, location: str, timeout: float) -> dict[str, Any]:
        """Poll the plan at ``location`` until it is no longer queued or running (its document);
        AssertionError with the cluster's log after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            plan: dict[str, Any] = self.request("GET", location).json()
            if plan["status"] not in ("queued", "running"):
                return plan
            time.sleep(0.1)
        raise AssertionError(f"plan {location} not done in {timeout} s:\n{self.log_text()}")

    def log_text(self, tail: int = 6000) -> str:
        parts = []
        for path in self.logs:
            if path.exists():
                parts.append(f"--- {path.name}\n{path.read_text(errors='replace')[-tail:]}")
        return "\n".join(parts)

    # --- REST ---------------------------------------------------------------------------------

    def request(
        self, method: str, path: str, *, retry_s: float = 60.0, **kw: Any
    ) -> httpx.Response:
        """An HTTP request, retried while the API is down (restarts)."""
        deadline = time.monotonic() + retry_s
        while True:
            try:
                return self.http.request(method, path, **kw)
            except httpx.TransportError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)

    def upload_measurements(self, n_poses: int, seed: int) -> str:
        r = self.request(
            "POST",
            f"/v1/robots/{ROBOT_ID}/measurements",
            json=simulated_measurement_body(n_poses, seed),
        )
        assert r.status_code == 201, r.text
        ident: str = r.json()["id"]
        return ident

    def submit(self, measurement_id: str, method: str = "lm", seed: int = 0) -> str:
        body = {"robot_id": ROBOT_ID, "measurement_id": measurement_id, "method": method}
        body["seed"] = seed
        r = self.request("POST", "/v1/jobs", json=body)
        assert r.status_code == 202, r.text
        ident: str = r.json()["id"]
        return ident

    def job(self, job_id: str) -> dict[str, Any]:
        r = self.request("GET", f"/v1/jobs/{job_id}")
        assert r.status_code == 200, r.text
        doc: dict[str, Any] = r.json()
        return doc

    def wait_all(self, job_ids: list[str], timeout: float) -> dict[str, dict[str, Any]]:
        """Poll until every job is terminal; the final documents."""
        deadline = time.monotonic() + timeout
        pending = set(job_ids)
        done: dict[str, dict[str, Any]] = {}
        while pending and time.monotonic() < deadline:
            for job_id in sorted(pending):
                doc = self.job(job_id)
                if doc["status"] in TERMINAL:
                    done[job_id] = doc
                    pending.discard(job_id)
            if pending:
                time.sleep(0.25)
        if pending:
            states = {j: self.job(j)["status"] for j in sorted(pending)}
            raise AssertionError(f"{len(pending)} job(s) not terminal after {timeout} s: {states}")
        return done
