"""The command line runs numpy's BLAS on one thread unless the user says otherwise."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from kinecal.threads import BLAS_THREAD_VARIABLES, single_threaded

PROBE = """
import json
from kinecal.cli import main
main(["robots"])
import threadpoolctl
print(json.dumps({p["internal_api"]: p["num_threads"] for p in threadpoolctl.threadpool_info()
                  if p["user_api"] == "blas"}))
"""


def _blas_threads(**env: str) -> dict[str, int]:
    clean = {k: v for k, v in os.environ.items() if k not in BLAS_THREAD_VARIABLES}
    out = subprocess.run(
        [sys.executable, "-c", PROBE],
        env={**clean, **env},
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    ).stdout
    threads: dict[str, int] = json.loads(out.strip().splitlines()[-1])
    return threads


def test_cli_pins_blas_to_one_thread_and_keeps_a_users_setting() -> None:
    pinned = _blas_threads()
    assert pinned and set(pinned.values()) == {1}, pinned
    assert set(_blas_threads(OPENBLAS_NUM_THREADS="2", MKL_NUM_THREADS="2").values()) == {2}


def test_single_threaded_only_fills_in() -> None:
    env = {"OMP_NUM_THREADS": "3"}
    single_threaded(env)
    assert env == {"OMP_NUM_THREADS": "3", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
