"""The flag groups of ``kinecal calibrate`` (:mod:`kinecal.commands.calibrate` registers them
and reads them back): the error model, the verdict bounds and guesses, the robust fit and the
compliance, the learned residual model."""

from __future__ import annotations

import argparse

from ..calib.identify.residual_model import ResidualModelOptions
from ..calib.problem.error_model import ErrorModelOptions
from . import flags
from .option_flags import add_option


def add_error_model_flags(p: argparse.ArgumentParser) -> None:
    """The error model: kind, fixed parameters, markers, registration, selection, Hayati."""
    p.add_argument(
        "--error-model",
        choices=flags.ERROR_MODELS,
        help="default: dh for DH robots, joint-placement otherwise",
    )
    p.add_argument(
        "--fix",
        "--fixed",
        dest="fixed",
        action="append",
        default=[],
        metavar="PATTERN",
        help="parameter, group or glob held at nominal, e.g. d6, joint_1.*, marker (repeatable)",
    )
    p.add_argument(
        "--no-markers",
        "--hold-markers",
        dest="hold_markers",
        action="store_true",
        help="hold the marker offsets at --marker / --marker-guess (default: the tool frame"
        " origin) instead of identifying them",
    )
    p.add_argument(
        "--marker",
        action="append",
        default=[],
        metavar="NAME=X,Y,Z",
        help="offset of marker NAME in the tool frame, in --length-unit: held with --no-markers,"
        " the starting guess otherwise (repeatable)",
    )
    p.add_argument(
        "--marker-rotation",
        action="append",
        default=[],
        metavar="NAME=ROLL,PITCH,YAW",
        help="rotation of the frame of 6-DoF marker NAME in the tool frame, roll-pitch-yaw (URDF"
        " convention) in --angle-unit: held with --no-markers (default: the tool frame's"
        " orientation), the starting guess otherwise (repeatable)",
    )
    p.add_argument(
        "--registration",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="identify T_tracker_base (default: only for --frame tracker)",
    )
    p.add_argument(
        "--selection",
        choices=("identifiable", "all-ridge"),
        default=ErrorModelOptions.selection,
        help="free parameters: those the data determine (default) or all, with ridge rows",
    )
    p.add_argument(
        "--ridge",
        type=float,
        default=ErrorModelOptions.ridge,
        help=f"weight of the ridge rows of all-ridge (default {ErrorModelOptions.ridge:g})",
    )
    p.add_argument(
        "--hayati",
        action=argparse.BooleanOptionalAction,
        default=ErrorModelOptions.hayati,
        help="Hayati's beta instead of d on nearly parallel DH axes (default on)",
    )
    p.add_argument(
        "--parallel-tolerance",
        type=float,
        help="axes closer than this to parallel count as parallel, in --angle-unit (default 5°)",
    )
    p.add_argument(
        "--rank-rtol",
        type=float,
        default=ErrorModelOptions.rank_rtol,
        help="relative singular value below which a direction is held at nominal"
        f" (default {ErrorModelOptions.rank_rtol:g})",
    )


def add_bounds_and_guess_flags(p: argparse.ArgumentParser) -> None:
    """The verdict's correction bounds, the marker guesses and the solver options."""
    p.add_argument(
        "--max-length-correction",
        type=float,
        help="verdict: largest plausible correction of a length, in --length-unit (default"
        " max(5 mm, 2 %% of the reach))",
    )
    p.add_argument(
        "--max-angle-correction",
        type=float,
        help="verdict: largest plausible correction of an angle, in --angle-unit (default 2°)",
    )
    p.add_argument(
        "--marker-guess",
        action="append",
        default=[],
        metavar="X,Y,Z",
        help="marker position in the tool frame, in --length-unit (one per marker, in order)",
    )
    p.add_argument(
        "--options",
        help='solver options as JSON (SI units), or @FILE.json; e.g. \'{"loss": "huber"}\'',
    )


def add_robust_and_compliance_flags(p: argparse.ArgumentParser) -> None:
    """The robust fit and the joint compliance."""
    p.add_argument(
        "--robust",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="robust fit (the default, unless --options sets a loss; --no-robust: one plain"
        " solve): soft-L1 loss, then outlier flags (studentised error > 5 robust scales) with"
        " re-weighting and re-admission; flagged poses and points are reported; on clean data"
        " the plain fit's answer",
    )
    p.add_argument(
        "--compliance",
        action="append",
        default=[],
        metavar="JOINT",
        help="identify a compliance for this joint too (repeatable): it deflects by -compliance x"
        " gravity torque; reported apart from the geometry, not in the URDF. Default: the two"
        " joints holding the largest gravity torques where the URDF has inertias or a payload"
        " is given",
    )
    p.add_argument(
        "--no-compliance", action="store_true", help="geometry only: no joint compliance"
    )


#: The residual model's options and their flags (``tests/test_cli_options.py`` checks them).
RESIDUAL_FLAGS = {
    "kind": "--residual-model",
    "folds": "--residual-folds",
    "seed": "--residual-seed",
    "features": "--residual-features",
    "min_improvement": "--residual-min-improvement",
}


def add_residual_flags(p: argparse.ArgumentParser) -> None:
    """The learned residual model's group (:data:`RESIDUAL_FLAGS`, from its declarations)."""
    learned = p.add_argument_group(
        "learned residual model",
        "after the geometric (+ compliance) fit: a model of the remaining marker errors over"
        " the joint angles (features sin q, cos q, or gravity's direction in every joint frame),"
        " its hyperparameters chosen by K-fold"
        " cross-validation on the training poses (outliers left out); used only when its"
        " cross-validated error is below the geometric model's (else the result says so)."
        " Applied by kinecal compensate and reported in statistics.validation.compensated;"
        " the corrected URDF stays geometric",
    )
    for name, flag in RESIDUAL_FLAGS.items():
        add_option(learned, ResidualModelOptions, name, flag=flag)
