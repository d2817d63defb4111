"""``kinecal demo``: rerun the paper's study end to end and compare with its published numbers.

Defaults are the paper's study: ``space-manipulator`` (Table 1 nominal), Table 3 truth, the
layered Fibonacci plan (45 points, 4 layers, α = 0.7), 10 random validation poses, σ = 0.01 mm
per axis, the point at the flange origin measured in the base frame; methods ``ls``, ``lm``,
``pso``, ``pso-lm`` and the MLP compensation baseline. Every option can be overridden. Prints
the comparison, the §6 before/after statistics next to the paper's, and an explanation of the
differences; writes the figures, ``study.json`` and ``report.html`` into ``--out``. Then it
tests the paper's planning claim: the plan strategies (layered Fibonacci, random, optimal) on
the same truth and noise over ``--plan-seeds`` seeds, judged on validation poses drawn
independently of every plan (``plan-comparison.json``), and says what the numbers show.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..calib.errors import InvalidInput
from ..calib.identify import method_names
from ..calib.planning.plan import STRATEGIES
from ..evaluation import nn_baseline
from ..evaluation.study import StudyOptions, StudyResult, run_study
from ..evaluation.study_text import explanation, format_text, main_method
from . import flags

DESCRIPTION = """\
Rerun the paper's study end to end (simulated) and compare with its published numbers.

