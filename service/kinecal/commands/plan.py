"""``kinecal plan``: a sampling plan (joint configurations to command) for a robot."""

from __future__ import annotations

import argparse
import json
import sys

from ..calib.errors import InvalidInput
from ..calib.planning.build import (
    AXIS_CANDIDATES,
    CENTRES,
    CONFIGURATIONS,
    CRITERIA,
    POLICIES,
    ROUNDINGS,
    STRATEGIES,
    VALIDATION_STRATEGIES,
    PlanOptions,
    SamplingPlan,
    build_plan,
)
from ..calib.problem.error_model import ErrorModelOptions, default_kind
from ..calib.robot.ik import IKOptions
from ..calib.robot.model import RobotModel
from ..calib.units import length_scale
from . import flags
from .option_flags import add_option

DESCRIPTION = """\
A sampling plan: the joint configurations to command, then measure with the tracker.

  kinecal plan --robot space-manipulator --strategy fibonacci --points 45 --layers 4 \\
      --r-min 270 --r-max 850 --length-unit mm --angle-unit deg --attenuation 0.7 \\
      --validation 10 --seed 0 --out plan.csv

The output format follows the extension of --out: .csv (pose_id,<joint names>, what a robot
program reads; unreachable poses left out) or .json (everything: poses, targets, predictions,
summary). Without --out the JSON goes to stdout. A summary (reachability per layer and per
hemisphere, condition number and O1) is printed on stderr.
"""


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "plan",
        help="sampling plan: joint configurations to measure (layered Fibonacci, random, optimal)",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    flags.add_robot(p)
    p.add_argument("--strategy", choices=STRATEGIES, default="fibonacci")
    p.add_argument("--points", type=int, default=45, help="training poses N (default 45)")
    p.add_argument("--layers", type=int, default=4, help="radial layers m (default 4)")
    p.add_argument(
        "--r-min", type=float, default=None, help="inner radius in --length-unit (default 270 mm)"
    )
    p.add_argument(
        "--r-max", type=float, default=None, help="outer radius in --length-unit (default 850 mm)"
    )
    flags.add_units(
        p,
        required=True,
        length_help="unit of radii, centre, markers and positions",
        angle_help="unit of the joint values written",
    )
    p.add_argument(
        "--attenuation",
        type=float,
        default=0.7,
        help="layer attenuation α: each layer gets α times the points of the next outer one"
        " (default 0.7)",
    )
    p.add_argument("--rounding", choices=ROUNDINGS, default="paper")
    p.add_argument("--validation", type=int, default=10, help="validation poses (default 10)")
    p.add_argument(
        "--validation-strategy",
        choices=VALIDATION_STRATEGIES,
        default="random",
        help="iso-cube: the ISO 9283 test cube of --cube-centre / --cube-side, its five poses "
        "visited --validation times (the standard: 30)",
    )
    p.add_argument(
        "--cube-centre",
        default=None,
        metavar="X,Y,Z",
        help="centre of the ISO 9283 test cube (--length-unit, base frame)",
    )
    p.add_argument(
        "--cube-side",
        type=float,
        default=None,
        help="side of the ISO 9283 test cube (--length-unit)",
    )
    p.add_argument("--seed", type=int, default=0)
    _add_selection_flags(p)
    _add_model_flags(p)
    flags.add_output(p, "--out", help="plan.csv or plan.json (default: JSON on stdout)")
    p.set_defaults(handler=cmd_plan)


def _add_selection_flags(p: argparse.ArgumentParser) -> None:
    """Where the targets go (centre, axis, shell) and how poses are chosen among them."""
    p.add_argument(
        "--centre",
        default=None,
        help=f"hemisphere/shell centre: {' | '.join(CENTRES)} | x,y,z in --length-unit"
        " (default: automatic)",
    )
    p.add_argument(
        "--axis",
        default=None,
        help="hemisphere axis: "
        + " | ".join(n for n, _ in AXIS_CANDIDATES)
        + " | x,y,z (default: automatic)",
    )
    p.add_argument(
        "--unreachable",
        choices=POLICIES,
        default="nearest",
        help="policy for unreachable Fibonacci targets (default nearest)",
    )
    p.add_argument(
        "--shell",
        action="store_true",
        help="keep random/candidate poses within r-min..r-max of the centre",
    )
    p.add_argument("--candidates", type=int, default=1000, help="pool size for 'optimal'")
    p.add_argument(
        "--criterion",
        choices=CRITERIA,
        default="condition",
        help="optimal: o1 (D-optimal) or condition (D-optimal, then lower κ)",
    )
    p.add_argument(
        "--configuration",
        choices=CONFIGURATIONS,
        default="observability",
        help="fibonacci: which IK solution commands each target (default observability)",
    )


