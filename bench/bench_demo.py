"""Wall time of ``kinecal demo`` (issue 6 target: ≤ 30 s), as a user runs it: a fresh process.

``python bench/bench_demo.py [--runs 3] [--write]`` runs the default demo (the paper's study,
all methods and the NN baseline, figures and report) ``--runs`` times and prints the median
wall time, the demo's own per-method numbers of the last run and the per-stage times;
``--write`` replaces the ``demo`` section of ``bench/README.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
README = HERE / "README.md"
START, END = "<!-- demo:start -->", "<!-- demo:end -->"


def run_once(out: Path) -> tuple[float, float, str]:
    """(wall s, CPU s of the demo process, its stdout)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "kinecal.cli", "demo", "--out", str(out)],
        capture_output=True,
        text=True,
        check=True,
    )
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, proc.stdout


def section(walls: list[float], cpus: list[float], load: float, study: dict, cores: int) -> str:
    rows = [
        "| method | status | validation mean mm | vs truth mm | time ms |",
        "|---|---|---|---|---|",
    ]
    for r in study["rows"]:
        if r["skipped"]:
            rows.append(f"| {r['method']} | skipped: {r['skipped']} | - | - | - |")
            continue
        rows.append(
            f"| {r['method']} | {r['status']} | {r['validation']['mean_mm']:.4f} | "
            f"{r['validation_truth']['mean_mm']:.4f} | {r['time_s'] * 1e3:.1f} |"
        )
    stages = ", ".join(f"{k} {v:.2f} s" for k, v in study["timing_s"].items())
    return "\n".join(
        [
            START,
            "## `kinecal demo` (the paper's study end to end)",
            "",
            f"Command: `.venv/bin/python bench/bench_demo.py --write` ({cores}-core machine; a "
            "fresh `kinecal demo` process per run: imports, plan, simulation, ls/lm/pso/pso-lm, "
            "the MLP baseline, figures and the HTML report).",
            "",
            f"Wall time: median {statistics.median(walls):.1f} s over {len(walls)} runs "
            f"({', '.join(f'{w:.1f}' for w in walls)} s); CPU time median "
            f"{statistics.median(cpus):.1f} s; 1-min load average {load:.1f} when the runs "
            f"ended (other work on the machine inflates the wall time). Target ≤ 30 s. Study "
            f"stages of the last run: {stages}.",
            "",
            *rows,
            END,
        ]
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--write", action="store_true", help="update bench/README.md")
    args = ap.parse_args()
    walls, cpus = [], []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        for _ in range(args.runs):
            wall, cpu, _text = run_once(out)
            walls.append(wall)
            cpus.append(cpu)
            print(f"demo wall time {wall:.2f} s, CPU {cpu:.2f} s", flush=True)
        study = json.loads((out / "study.json").read_text())
    text = section(walls, cpus, os.getloadavg()[0], study, os.cpu_count() or 0)
    print(text)
    if args.write:
        old = README.read_text() if README.exists() else "# Benchmarks\n"
        if START in old and END in old:
            new = old[: old.index(START)] + text + old[old.index(END) + len(END) :]
        else:
            new = old.rstrip("\n") + "\n\n" + text + "\n"
        README.write_text(new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