Defaults are the paper's study: space-manipulator (Table 1 nominal), Table 3 truth, the layered
Fibonacci plan (45 points, 4 layers, attenuation 0.7), 10 random validation poses, noise 0.01 mm
per axis, the point at the flange origin measured in the base frame; methods ls, lm, pso,
pso-lm and the MLP compensation baseline. Every option can be overridden; lengths and angles in
--length-unit / --angle-unit. Prints the comparison, the before/after statistics
next to the paper's, and an explanation of the differences; writes the figures, study.json and
report.html into --out.
"""


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "demo",
        help="rerun the paper's calibration study (simulated) and write figures and a report",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    d = StudyOptions()
    flags.add_units(
        p,
        required=False,
        length_help="unit of the lengths given here (needed with any of them)",
        angle_help="unit of the angles given here (needed with any of them)",
    )
    _add_robot_and_truth_flags(p, d)
    _add_plan_flags(p, d)
    _add_measurements_flags(p, d)
    _add_identification_flags(p, d)
    _add_output_flags(p)
    p.set_defaults(handler=cmd_demo)


def _add_robot_and_truth_flags(p: argparse.ArgumentParser, d: StudyOptions) -> None:
    """The ``robot and truth`` flags."""
    g = p.add_argument_group("robot and truth")
    g.add_argument("--robot", default=d.robot, help="bundled robot (default: %(default)s)")
    g.add_argument(
        "--truth",
        choices=("paper", "random"),
        default=None,
        help="'paper': Table 3 (space-manipulator only, the default there); 'random': random "
        "errors of --length-error / --angle-error (the default for other robots)",
    )
    g.add_argument(
        "--length-error",
        type=float,
        help=f"random length errors (default {d.length_error * 1e3:g} mm)",
    )
    g.add_argument(
        "--angle-error",
        type=float,
        help=f"random angle errors (default {math.degrees(d.angle_error):g} deg)",
    )


def _add_plan_flags(p: argparse.ArgumentParser, d: StudyOptions) -> None:
    """The ``plan`` flags."""
    g = p.add_argument_group("plan")
    g.add_argument("--strategy", choices=STRATEGIES, default=d.strategy)
    g.add_argument("--points", type=int, default=d.points, help="training poses (%(default)s)")
    g.add_argument("--layers", type=int, default=d.layers)
    g.add_argument(
        "--attenuation",
        type=float,
        default=d.attenuation,
        help="layer attenuation α: each layer gets α times the points of the next outer one",
    )
    g.add_argument("--r-min", type=float, default=None, help="inner radius (plan default)")
    g.add_argument("--r-max", type=float, default=None, help="outer radius (plan default)")
    g.add_argument("--validation", type=int, default=d.validation, help="validation poses")


def _add_measurements_flags(p: argparse.ArgumentParser, d: StudyOptions) -> None:
    """The ``measurements`` flags."""
    g = p.add_argument_group("measurements")
    g.add_argument("--sigma", type=float, help=f"noise σ per axis (default {d.sigma * 1e3:g} mm)")
    g.add_argument(
        "--outlier-fraction", type=float, default=d.outlier_fraction, help="fraction of outliers"
    )
    g.add_argument(
        "--outlier-size", type=float, help=f"outlier size (default {d.outlier_size * 1e3:g} mm)"
    )
    g.add_argument("--frame", choices=flags.FRAMES, default=d.frame)
    g.add_argument(
        "--marker",
        metavar="X,Y,Z",
        help="measured point in the tool frame (default: the flange origin)",
    )
    g.add_argument("--identify-markers", action="store_true", help="identify the marker offset")


def _add_identification_flags(p: argparse.ArgumentParser, d: StudyOptions) -> None:
    """The ``identification`` flags."""
    g = p.add_argument_group("identification")
    g.add_argument("--error-model", choices=flags.ERROR_MODELS, default=d.error_model)
    g.add_argument(
        "--methods", default=",".join(d.methods),
        help=f"comma-separated, from {', '.join(method_names())} (default: %(default)s)",
    )  # fmt: skip
    g.add_argument(
        "--delta", type=float, default=None,
        help="stop threshold δ of lm/pso/pso-lm (the paper: 0.5 mm; default 0 = to the noise)",
    )  # fmt: skip
    g.add_argument(
        "--option", action="append", default=[], metavar="METHOD.KEY=VALUE",
        help="a solver option, SI values (e.g. pso-lm.pso.particles=30 or lm.max_iterations=50);"
        " repeatable",
    )  # fmt: skip
    g.add_argument("--loss", choices=("linear", "huber", "soft-l1"), default=None,
                   help="robust loss of lm/pso-lm (default: linear)")  # fmt: skip
    g.add_argument("--no-nn", action="store_true", help="skip the neural-network baseline")
    g.add_argument("--nn-hidden", default="32,32", help="MLP hidden layer sizes")
    g.add_argument("--seed", type=int, default=d.seed)
    g = p.add_argument_group("plan strategies compared")
    g.add_argument(
        "--plan-seeds",
        type=int,
        default=3,
        help="compare the plan strategies (fibonacci, random, optimal) on this many seeds of "
        "the same truth and noise, with validation poses independent of every plan (default "
        "%(default)s; 0: skip)",
    )
    g.add_argument(
        "--plan-validation",
        type=int,
        default=200,
        help="independent validation poses per seed of that comparison (default %(default)s)",
    )


def _add_output_flags(p: argparse.ArgumentParser) -> None:
    """The ``output`` flags."""
    g = p.add_argument_group("output")
    flags.add_output(
        g, "--out", directory=True, default=Path("kinecal-demo"), help="output directory"
    )
    g.add_argument(
        "--figure-format", choices=("svg", "png"), default="svg", help="of the figure files"
    )
    g.add_argument("--no-report", action="store_true", help="do not write report.html")
    g.add_argument("--json", action="store_true", help="print study.json instead of the text")


def _parse_value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def options_from_args(args: argparse.Namespace) -> StudyOptions:
    """The :class:`StudyOptions` of parsed ``kinecal demo`` arguments (units converted)."""
    methods = flags.names(args.methods)
    per: dict[str, dict[str, Any]] = {m: {} for m in method_names()}
    delta = flags.length(args, args.delta, "delta")
    if delta is not None:
        for m in ("lm", "pso", "pso-lm"):
            per[m]["delta"] = delta
    if args.loss is not None:
        for m in ("lm", "pso-lm"):
            per[m]["loss"] = args.loss
    for item in args.option:
        key, sep, value = item.partition("=")
        # METHOD.KEY with KEY itself dotted for a part of pso-lm (pso-lm.pso.particles=30)
        method = max((m for m in per if key.startswith(m + ".")), key=len, default="")
        name = key[len(method) + 1 :]
        if not sep or not method or not name:
            raise InvalidInput(
                f"--option expects METHOD.KEY=VALUE with METHOD one of {method_names()}, "
                f"got {item!r}",
                loc=["option"],
            )
        per[method][name] = _parse_value(value)
    try:
        hidden = tuple(int(h) for h in str(args.nn_hidden).split(",") if h.strip())
    except ValueError:
        raise InvalidInput(
            f"--nn-hidden expects integers like 32,32, got {args.nn_hidden!r}"
        ) from None
    truth = args.truth or ("paper" if args.robot == "space-manipulator" else "random")
    given: dict[str, Any] = {
        "length_error": flags.length(args, args.length_error, "length-error"),
        "angle_error": flags.angle(args, args.angle_error, "angle-error"),
        "sigma": flags.length(args, args.sigma, "sigma"),
        "outlier_size": flags.length(args, args.outlier_size, "outlier-size"),
    }
    if args.marker is not None:
        given["marker"] = flags.triple(
            args.marker, "marker", flags.length_unit_scale(args, "marker")
        )
    return StudyOptions(
        robot=args.robot,
        truth=truth,
        strategy=args.strategy,
        points=args.points,
        layers=args.layers,
        attenuation=args.attenuation,
        r_min=flags.length(args, args.r_min, "r-min"),
        r_max=flags.length(args, args.r_max, "r-max"),
        validation=args.validation,
        outlier_fraction=args.outlier_fraction,
        frame=args.frame,
        identify_markers=bool(args.identify_markers),
        error_model=args.error_model,
        methods=methods,
        method_options={m: v for m, v in per.items() if v},
        nn=not args.no_nn,
        nn_options=nn_baseline.NNOptions(hidden_layers=hidden, seed=args.seed),
        seed=args.seed,
        **{k: v for k, v in given.items() if v is not None},
    )


def comparison_rows(study: StudyResult) -> list[dict[str, Any]]:
    """Rows for the comparison figure / report table (mm, deg, s)."""
    rows = []
    for r in study.rows:
        v = r.validation
        rows.append(
            {
                "method": r.method,
                "status": r.status if r.skipped is None else f"skipped: {r.skipped}",
                "mean_mm": None if v is None else v.mean * 1e3,
                "std_mm": None if v is None else v.std * 1e3,
                "max_mm": None if v is None else v.max * 1e3,
                "truth_mean_mm": None
                if r.validation_truth is None
                else r.validation_truth.mean * 1e3,
                "param_error": None
                if r.param_error_length is None or r.param_error_angle is None
                else (r.param_error_length * 1e3, math.degrees(r.param_error_angle)),
                "time_s": r.time_s,
            }
        )
    return rows


# ----------------------------------------------------------------------------------- outputs


def write_outputs(
    study: StudyResult, out: Path, fmt: str = "svg", report: bool = True
) -> list[Path]:
    """Write the figures, ``study.json``, the measurement CSVs and ``report.html`` into ``out``;
    returns the written paths."""
    from ..report import ReportContext, figures, render_report  # matplotlib: only when drawing

    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []

    svg: dict[str, bytes] = {}

    def put(name: str, data: bytes | str, figure_id: str | None = None) -> None:
        if figure_id is not None and fmt == "svg" and isinstance(data, bytes):
            svg[figure_id] = data
        path = out / name
        if isinstance(data, str):
            path.write_text(data, encoding="utf-8")
        else:
            path.write_bytes(data)
        written.append(path)

    plan = study.plan
    train_poses = plan.select("train")
    val_poses = plan.select("validation")
    pts = np.array([p.predicted for p in train_poses]).reshape(-1, 3)
    layers = np.array([(p.layer or 1) - 1 for p in train_poses], dtype=int)
    vpts = np.array([p.predicted for p in val_poses]).reshape(-1, 3)
    f: Any = fmt
    put(
        f"fig4-sample-points.{fmt}",
        figures.sample_points_figure(pts, layers, validation=vpts, fmt=f),
        "fig-plan",
    )
    main = main_method(study)
    if main is not None:
        res = study.results[main]
        prob = study.problem
        x0 = np.asarray(prob.x0, dtype=float)
        x = np.asarray(res.x, dtype=float)
        for key, ms, fig in (("train", study.train, "fig6-7"), ("validation", study.validation,
                                                                 "fig8")):  # fmt: skip
            before = np.nanmean(prob.predict(x0, ms.q) - np.asarray(ms.points), axis=1)
            after = np.nanmean(prob.predict(x, ms.q) - np.asarray(ms.points), axis=1)
            put(
                f"{fig}-errors-{key}.{fmt}",
                figures.axis_errors_figure(
                    before, after, title=f"{main}: position error per {key} point", fmt=f
                ),
                f"fig-errors-{key}",
            )
    rows = comparison_rows(study)
    put(f"fig3-comparison.{fmt}", figures.comparison_figure(rows, fmt=f), "fig-comparison")
    hist = {m: r.history for m, r in study.results.items() if r.history}
    put(f"convergence.{fmt}", figures.convergence_figure(hist, fmt=f), "fig-convergence")
    put("study.json", json.dumps(_clean(study.to_json()), indent=2, allow_nan=False))
    put("train.csv", study.train.to_csv(length_unit="mm", angle_unit="deg"))
    put("validation.csv", study.validation.to_csv(length_unit="mm", angle_unit="deg"))
    if report and main is not None:
        ctx = ReportContext(
            title=f"kinecal demo — {study.options.robot}, {main}",
            comparison=rows,
            histories=hist,
            notes=tuple(explanation(study)),
            svg_figures=svg,
        )
        put("report.html", render_report(study.results[main], plan=plan, context=ctx))
    return written


def _clean(v: Any) -> Any:
    """JSON-safe copy: non-finite floats become None, tuples lists, numpy scalars Python."""
    if isinstance(v, dict):
        return {str(k): _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def cmd_demo(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    options = options_from_args(args)
    comparison = _comparison_options(options, args)  # bad flags fail before the study runs
    study = run_study(options, robots_dir=flags.robots_dir())
    written = write_outputs(study, args.out, args.figure_format, report=not args.no_report)
    plans = None
    if comparison is not None:
        from ..evaluation.plan_comparison import compare_plans

        plans = compare_plans(study.nominal, comparison)
    if plans is not None:
        path = args.out / "plan-comparison.json"
        path.write_text(json.dumps(_clean(plans.to_json()), indent=2) + "\n", encoding="utf-8")
        written.append(path)
    wall = time.perf_counter() - t0
    if args.json:
        data = study.to_json()
        data["plan_comparison"] = None if plans is None else plans.to_json()
        data["wall_s"] = wall
        print(json.dumps(_clean(data), indent=2, allow_nan=False))
        return 0
    text = format_text(study, wall)
    print(text, end="")
    if plans is not None:
        print(_plan_text(plans), end="")
    print(f"wrote {len(written)} files into {args.out}/: " + ", ".join(p.name for p in written))
    return 0


def _comparison_options(o: StudyOptions, args: argparse.Namespace) -> Any:
    """Options of the plan-strategy comparison on the study's robot, truth kind, noise and error
    model (:mod:`kinecal.evaluation.plan_comparison`), or None with ``--plan-seeds 0``."""
    if args.plan_seeds == 0:
        return None
    from ..evaluation.plan_comparison import PlanComparisonOptions

    try:
        return PlanComparisonOptions(
            seeds=args.plan_seeds,
            truth="paper" if o.truth == "paper" else "random",
            points=o.points,
            layers=o.layers,
            attenuation=o.attenuation,
            r_min=o.r_min,
            r_max=o.r_max,
            validation=args.plan_validation,
            sigma=o.sigma,
            length_error=o.length_error,
            angle_error=o.angle_error,
            error_model=o.error_model,
        )
    except InvalidInput as exc:
        flag = {"seeds": "--plan-seeds", "validation": "--plan-validation"}.get(
            str(exc.errors[0]["loc"][-1]) if exc.errors else "", "option"
        )
        raise InvalidInput(f"{flag}: {exc.message}", loc=exc.errors[0]["loc"]) from None


def _plan_text(plans: Any) -> str:
    o = plans.options
    lines = [
        "",
        f"Plan strategies on the same truth and noise ({o.seeds} seeds, {o.points} training "
        f"poses, {o.validation} validation poses per seed drawn independently of every plan, "
        f"{o.method}); validation mean error / noise oracle:",
    ]
    for s in plans.summary:
        lines.append(f"  {s.strategy:<10} median {s.median:.3f}x  (range {s.low:.3f}-{s.high:.3f})")
    lines.append("  " + plans.conclusion)
    return "\n".join(lines) + "\n"