def _add_model_flags(p: argparse.ArgumentParser) -> None:
    """The error model, frame and markers of the identifiability figures, and the IK."""
    p.add_argument(
        "--error-model",
        choices=flags.ERROR_MODELS,
        default=None,
        help="error model of the identifiability figures (default: dh for DH robots)",
    )
    p.add_argument(
        "--hold-markers",
        action="store_true",
        help="identifiability with the marker offsets held (not identified)",
    )
    p.add_argument(
        "--frame",
        choices=flags.FRAMES,
        default="base",
        help="measurement frame; tracker = registration identified too",
    )
    p.add_argument(
        "--marker",
        action="append",
        default=None,
        metavar="X,Y,Z",
        help="marker offset in the tool frame, --length-unit; repeat for several "
        "(default: the tool origin)",
    )
    add_option(p, IKOptions, "restarts", flag="--ik-restarts")


def options_from_args(args: argparse.Namespace, model: RobotModel) -> PlanOptions:
    """The :class:`PlanOptions` (SI) of the command-line arguments for ``model``."""
    ls = length_scale(args.length_unit)
    r_min = flags.length(args, args.r_min, "r-min")
    r_max = flags.length(args, args.r_max, "r-max")
    centre: tuple[float, float, float] | str | None = None
    if args.centre is not None:
        centre = args.centre if args.centre in CENTRES else flags.triple(args.centre, "centre", ls)
    axis = None
    if args.axis is not None:
        named = dict(AXIS_CANDIDATES)
        axis = named[args.axis] if args.axis in named else flags.triple(args.axis, "axis")
    markers = (
        ((0.0, 0.0, 0.0),)
        if not args.marker
        else tuple(flags.triple(m, "marker", ls) for m in args.marker)
    )
    return PlanOptions(
        strategy=args.strategy,
        points=args.points,
        layers=args.layers,
        r_min=0.270 if r_min is None else r_min,
        r_max=0.850 if r_max is None else r_max,
        attenuation=args.attenuation,
        rounding=args.rounding,
        validation=args.validation,
        validation_strategy=args.validation_strategy,
        cube_centre=None
        if args.cube_centre is None
        else flags.triple(args.cube_centre, "cube-centre", ls),
        cube_side=flags.length(args, args.cube_side, "cube-side"),
        centre=centre,
        axis=axis,
        unreachable=args.unreachable,
        shell=args.shell,
        candidates=args.candidates,
        criterion=args.criterion,
        configuration=args.configuration,
        error_model=ErrorModelOptions(
            kind=args.error_model or default_kind(model),
            markers=not args.hold_markers,
        )
        if (args.error_model is not None or args.hold_markers)
        else None,
        frame=args.frame,
        markers=markers,
        seed=args.seed,
        ik=IKOptions(restarts=args.ik_restarts),
    )


def summary_lines(plan: SamplingPlan, length_unit: str) -> list[str]:
    """Human-readable summary of a plan (lengths in ``length_unit``)."""
    ls = length_scale(length_unit)
    s = plan.summary
    out = [
        f"plan for {plan.robot}: strategy {s.strategy}, {s.train} train + {s.validation} "
        f"validation poses reachable ({s.reachable} of {len(plan.poses)} planned)"
    ]
    if s.hemisphere is not None:
        cen = ", ".join(f"{v / ls:.4g}" for v in s.hemisphere.centre)
        ax = ", ".join(f"{v:.3g}" for v in s.hemisphere.axis)
        out.append(
            f"hemisphere {s.hemisphere.label} ({s.hemisphere.source}): centre ({cen}) "
            f"{length_unit}, axis ({ax})"
        )
    for h in s.survey:
        out.append(f"  {h.label:<14} {h.reachable:>4} / {h.total} targets reachable")
    for c in s.layers:
        out.append(
            f"  layer {c.layer}: r = {c.radius / ls:.4g} {length_unit}, allocated "
            f"{c.allocated}, reachable {c.reachable}, replaced {c.replaced}, "
            f"dropped {c.dropped}"
        )
    if s.identifiability is not None:
        i = s.identifiability
        out.append(
            f"identifiability ({i.error_model}, frame {i.frame}, {i.markers} marker(s)):"
            f" rank {i.rank}/{i.n_parameters}, condition number "
            f"{i.condition_number:.4g}, O1 {i.o1:.4g}"
        )
    out.extend(f"note: {n}" for n in s.notes)
    if s.unreachable:
        out.append(f"unreachable (not commanded): {', '.join(s.unreachable)}")
    return out


def cmd_plan(args: argparse.Namespace) -> int:
    if args.out is not None and args.out.suffix.lower() not in (".csv", ".json"):
        raise InvalidInput(f"--out must end in .csv or .json, got {args.out.name!r}", loc=["out"])
    model = flags.resolve_robot(args.robot)
    options = options_from_args(args, model)
    plan = build_plan(model, options)
    for line in summary_lines(plan, args.length_unit):
        print(line, file=sys.stderr)
    if args.out is None:
        json.dump(plan.to_json(args.angle_unit, args.length_unit), sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    if args.out.suffix.lower() == ".csv":
        text = plan.to_csv(args.angle_unit, length_unit=args.length_unit)
    else:
        text = json.dumps(plan.to_json(args.angle_unit, args.length_unit), indent=2) + "\n"
    args.out.write_text(text, encoding="utf-8")
    print(f"wrote {args.out}", file=sys.stderr)
    return 0
