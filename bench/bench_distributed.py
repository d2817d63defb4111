"""Distributed runner benchmark (issue 8): throughput with 1 and 2 Celery workers against the
embedded local runner, queue overhead (submit -> start), per-job cost, fleet sizing.

Real processes only: an API (uvicorn) per configuration, ``kinecal worker`` processes
(``--concurrency 1`` each), PostgreSQL (throwaway database) and Redis (private database number)
for Celery; the embedded default is SQLite with ``KINECAL_WORKERS`` local processes.

    .venv/bin/python bench/bench_distributed.py                # full run (~3-4 min on 2 cores)
    .venv/bin/python bench/bench_distributed.py --lm-jobs 20 --pso-jobs 4 --overhead-jobs 10

Prints a Markdown table and a JSON line (``--json FILE`` also writes it).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "distributed"))

from kinecal_cluster import (
    Cluster,
    private_redis_db,
    throwaway_postgres,
)

WEEK_S = 7 * 24 * 3600.0


def _t(stamp: str) -> float:
    return datetime.fromisoformat(stamp).timestamp()


def throughput(cluster: Cluster, measurement_id: str, method: str, n: int) -> dict[str, Any]:
    """Submit ``n`` jobs at once (a backlog), wait for all; jobs/s from the database timestamps
    (first created -> last finished) and the median pipeline time per job."""
    warm = [cluster.submit(measurement_id, method, seed=10_000 + i) for i in range(2)]
    cluster.wait_all(warm, timeout=600.0)
    ids = [cluster.submit(measurement_id, method, seed=i) for i in range(n)]
    docs = cluster.wait_all(ids, timeout=1800.0)
    bad = [d["status"] for d in docs.values() if d["status"] != "succeeded"]
    assert not bad, bad
    first = min(_t(d["created_at"]) for d in docs.values())
    last = max(_t(d["finished_at"]) for d in docs.values())
    pipeline = [float(d["result"]["job"]["pipeline_s"]) for d in docs.values()]
    run = [_t(d["finished_at"]) - _t(d["started_at"]) for d in docs.values()]
    return {
        "jobs": n,
        "wall_s": last - first,
        "jobs_per_s": n / (last - first),
        "pipeline_median_s": statistics.median(pipeline),
        "run_median_s": statistics.median(run),
    }


def overhead(cluster: Cluster, measurement_id: str, n: int) -> dict[str, Any]:
    """Submit one ``lm`` job at a time to idle workers: submit (row committed) -> start (claimed
    by a worker), from the database timestamps; also the client's POST -> succeeded latency."""
    gaps, latency = [], []
    for i in range(n):
        time.sleep(0.05)
        t0 = time.perf_counter()
        job_id = cluster.submit(measurement_id, "lm", seed=20_000 + i)
        while True:
            doc = cluster.job(job_id)
            if doc["status"] in ("succeeded", "failed", "canceled"):
                break
            time.sleep(0.002)
        latency.append(time.perf_counter() - t0)
        assert doc["status"] == "succeeded", doc["error"]
        gaps.append(_t(doc["started_at"]) - _t(doc["created_at"]))
    gaps.sort()
    return {
        "jobs": n,
        "submit_to_start_median_ms": 1e3 * statistics.median(gaps),
        "submit_to_start_p90_ms": 1e3 * gaps[int(0.9 * (n - 1))],
        "post_to_succeeded_median_ms": 1e3 * statistics.median(latency),
    }


def run_configuration(
    label: str, cluster: Cluster, workers: int, celery: bool, args: argparse.Namespace
) -> dict[str, Any]:
    cluster.start_api()
    if celery:
        for i in range(workers):
            cluster.start_worker(f"w{i}", concurrency=1, loglevel="warning")
        cluster.wait_workers(workers)
    measurement_id = cluster.upload_measurements(45, seed=5)
    out: dict[str, Any] = {
        "label": label,
        "workers": workers,
        "runner": cluster.env["KINECAL_RUNNER"],
    }
    out["lm"] = throughput(cluster, measurement_id, "lm", args.lm_jobs)
    out["pso-lm"] = throughput(cluster, measurement_id, "pso-lm", args.pso_jobs)
    out["overhead"] = overhead(cluster, measurement_id, args.overhead_jobs)
    print(f"  {label}: {json.dumps(out)}", flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--lm-jobs", type=int, default=40)
    parser.add_argument("--pso-jobs", type=int, default=8)
    parser.add_argument("--overhead-jobs", type=int, default=30)
    parser.add_argument("--fleet-arms", type=int, default=10_000)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    results = []
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (1, 2):
            workdir = Path(tmp) / f"local{workers}"
            workdir.mkdir()
            cluster = Cluster(
                workdir,
                f"sqlite:///{workdir / 'kinecal.db'}",
                "redis://unused",
                KINECAL_RUNNER="local",
                KINECAL_WORKERS=str(workers),
            )
            try:
                results.append(
                    run_configuration(f"local x{workers}", cluster, workers, False, args)
                )
            finally:
                cluster.stop()
        for workers in (1, 2):
            with throwaway_postgres() as pg, private_redis_db() as broker:
                workdir = Path(tmp) / f"celery{workers}"
                workdir.mkdir()
                cluster = Cluster(workdir, pg, broker)
                try:
                    results.append(
                        run_configuration(f"celery x{workers}", cluster, workers, True, args)
                    )
                finally:
                    cluster.stop()
    print_report(results, args, load_before)
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=2))
    return 0


def print_report(results: list[dict[str, Any]], args: argparse.Namespace, load: float) -> None:
    print(f"\nmachine: {os.cpu_count()} cores, load average before the run {load:.1f}\n")
    print(
        "| runner | workers | lm jobs/s | pso-lm jobs/s | lm run median (s) | "
        "pso-lm run median (s) | submit→start median (ms) | p90 (ms) | POST→succeeded (ms) |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in results:
        o = r["overhead"]
        print(
            f"| {r['runner']} | {r['workers']} | {r['lm']['jobs_per_s']:.2f} | "
            f"{r['pso-lm']['jobs_per_s']:.3f} | {r['lm']['run_median_s']:.3f} | "
            f"{r['pso-lm']['run_median_s']:.2f} | {o['submit_to_start_median_ms']:.1f} | "
            f"{o['submit_to_start_p90_ms']:.1f} | {o['post_to_succeeded_median_ms']:.0f} |"
        )
    celery1 = next(r for r in results if r["runner"] == "celery" and r["workers"] == 1)
    print("\nFleet sizing (one worker process = one core, from the 1-worker Celery run):")
    for method in ("lm", "pso-lm"):
        per_job = 1.0 / celery1[method]["jobs_per_s"]
        jobs_per_week = args.fleet_arms
        busy = jobs_per_week * per_job
        print(
            f"  {method}: {per_job:.3f} s per job -> {args.fleet_arms} arms weekly = "
            f"{busy / 3600:.2f} core-hours/week = {busy / WEEK_S:.4f} cores on average; "
            f"all in one 8-hour window: {busy / (8 * 3600):.2f} workers"
        )
    print("\nJSON:", json.dumps(results))


if __name__ == "__main__":
    sys.exit(main())
