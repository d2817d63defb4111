"""Points against 6-DoF measurements on the same truth, poses and noise (issue: 6-DoF
measurements — more parameters identifiable from fewer poses, show the numbers).

    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_six_dof.py
    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_six_dof.py --robots ur10 --poses 6 10 --seeds 3

Per robot and orientation σ, :func:`kinecal.evaluation.six_dof.compare` on ``--seeds`` seeds
(seed s: a truth perturbed by up to 1 mm / 0.5°, random training and validation poses, one
draw of the point noise shared by the kinds): the space manipulator in its base frame (``dh``
model), other robots seen by a tracker 2 m away with unknown registration
(``joint-placement``). One marker 20/10/60 mm off the tool origin, σ = 0.01 mm per axis. Kinds:
``points`` (the orientations dropped), ``6-dof`` (the marker frame's rotation identified),
``6-dof, rotation held`` (its rotation held; see the module docstring of ``six_dof`` for where
it is held). Table cells are medians over the seeds that ``build_problem`` accepted
(``refused`` counts the others); ratios are per seed (points / 6-DoF on the same seed), then
the median.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections.abc import Sequence

from kinecal.evaluation.six_dof import KINDS, POINTS, SIX_DOF, Comparison, compare


def _median(values: Sequence[float]) -> float:
    vals = [v for v in values if math.isfinite(v)]
    return statistics.median(vals) if vals else math.nan


def _fmt(v: float, spec: str) -> str:
    return "-" if not math.isfinite(v) else format(v, spec)


def table(c: Comparison, poses: Sequence[int]) -> list[str]:
    """The Markdown table of one comparison (medians over the accepted seeds)."""
    out = [
        "| kind | poses | refused | identifiable (geometry) | cond | val mean mm | val max mm "
        "| val rms / predicted | tool rot deg | rot residual / σ_rot |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for kind in KINDS:
        for n in poses:
            rows = [r for r in c.rows if r.kind == kind and r.n_poses == n]
            if not rows:
                continue
            ok = [r for r in rows if not r.refused]
            ident = "-"
            if ok:
                total = _median([r.identifiable for r in ok])
                geometry = _median([r.identifiable_geometry for r in ok])
                ident = f"{total:g} ({geometry:g})"
            ratio = _median([r.validation_rms_mm / r.predicted_rms_mm for r in ok])
            out.append(
                f"| {kind} | {n} | {len(rows) - len(ok)}/{len(rows)} | {ident} "
                f"| {_fmt(_median([r.condition_number for r in ok]), '.0f')} "
                f"| {_fmt(_median([r.validation_mean_mm for r in ok]), '.4f')} "
                f"| {_fmt(_median([r.validation_max_mm for r in ok]), '.4f')} "
                f"| {_fmt(ratio, '.2f')} "
                f"| {_fmt(_median([r.tool_rotation_mean_deg for r in ok]), '.3f')} "
                f"| {_fmt(_median([r.rotation_residual for r in ok]), '.2f')} |"
            )
    return out


def summary(c: Comparison, poses: Sequence[int]) -> list[str]:
    """Generic counts, the parameters gained, the smallest pose counts and the median ratios."""
    out = []
    for k in c.kinds:
        mp = sorted(k.min_poses)
        out.append(
            f"- {k.kind}: {len(k.selected)} of {k.n_parameters} identifiable "
            f"({len(k.geometry)} geometry), all of them from {statistics.median(mp):g} poses "
            f"(median; {mp[0]}–{mp[-1]} over the seeds)"
            + (f"; gained over points: {', '.join(k.gained)}" if k.gained else "")
        )
    by = {(r.kind, r.n_poses, r.seed): r for r in c.rows}
    for n in poses:
        ratios = [
            p.validation_mean_mm / s.validation_mean_mm
            for (kind, m, seed), p in by.items()
            if kind == POINTS and m == n and (s := by.get((SIX_DOF, n, seed))) is not None
            if not (p.refused or s.refused)
        ]
        if ratios:
            out.append(
                f"- {n} poses: validation mean, points / 6-dof = {statistics.median(ratios):.2f} "
                f"(median of {len(ratios)} seeds; {min(ratios):.2f}–{max(ratios):.2f})"
            )
    return out


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", nargs="+", default=["space-manipulator", "ur10"])
    ap.add_argument("--poses", nargs="+", type=int, default=[5, 6, 8, 10, 15, 30])
    ap.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1")
    ap.add_argument("--sigma-mm", type=float, default=0.01, help="point σ per axis, mm")
    ap.add_argument(
        "--sigma-rot-deg",
        nargs="+",
        type=float,
        default=[0.01, 0.1],
        help="orientation σ per axis, deg (0.01 a tracker probe, 0.1 motion capture)",
    )
    ap.add_argument("--validation", type=int, default=60, help="validation poses per seed")
    a = ap.parse_args(argv)
    for robot in a.robots:
        for srot in a.sigma_rot_deg:
            t0 = time.perf_counter()
            c = compare(
                robot,
                a.poses,
                range(a.seeds),
                sigma=a.sigma_mm * 1e-3,
                sigma_rotation=math.radians(srot),
                n_validation=a.validation,
            )
            dt = time.perf_counter() - t0
            print(
                f"\n## {robot}, σ = {a.sigma_mm:g} mm, σ_rot = {srot:g}° "
                f"({a.seeds} seeds, {dt:.1f} s)\n"
            )
            print("\n".join(table(c, a.poses)))
            print()
            print("\n".join(summary(c, a.poses)))


if __name__ == "__main__":
    main()
