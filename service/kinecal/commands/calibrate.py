"""``kinecal calibrate``: identify a robot from measurement CSVs, write the result JSON.

Units are always given on the command line, never guessed: ``--angle-unit`` applies to the joint
columns, ``--length-unit`` to the points (and prismatic joints); ``sigma_mm`` columns are mm.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, cast

import numpy as np

from ..calib.data.export import export_result
from ..calib.data.measurements import MeasurementSet
from ..calib.data.readers import read_kinecal_csv
from ..calib.errors import InvalidInput
from ..calib.identify import DEFAULT_METHOD, method_names, solve
from ..calib.identify.residual_model import ResidualModelOptions
from ..calib.identify.verdict import VerdictOptions, check_measurements
from ..calib.problem.build import build_problem
from ..calib.problem.compliance import ComplianceOptions, default_compliance
from ..calib.problem.compliant import compliance_document, with_compliance
from ..calib.problem.error_model import ErrorKind, ErrorModelOptions, default_kind
from ..calib.robot.model import RobotModel
from ..calib.units import length_scale
from . import flags
from .calibrate_flags import (
    RESIDUAL_FLAGS,
    add_bounds_and_guess_flags,
    add_error_model_flags,
    add_residual_flags,
    add_robust_and_compliance_flags,
)
from .export import REJECTED, add_export_flags, refused, wants_model, write_model
from .option_flags import options_from_args


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "calibrate",
        help="identify the geometric parameters from measurements (CSV)",
        description="Identify a robot's geometric parameters from measured marker positions "
        "(measurement CSVs with one column per joint, then x,y,z or <marker>_x,..., optional "
        "pose_id and sigma_mm) and write the result as JSON.",
    )
    flags.add_robot(p)
    p.add_argument("--measurements", required=True, type=Path, help="training CSV")
    p.add_argument("--validation", type=Path, help="held-out CSV (statistics only)")
    p.add_argument("--method", default=DEFAULT_METHOD, choices=method_names())
    flags.add_units(
        p,
        required=True,
        length_help="unit of the points (and prismatic joints) and of the lengths given here",
        angle_help="unit of the joint columns",
    )
    p.add_argument("--frame", required=True, choices=flags.FRAMES, help="of the points")
    add_error_model_flags(p)
    add_bounds_and_guess_flags(p)
    p.add_argument("--seed", type=int, help="random seed (default: the options' seed, 0)")
    flags.add_output(p, "--out", help="result JSON (default: stdout)")
    p.add_argument("--progress", action="store_true", help="print every iteration on stderr")
    add_robust_and_compliance_flags(p)
    flags.add_load_flags(p)
    add_residual_flags(p)
    flags.add_output(
        p, "--report", help="also write the self-contained HTML report (e.g. out.html)"
    )
    add_export_flags(p)
    p.set_defaults(handler=cmd_calibrate)


_RESIDUAL_DESTS = {name: flag[2:].replace("-", "_") for name, flag in RESIDUAL_FLAGS.items()}


def _residual_options(args: argparse.Namespace) -> ResidualModelOptions | None:
    """The residual model of the flags, or None without ``--residual-model``."""
    if args.residual_model is None:  # the other residual flags carry their defaults
        return None
    return cast(
        ResidualModelOptions, options_from_args(ResidualModelOptions, args, _RESIDUAL_DESTS)
    )


def _error_model(args: argparse.Namespace, model: RobotModel, markers: tuple[str, ...]) -> Any:
    """``ErrorModelOptions`` and the marker guesses (k, 3) m or None from the flags."""
    kind = cast(ErrorKind, args.error_model or default_kind(model))
    tolerance = flags.angle(args, args.parallel_tolerance, "parallel-tolerance")
    em = ErrorModelOptions(
        kind=kind,
        registration=args.registration,
        markers=not args.hold_markers,
        fixed=tuple(args.fixed),
        selection=args.selection,
        ridge=args.ridge,
        hayati=args.hayati,
        rank_rtol=args.rank_rtol,
        **({} if tolerance is None else {"parallel_tolerance": tolerance}),
    )
    ls = length_scale(args.length_unit)
    if args.marker and args.marker_guess:
        raise InvalidInput("give --marker NAME=X,Y,Z or --marker-guess, not both", loc=["marker"])
    if args.marker_guess:
        return em, np.array([flags.triple(t, "marker-guess", ls) for t in args.marker_guess])
    if not args.marker:
        return em, None
    named: dict[str, tuple[float, float, float]] = {}
    for item in args.marker:
        name, sep, xyz = item.partition("=")
        if not sep or not name:
            raise InvalidInput(f"--marker must be NAME=X,Y,Z, got {item!r}", loc=["marker"])
        named[name] = flags.triple(xyz, "marker", ls)
    missing = [m for m in markers if m not in named]
    unknown = sorted(set(named) - set(markers))
    if unknown or missing:
        raise InvalidInput(
            f"--marker names {unknown or missing} do not match the measured markers"
            f" {list(markers)}",
            loc=["marker"],
        )
    return em, named


def _marker_rotations(args: argparse.Namespace) -> dict[str, tuple[float, float, float]] | None:
    """``--marker-rotation NAME=ROLL,PITCH,YAW`` (in --angle-unit) as {name: rpy} in rad."""
    named: dict[str, tuple[float, float, float]] = {}
    for item in args.marker_rotation:
        name, sep, rpy = item.partition("=")
        if not sep or not name:
            raise InvalidInput(
                f"--marker-rotation must be NAME=ROLL,PITCH,YAW, got {item!r}",
                loc=["marker-rotation"],
            )
        scale = flags.angle_unit_scale(args, "marker-rotation")
        named[name] = flags.triple(rpy, "marker-rotation", scale)
    return named or None


def _verdict_options(args: argparse.Namespace) -> VerdictOptions | None:
    length = flags.length(args, args.max_length_correction, "max-length-correction")
    angle = flags.angle(args, args.max_angle_correction, "max-angle-correction")
    if length is None and angle is None:
        return None
    return VerdictOptions(
        max_length_correction=length,
        **({} if angle is None else {"max_angle_correction": angle}),
    )


def _options(text: str | None) -> dict[str, Any] | None:
    if text is None:
        return None
    raw = flags.read_text(Path(text[1:]), "options") if text.startswith("@") else text
    try:
        data = json.loads(raw)
    except json.JSONDecodeError as exc:
        raise InvalidInput(f"--options is not valid JSON: {exc}", loc=["options"]) from None
    if not isinstance(data, dict):
        raise InvalidInput("--options must be a JSON object", loc=["options"])
    return data


def use_robust(robust: bool | None, method: str, options: dict[str, Any] | None) -> bool:
    """Whether the identification is the robust fit: as asked, else (None) the default of the
    method (:func:`robust_by_default`: lm and pso-lm unless the options choose a loss)."""
    from ..calib.identify.robust_fit import robust_by_default

    if robust is not None:
        return robust
    return robust_by_default(method, options)


def _calibrate_compliance(
    args: argparse.Namespace, model: RobotModel, q: Any
) -> ComplianceOptions | None:
    """``kinecal calibrate``'s compliance: ``--compliance`` joints as given, none with
    ``--no-compliance``, else the default (:func:`default_compliance`, with the payload flags'
    load and ``--compliance-source`` when given)."""
    load_given = args.payload_mass_kg is not None or args.payload_com is not None
    if args.no_compliance:
        if args.compliance or load_given or args.compliance_source:
            raise InvalidInput(
                "--no-compliance contradicts --compliance, --compliance-source and --payload-*",
                loc=["compliance"],
            )
        return None
    if args.compliance:
        return flags.compliance_options(args, args.compliance)
    payload = None
    if load_given:
        explicit = flags.compliance_options(args, ["_"])
        assert explicit is not None
        payload = explicit.payload
    auto = default_compliance(model, q, payload=payload)
    if auto is None:
        if args.compliance_source:
            raise InvalidInput(
                f"--compliance-source {args.compliance_source}: robot {model.name!r} has no "
                "inertias and no payload was given",
                loc=["compliance", "source"],
            )
        return None
    if args.compliance_source:
        return ComplianceOptions(joints=auto.joints, source=args.compliance_source, payload=payload)
    return auto


def load_measurements(
    path: Path, model: RobotModel, *, angle_unit: str, length_unit: str, frame: str
) -> MeasurementSet:
    """Read a measurement CSV for ``model`` (units given); joint values outside the limits in
    every reading of the angle unit are an error naming the pose and the joint (as an upload's
    422)."""
    ms = read_kinecal_csv(
        flags.read_text(path, "measurements"),
        joint_names=model.joint_names,
        angle_unit=angle_unit,
        length_unit=length_unit,
        frame=frame,
        joint_kinds=[j.kind for j in model.joints],
    )
    ordered = ms.reorder_joints(model.joint_names)
    for r in check_measurements(
        model, ordered, role=f"measurements {path.name}", angle_unit=angle_unit
    ):
        if r.code == "joint-values-impossible":
            pose = ordered.pose_ids[int(r.details["pose_index"])]
            raise InvalidInput(
                r.message.replace(f"pose {int(r.details['pose_index']) + 1}", f"pose {pose!r}"),
                loc=[str(path), "pose", pose, str(r.details["joints"][0])],
            )
    return ms


def _solve(args: argparse.Namespace, problem: Any) -> tuple[Any, dict[str, Any] | None, str, Any]:
    """The robust fit (the default) or one plain solve of ``problem``: ``(result, the robust
    fit's document or None, the outlier note of the summary line, the robust fit or None)``."""

    def progress(phase: str, iteration: int, cost: float) -> None:
        print(f"{phase:>4} {iteration:5d} cost {cost:.6g}", file=sys.stderr)

    robust_doc: dict[str, Any] | None = None
    flagged = ""
    fit = None
    solver_options = _options(args.options)
    if use_robust(args.robust, args.method, solver_options):
        from ..calib.identify.robust_fit import RobustOptions, robust_fit

        fit = robust_fit(
            problem,
            RobustOptions(method=args.method, solver_options=solver_options, seed=args.seed),
            progress=progress if args.progress else None,
        )
        result = fit.result
        robust_doc = fit.to_json()
        poses = [f"{p.pose_id} ({p.error * 1e3:.3f} mm)" for p in fit.outlier_poses]
        flagged = "; outlier poses: " + (", ".join(poses) if poses else "none")
    else:
        result = solve(
            problem,
            args.method,
            solver_options,
            progress=progress if args.progress else None,
            seed=args.seed,
        )
    return result, robust_doc, flagged, fit


def _summary(result: Any, flagged: str, compliance_doc: Any, structure: Any) -> str:
    """The one-line summary of a calibration: statistics, free parameters, time, verdict,
    compliances and the residual diagnosis."""
    st = result.statistics
    summary = f"{result.method}: {result.status} ({result.message})"
    summary += _before_after(st, "", 1e3, "mm")
    rs = getattr(result, "rotation_statistics", None)
    if rs is not None:  # measured orientations (6-DoF)
        summary += _before_after(rs, " rotation", 180.0 / math.pi, "deg")
    summary += f"; {len(result.free_names)} of {len(result.parameters)} parameters free"
    summary += f"; {result.timing_s * 1e3:.1f} ms{flagged}; verdict {result.verdict.status}"
    for joint in (compliance_doc or {}).get("joints", []):
        summary += (
            f"; {joint['joint']} compliance {joint['compliance']:.3e} {joint['compliance_unit']}"
        )
    iso = result.accuracy_test
    if iso is not None and iso.poses:
        worst = iso.summary()
        lo, hi = min(p.n_visits for p in iso.poses), max(p.n_visits for p in iso.poses)
        visits = f"{lo} visits each" if lo == hi else f"{lo}-{hi} visits"
        summary += (
            f"; ISO 9283 on {len({p.pose for p in iso.poses})} repeated validation poses "
            f"({visits}): AP max "
            f"{worst['ap_before_max'] * 1e3:.4f} -> {worst['ap_after_max'] * 1e3:.4f} mm, RP max "
            f"{worst['rp_max'] * 1e3:.4f} mm"
        )
    rm = result.residual_model
    if rm is not None:
        comp = st.validation_compensated
        summary += f"; residual model {rm.kind}: {rm.reason}"
        if comp is not None and rm.used:
            summary += f" (validation mean compensated {comp.mean * 1e3:.4f} mm)"
    if structure is not None:
        summary += "; residuals: " + "; ".join(structure.diagnosis)
    return summary


def _before_after(st: Any, what: str, scale: float, unit: str) -> str:
    """``; train<what> mean A -> B <unit>`` and the same for validation when there is one
    (statistics in SI times ``scale``)."""
    text = f"; train{what} mean {st.train_before.mean * scale:.4f} -> "
    text += f"{st.train_after.mean * scale:.4f} {unit}"
    if st.validation_before is not None and st.validation_after is not None:
        text += f"; validation{what} mean {st.validation_before.mean * scale:.4f} -> "
        text += f"{st.validation_after.mean * scale:.4f} {unit}"
    return text


def cmd_calibrate(args: argparse.Namespace) -> int:
    model = flags.resolve_robot(args.robot)
    units = {"angle_unit": args.angle_unit, "length_unit": args.length_unit, "frame": args.frame}
    train = load_measurements(args.measurements, model, **units)
    val = load_measurements(args.validation, model, **units) if args.validation else None
    em, guess = _error_model(args, model, tuple(train.markers))
    kind = em.kind
    problem: Any = build_problem(
        model, train, error_model=em, validation=val, marker_guess=guess,
        marker_rotation_guess=_marker_rotations(args),
    )  # fmt: skip
    compliance = _calibrate_compliance(args, model, problem.measurements.q)
    if compliance is not None:
        problem = with_compliance(problem, compliance)

    residual_options = _residual_options(args)
    result, robust_doc, flagged, fit = _solve(args, problem)
    bounds = _verdict_options(args)
    if bounds is not None:
        result = result.assessed(bounds)
    if residual_options is not None:
        from ..calib.identify.residual_fit import fit_residual_model, outlier_pose_ids

        result = fit_residual_model(result, residual_options, exclude_poses=outlier_pose_ids(fit))
    # the corrected model, reloaded and checked on the training and validation poses
    q = np.asarray(train.q, dtype=float)
    if val is not None:
        q = np.vstack([q, np.asarray(val.q, dtype=float)])
    exported = export_result(result, q=q)
    doc = result.to_json()
    doc["export_check"] = exported.check_document()
    doc["flange"] = exported.flange
    if robust_doc is not None:
        doc["robust"] = robust_doc
    compliance_doc = compliance_document(result)
    if compliance_doc is not None:
        doc["compliance"] = compliance_doc
    from ..calib.identify.residual_structure import residual_structure

    structure = residual_structure(result)
    if structure is not None:
        doc["residual_structure"] = structure.to_json()
    doc["robot"] = model.name
    doc["error_model"] = kind
    # the run's date, for kinecal history (ISO 8601 UTC)
    doc["finished_at"] = datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")
    text = json.dumps(doc, indent=2, allow_nan=False)
    summary = _summary(result, flagged, compliance_doc, structure)
    if args.out:
        args.out.write_text(text + "\n", encoding="utf-8")
        print(summary)
        print(f"wrote {args.out}")
    else:
        print(text)
        print(summary, file=sys.stderr)
    if args.report:
        from ..report import ReportContext, render_report

        context = ReportContext(provenance=_provenance(args))
        page = render_report(doc, problem=problem, context=context, export_check=False)
        args.report.write_text(page, encoding="utf-8")
        print(f"wrote {args.report}", file=sys.stderr if not args.out else sys.stdout)
    flange = exported.flange or {}
    if not flange.get("determined", True):
        print(
            f"note: {flange['message']}; to determine it: {flange['recommendation']}",
            file=sys.stderr,
        )
    if refused(result.verdict, args.accept_suspect):
        return REJECTED
    if wants_model(args):
        write_model(result, args, q=q, flange=exported.flange)
    return 0


def _provenance(args: argparse.Namespace) -> dict[str, Any]:
    """The report's provenance: the command's input files with the SHA-256 of their bytes."""
    import hashlib

    inputs: dict[str, str] = {}
    for label, path in (
        ("measurements", args.measurements),
        ("validation", getattr(args, "validation", None)),
        ("robot", Path(args.robot) if Path(args.robot).suffix else None),
    ):
        if path is not None and Path(path).is_file():
            inputs[f"{label}: {Path(path).name}"] = hashlib.sha256(
                Path(path).read_bytes()
            ).hexdigest()
    out: dict[str, Any] = {"inputs": inputs}
    if not Path(args.robot).suffix:
        out["bundled robot"] = args.robot
    return out
