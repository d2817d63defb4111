"""``kinecal simulate``: measurement CSVs of a perturbed "true" robot, for trying kinecal out,
tests and benches.

Every length and angle on the command line is in ``--length-unit`` / ``--angle-unit``, the units
of the CSVs written; none is guessed. With ``--orientation-sigma`` every marker also reports the
orientation of its frame (a 6-DoF probe): the CSVs get the quaternion columns ``qw, qx, qy, qz``
and ``sigma_rot_deg`` (always degrees, as ``sigma_mm`` is always mm).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..calib.data.orientation import rpy_matrices
from ..calib.errors import InvalidInput
from ..calib.problem.compliance import deflections
from ..evaluation import simulate as sim
from . import flags

#: Defaults (SI): noise σ per axis 0.01 mm, length errors 1 mm, angle errors 0.5°, outliers
#: 1 mm, the tracker 2 m from the base and turned 35° about z.
SIGMA = 0.01 * 1e-3
LENGTH_ERROR = 1.0 * 1e-3
ANGLE_ERROR = math.radians(0.5)
OUTLIER_SIZE = 1.0 * 1e-3
TRACKER = (2.0, 0.0, 0.0, math.radians(35.0))


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    s = sub.add_parser(
        "simulate",
        help="write measurement CSVs of a perturbed robot",
        description="Perturb a robot, sample reachable random poses, simulate noisy tracker "
        "measurements and write them as CSV (plus the truth as JSON). Lengths and angles given "
        "here are in --length-unit / --angle-unit, the units of the CSVs.",
    )
    flags.add_robot(s)
    s.add_argument(
        "--plan",
        type=Path,
        help="measure exactly these poses (a plan CSV: pose_id + one column per joint, in"
        " --angle-unit), ids kept; replaces --points / --validation (the plan's V poses go to"
        " --validation-out when given)",
    )
    s.add_argument("--points", type=int, default=45, help="training poses (default 45)")
    s.add_argument("--validation", type=int, default=0, help="held-out poses (default 0)")
    flags.add_units(
        s,
        required=True,
        length_help="unit of the points written and of the lengths given here",
        angle_help="unit of the joint columns written and of the angles given here",
    )
    s.add_argument("--frame", choices=flags.FRAMES, default="base")
    s.add_argument(
        "--error-model",
        choices=flags.ERROR_MODELS,
        help="how the truth is perturbed (default: dh for DH robots, else joint-placement)",
    )
    s.add_argument("--sigma", type=float, help="per-axis noise σ (default 0.01 mm)")
    s.add_argument("--length-error", type=float, help="size of the length errors (default 1 mm)")
    s.add_argument("--angle-error", type=float, help="size of the angle errors (default 0.5°)")
    s.add_argument(
        "--marker",
        action="append",
        default=[],
        metavar="X,Y,Z",
        help="marker in the tool frame (repeatable; default one at the tool origin)",
    )
    _add_orientation_flags(s)
    s.add_argument(
        "--tracker",
        metavar="X,Y,Z,RZ",
        help="T_tracker_base for --frame tracker: the base origin in the tracker frame and the "
        "rotation about z (default 2000,0,0,35 in mm and deg)",
    )
    s.add_argument(
        "--outlier-fraction",
        type=float,
        default=0.0,
        help="fraction of training points made gross outliers (default 0)",
    )
    s.add_argument("--outlier-size", type=float, help="outlier size (default 1 mm)")
    s.add_argument(
        "--compliance",
        action="append",
        default=[],
        metavar="JOINT=C",
        help="the true arm's joint JOINT bends by -C x gravity torque, C in rad/(N*m) (m/N if"
        " prismatic), e.g. joint_2=2e-4 (repeatable; the CSV keeps the commanded joints)",
    )
    flags.add_load_flags(s)
    s.add_argument("--seed", type=int, default=0)
    flags.add_output(s, "--out", required=True, help="training CSV")
    flags.add_output(s, "--validation-out", help="held-out CSV")
    flags.add_output(s, "--truth-out", help="the perturbed truth as JSON")
    s.set_defaults(handler=cmd_simulate)


def _add_orientation_flags(s: argparse.ArgumentParser) -> None:
    """``--orientation-sigma`` and ``--marker-rotation`` (6-DoF readings)."""
    s.add_argument(
        "--orientation-sigma",
        type=float,
        metavar="S",
        help="6-DoF readings: every marker also reports its frame's orientation, with per-axis "
        "noise σ S in --angle-unit (written as qw,qx,qy,qz and sigma_rot_deg; default: points "
        "only)",
    )
    s.add_argument(
        "--marker-rotation",
        action="append",
        default=[],
        metavar="ROLL,PITCH,YAW",
        help="with --orientation-sigma: the marker frame's rotation in the tool frame, "
        "roll-pitch-yaw (URDF convention) in --angle-unit (one per --marker, in their order; "
        "default identity)",
    )


def _true_compliances(items: list[str]) -> tuple[list[str], list[float]]:
    """``JOINT=C`` items of ``--compliance`` as (joints, C in SI)."""
    joints, values = [], []
    for item in items:
        name, _, text = item.partition("=")
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not name or not math.isfinite(value):
            raise InvalidInput(
                f"--compliance must be JOINT=C (C in rad/(N*m), m/N if prismatic), got {item!r}",
                loc=["compliance"],
            )
        joints.append(name)
        values.append(value)
    return joints, values


def _tracker_pose(args: argparse.Namespace) -> np.ndarray:
    """``T_tracker_base`` of ``--tracker`` (identity in the base frame)."""
    T = np.eye(4)
    if args.frame != "tracker":
        return T
    if args.tracker is None:
        x, y, z, rz = TRACKER
    else:
        x, y, z, rz = flags.numbers(args.tracker, "tracker", count=4)
        ls = flags.length_unit_scale(args, "tracker")
        x, y, z = x * ls, y * ls, z * ls
        rz *= flags.angle_unit_scale(args, "tracker")
    c, s_ = math.cos(rz), math.sin(rz)
    T[:3, :3] = [[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = [x, y, z]
    return T


def _nonnegative(flag: str, value: float | None, default: float) -> float:
    if value is None:
        return default
    if not value >= 0:
        raise InvalidInput(f"--{flag} must be >= 0", loc=[flag.replace("-", "_")])
    return value


def _planned(args: argparse.Namespace, model: Any) -> tuple[np.ndarray, list[str], int]:
    """The poses of ``--plan`` (pose_id + one column per joint, in --angle-unit / --length-unit):
    q (m, n) SI, the pose ids, and how many are training poses. With ``--validation-out`` the
    plan's validation poses (ids starting with ``V``, as kinecal plans name them) go there, after
    the training ones; without, every pose is a training pose."""
    from ..calib.data.readers.joint_log import JointLogColumns, read_joint_log

    prismatic = tuple(j.name for j in model.joints if j.kind == "prismatic")
    log = read_joint_log(
        flags.read_text(args.plan, "plan"),
        joint_names=model.joint_names,
        angle_unit=args.angle_unit,
        length_unit=args.length_unit,
        columns=JointLogColumns(prismatic=prismatic),
        source="plan",
    )
    ids = list(log.pose_ids) if log.pose_ids else [str(i + 1) for i in range(log.q.shape[0])]
    q = np.asarray(log.q, dtype=float)
    if args.validation_out is None:
        return q, ids, len(ids)
    train = [i for i, p in enumerate(ids) if not p.startswith("V")]
    val = [i for i, p in enumerate(ids) if p.startswith("V")]
    if not train:
        raise InvalidInput("the plan has no training poses (ids not starting with V)", loc=["plan"])
    order = train + val
    return q[order], [ids[i] for i in order], len(train)


def _magnitudes(args: argparse.Namespace) -> tuple[float, float, float, float]:
    """The checked ``(sigma m, length error m, angle error rad, outlier size m)`` of the flags
    (their defaults when not given)."""
    sigma = _nonnegative("sigma", flags.length(args, args.sigma, "sigma"), SIGMA)
    length_error = _nonnegative(
        "length-error", flags.length(args, args.length_error, "length-error"), LENGTH_ERROR
    )
    angle_error = _nonnegative(
        "angle-error", flags.angle(args, args.angle_error, "angle-error"), ANGLE_ERROR
    )
    outlier_size = _nonnegative(
        "outlier-size", flags.length(args, args.outlier_size, "outlier-size"), OUTLIER_SIZE
    )
    return sigma, length_error, angle_error, outlier_size


def _markers(args: argparse.Namespace) -> Any:
    """(k, 3) marker offsets in the tool frame, m (default one at the tool origin)."""
    ls = flags.length_unit_scale(args, "marker")
    if not args.marker:
        return np.zeros((1, 3))
    return np.array([flags.triple(t, "marker", ls) for t in args.marker])


def _orientations(args: argparse.Namespace, k: int) -> dict[str, Any]:
    """The simulation's orientation arguments (rad) of ``--orientation-sigma`` and
    ``--marker-rotation`` (in --angle-unit); none for points only."""
    sigma = flags.angle(args, args.orientation_sigma, "orientation-sigma")
    if sigma is None:
        if args.marker_rotation:
            raise InvalidInput(
                "--marker-rotation needs --orientation-sigma (6-DoF readings)",
                loc=["marker_rotation"],
            )
        return {}
    out: dict[str, Any] = {"orientation_sigma": _nonnegative("orientation-sigma", sigma, 0.0)}
    rotations = args.marker_rotation
    if rotations:
        if len(rotations) != k:
            raise InvalidInput(
                f"--marker-rotation is given {len(rotations)} time(s) for {k} marker(s): one per "
                "marker, in the order of --marker",
                loc=["marker_rotation"],
            )
        scale = flags.angle_unit_scale(args, "marker-rotation")
        out["marker_rotations"] = rpy_matrices(
            np.array([flags.triple(t, "marker-rotation", scale) for t in rotations])
        )
    return out


def _orientation_truth(args: argparse.Namespace) -> dict[str, Any]:
    """The 6-DoF part of ``--truth-out`` (degrees), nothing for points only."""
    if args.orientation_sigma is None:
        return {}
    scale = math.degrees(flags.angle_unit_scale(args, "orientation-sigma"))
    return {
        "orientation_sigma_deg": args.orientation_sigma * scale,
        "marker_rotations_rpy_deg": [
            list(flags.triple(t, "marker-rotation", scale)) for t in args.marker_rotation
        ],
    }


def _truth_document(
    args: argparse.Namespace,
    model: Any,
    truth: Any,
    magnitudes: tuple[float, float, float],
    T: Any,
    markers: Any,
    outlier_ids: list[str],
    compliance: Any,
    joints: Any,
    values: Any,
) -> dict[str, Any]:
    """What ``--truth-out`` writes: the simulated truth (mm, degrees; the URDF and DH table of
    the perturbed robot), the registration, markers, outlier poses and compliances."""
    sigma, length_error, angle_error = magnitudes
    doc: dict[str, Any] = {
        "robot": model.name,
        "seed": args.seed,
        "sigma_mm": sigma * 1e3,
        "length_error_mm": length_error * 1e3,
        "angle_error_deg": math.degrees(angle_error),
        "T_tracker_base_mm": [
            [*row[:3], row[3] * 1e3 if i < 3 else row[3]] for i, row in enumerate(T.tolist())
        ],
        "markers_mm": (markers * 1e3).tolist(),
        **_orientation_truth(args),
        "outlier_pose_ids": outlier_ids,
        "compliance": None
        if compliance is None
        else {
            **compliance.to_json(),
            "compliances": dict(zip(joints, values, strict=True)),
            "compliance_unit": "rad/(N*m) (m/N for prismatic joints)",
        },
        "dh": None if truth.dh is None else truth.dh.to_dict(length_unit="mm", angle_unit="deg"),
        "urdf": truth.urdf,
    }
    return doc


def cmd_simulate(args: argparse.Namespace) -> int:
    model = flags.resolve_robot(args.robot)
    if args.points < 1 or args.validation < 0:
        raise InvalidInput("--points must be >= 1 and --validation >= 0", loc=["points"])
    sigma, length_error, angle_error, outlier_size = _magnitudes(args)
    if not 0.0 <= args.outlier_fraction <= 1.0:
        raise InvalidInput("--outlier-fraction must be in [0, 1]", loc=["outlier_fraction"])
    if args.validation > 0 and args.validation_out is None and args.plan is None:
        raise InvalidInput("--validation needs --validation-out", loc=["validation_out"])
    rng = np.random.default_rng(args.seed)
    truth = sim.perturb_model(model, rng, length_error=length_error, angle_error=angle_error)
    markers = _markers(args)
    T = _tracker_pose(args)
    common: dict[str, Any] = {
        "sigma": sigma,
        "markers": markers,
        "T_tracker_base": T,
        "frame": args.frame,
        **_orientations(args, len(markers)),
    }
    units = {"length_unit": args.length_unit, "angle_unit": args.angle_unit}
    ids: list[str] | None = None
    if args.plan is not None:
        q, ids, n_train = _planned(args, model)
        args.points, args.validation = n_train, len(ids) - n_train
    else:
        q = model.random_configurations(args.points + args.validation, rng)
    joints, values = _true_compliances(args.compliance)
    compliance = flags.compliance_options(args, joints)
    # the nominal model's gravity torques, as the identification models them
    bend = None if compliance is None else deflections(model, q, compliance, values)
    campaign = sim.simulate(
        truth,
        q[: args.points],
        rng=rng,
        outlier_fraction=args.outlier_fraction,
        outlier_size=outlier_size,
        deflection=None if bend is None else bend[: args.points],
        pose_ids=None if ids is None else ids[: args.points],
        **common,
    )
    train = campaign.measurements
    args.out.write_text(train.to_csv(**units), encoding="utf-8")
    print(
        f"wrote {args.out} ({args.points} poses, {len(train.markers)} marker(s), "
        f"{args.frame} frame, {args.length_unit}/{args.angle_unit})"
    )
    if args.validation:
        val = sim.simulate_measurements(
            truth,
            q[args.points :],
            rng=rng,
            deflection=None if bend is None else bend[args.points :],
            pose_ids=None if ids is None else ids[args.points :],
            **common,
        )
        args.validation_out.write_text(val.to_csv(**units), encoding="utf-8")
        print(f"wrote {args.validation_out} ({args.validation} poses)")
    if args.truth_out:
        doc = _truth_document(
            args, model, truth, (sigma, length_error, angle_error), T, markers,
            [train.pose_ids[i] for i in campaign.outlier_poses], compliance, joints, values,
        )  # fmt: skip
        args.truth_out.write_text(json.dumps(doc, indent=2), encoding="utf-8")
        print(f"wrote {args.truth_out}")
    return 0
