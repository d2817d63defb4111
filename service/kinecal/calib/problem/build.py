"""Build, then solve: :func:`build_problem` turns a robot, measurements and an error model into
an inspectable :class:`CalibrationProblem` (names, scales, Jacobian at x0, identifiability)
before any solver runs.

The problem is in *delta* coordinates: ``x`` (P,) are corrections to the nominal geometry, the
initial registration guess ``T_tracker_base0`` and the initial marker guesses (``x0 = 0``).
Residuals are ``model − measured`` (m) for every seen (pose, marker, axis), in that order
(pose-major), then for 6-DoF measurements the rotation errors (rad) of every measured
orientation (:mod:`.orientation_rows`); with ``selection="all-ridge"`` ridge rows toward x0
follow them.

Weights: with per-point σ, ``weights`` are ``∝ 1/σ`` normalised to RMS 1 over the measurement
rows (dimensionless), so the weighted cost stays in m² and equals the unweighted one for equal σ;
rotation rows get ``1/σ_rot`` times the same factor.
Cost (the paper's eq 9): ``cost(x) = (1/m) Σ_rows (w_r r_r)²`` (m²), i.e. the mean over the m
poses (those with at least one seen marker) of the squared error norm (summed over the pose's
markers), ridge rows included.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..data.measurements import MeasurementSet
from ..errors import InvalidInput, NotIdentifiable
from ..robot.model import RobotModel
from .box import box_half_widths
from .calibration_problem import CalibrationProblem, conform_measurements, read_only
from .error_model import ErrorModel, ErrorModelOptions, build_error_model, is_fixed
from .guess import initial_guesses, marker_array, marker_rotation_guess, marker_rotations_given
from .identifiability import Identifiability, analyze
from .orientation_rows import OrientationRows, orientation_rows, rows_jacobian
from .residuals import ChainEvaluator

Array = NDArray[np.float64]

#: Ridge rows: a deviation of one column scale costs like a residual of sqrt(ridge) · 1 mm.
RIDGE_LENGTH_M = 1e-3


def build_problem(
    model: RobotModel,
    measurements: MeasurementSet,
    *,
    error_model: ErrorModelOptions | str = ErrorModelOptions(),  # noqa: B008 (frozen)
    validation: MeasurementSet | None = None,
    marker_guess: ArrayLike | Mapping[str, Sequence[float]] | None = None,
    T_tracker_base_guess: ArrayLike | None = None,
    marker_rotation_guess: Mapping[str, ArrayLike] | None = None,
) -> CalibrationProblem:
    """Validate the inputs and build the calibration problem.

    Args:
        model: the nominal robot.
        measurements: training set; joint names must be the robot's (any column order).
        error_model: options, or just the kind (``"dh"`` / ``"joint-placement"``).
        validation: optional held-out set (same markers and frame).
        marker_guess: (k, 3) or {marker: xyz} marker offsets in the tool frame (m); default
            estimated linearly when the markers are identified, else the tool frame origin.
        T_tracker_base_guess: (4,4) registration guess; default closed form (Kabsch) for
            tracker-frame points, identity for base-frame points.
        marker_rotation_guess: {marker: 3×3 or roll-pitch-yaw (rad)} rotations of 6-DoF markers
            in the tool frame, held there when not identified, else the start; default held at
            identity, started at the closed-form guess (:func:`~.guess.marker_rotation_guess`).

    Raises:
        InvalidInput: wrong joint count or names, bad guesses, a DH model for a robot without a
            DH table, tracker-frame points without registration.
        NotIdentifiable: too few poses for the number of parameters well-spread poses identify
            (the message says how many are needed).
    """
    opts = _error_model_options(error_model)
    ms = conform_measurements(model, measurements, "measurements")
    val = None if validation is None else _validation_set(model, validation, ms)
    warnings: list[str] = list(ms.warnings)
    guesses = (marker_guess, T_tracker_base_guess, marker_rotation_guess)
    em = _started_error_model(model, opts, ms, guesses, warnings)
    P = em.n_parameters
    scales = np.array([p.scale for p in em.parameters])
    x0 = np.zeros(P)
    ev = ChainEvaluator.create(em.chain, ms.q, P)
    rows, meas0, wgrid, wmeas, m_eff, orient = _measurement_rows(ms)
    info, ident, candidates = _select_parameters(
        model, ms, opts, em, ev, (rows, wmeas, orient), m_eff, warnings
    )
    free, ridge_idx, ridge_w = _free_parameters(opts, ident, candidates, scales)
    weights = np.concatenate([wmeas, orient.weights if orient else [], np.ones(ridge_idx.size)])
    half = box_half_widths(em.parameters, info, held=candidates & ~free)
    lower, upper = x0 - half, x0 + half
    ev_val, orient_val = _validation_rows(em, val, orient)
    return CalibrationProblem(
        model=model,
        measurements=ms,
        validation=val,
        options=opts,
        error_model=em,
        parameters=em.parameters,
        x0=read_only(x0),
        scales=read_only(scales),
        fixed=read_only(em.fixed.copy()),
        identifiable=read_only(ident.copy()),
        free=read_only(free),
        lower=read_only(lower),
        upper=read_only(upper),
        weights=read_only(weights),
        identifiability=info,
        warnings=tuple(dict.fromkeys(warnings)),
        _ev=ev,
        _ev_val=ev_val,
        _meas0=read_only(meas0),
        _wgrid=read_only(wgrid),
        _rows=read_only(rows),
        _measM=read_only(meas0.reshape(-1, 3)),  # (m*k, 3)
        _wM=read_only(wgrid.reshape(-1, 3)),
        _ridge_idx=read_only(ridge_idx),
        _ridge_w=read_only(ridge_w),
        _m_eff=m_eff,
        _orient=orient,
        _orient_val=orient_val,
    )


def _starting_values(
    model: RobotModel,
    ms: MeasurementSet,
    opts: ErrorModelOptions,
    marker_guess: ArrayLike | Mapping[str, Sequence[float]] | None,
    T_tracker_base_guess: ArrayLike | None,
    warnings: list[str],
) -> tuple[bool, Array, Array]:
    """Whether the registration is identified (default: iff the points are in the tracker
    frame), then from the checked guesses the starting registration (4,4) and marker offsets
    (k, 3) m (:func:`~.guess.initial_guesses`); appends to ``warnings`` how they were
    obtained."""
    registration = opts.registration if opts.registration is not None else ms.frame == "tracker"
    mguess = None if marker_guess is None else marker_array(marker_guess, ms.markers)
    Tguess = _registration_guess(T_tracker_base_guess)
    T0, p0, notes = initial_guesses(
        model,
        ms,
        registration=registration,
        estimate_markers=opts.markers,
        marker_guess=mguess,
        T_tracker_base_guess=Tguess,
    )
    warnings += notes
    if mguess is None and not opts.markers:
        warnings.append("marker offsets held at the tool frame origin (no marker_guess given)")
    return registration, T0, p0


def _validation_rows(
    em: ErrorModel, val: MeasurementSet | None, orient: OrientationRows | None
) -> tuple[ChainEvaluator | None, OrientationRows | None]:
    """The evaluator at the validation poses and the validation set's orientation rows."""
    if val is None:
        return None, None
    ev_val = ChainEvaluator.create(em.chain, val.q, em.n_parameters)
    return ev_val, None if orient is None else orient.at(val)


def _started_error_model(
    model: RobotModel,
    opts: ErrorModelOptions,
    ms: MeasurementSet,
    guesses: tuple[Any, ArrayLike | None, Mapping[str, ArrayLike] | None],
    warnings: list[str],
) -> ErrorModel:
    """The error model at the starting values from the guesses ``(marker offsets,
    registration, marker rotations)``; its warnings appended to ``warnings``."""
    marker_guess, T_guess, rotation_guess = guesses
    registration, T0, p0 = _starting_values(model, ms, opts, marker_guess, T_guess, warnings)
    em = _error_model(model, opts, ms, (T0, p0, rotation_guess), registration, warnings)
    warnings += em.warnings
    return em


def _error_model(
    model: RobotModel,
    opts: ErrorModelOptions,
    ms: MeasurementSet,
    start: tuple[Array, Array, Mapping[str, ArrayLike] | None],
    registration: bool,
    warnings: list[str],
) -> ErrorModel:
    """The error model at the starting values ``(T0, marker offsets, given marker rotations)``.
    Markers with measured orientations get rotation parameters: a held rotation (``markers``
    false or all three fixed) stays at the given value (default identity), a free one starts
    at the given value or else at the closed-form guess."""
    T0, p0, given = start
    oriented = tuple(int(j) for j in np.flatnonzero(ms.oriented.any(axis=0)))
    R0 = _marker_rotation_starts(model, opts, ms, T0, oriented, given, warnings)
    return build_error_model(
        model, opts, markers=ms.markers, marker_p0=p0, T_tracker_base0=T0,
        registration=registration, oriented=oriented, marker_R0=R0,
    )  # fmt: skip


def _marker_rotation_starts(
    model: RobotModel,
    opts: ErrorModelOptions,
    ms: MeasurementSet,
    T0: Array,
    oriented: tuple[int, ...],
    given: Mapping[str, ArrayLike] | None,
    warnings: list[str],
) -> Array | None:
    """(o, 3, 3) rotations R0 of the oriented markers: the given one, else identity for a held
    rotation (``markers`` false or its three parameters fixed), else the closed-form guess."""
    if not oriented:
        return None
    R_given = marker_rotations_given(given, ms.markers, oriented)
    names = [ms.markers[jm] for jm in oriented]
    held = [
        not opts.markers or all(is_fixed(f"{n}.r{c}", "marker", opts.fixed) for c in "xyz")
        for n in names
    ]
    guessed = any(not h and n not in R_given for n, h in zip(names, held, strict=True))
    R0 = (
        marker_rotation_guess(model, ms, T0, oriented)
        if guessed
        else np.tile(np.eye(3), (len(names), 1, 1))
    )
    for jo, (name, h) in enumerate(zip(names, held, strict=True)):
        if name in R_given:
            R0[jo] = R_given[name]
        elif h:
            R0[jo] = np.eye(3)
            warnings.append(
                f"marker {name!r}: rotation held at the tool frame's orientation "
                "(no marker rotation given)"
            )
    return R0


def _validation_set(
    model: RobotModel, validation: MeasurementSet, ms: MeasurementSet
) -> MeasurementSet:
    """The held-out set, checked against the robot and the training set's markers and frame."""
    return conform_measurements(model, validation, "validation", markers=ms.markers, frame=ms.frame)


def _free_parameters(
    opts: ErrorModelOptions,
    ident: NDArray[np.bool_],
    candidates: NDArray[np.bool_],
    scales: Array,
) -> tuple[NDArray[np.bool_], NDArray[np.int64], Array]:
    """``(free (P,), ridge columns, ridge row weights)``: the identifiable candidates
    (``"identifiable"``, no ridge) or every candidate with a ridge row each (``"all-ridge"``:
    a deviation of one column scale costs like a residual of sqrt(ridge) · 1 mm)."""
    if opts.selection == "identifiable":
        free = ident & candidates
        ridge_idx = np.zeros(0, dtype=np.int64)
    else:
        free = candidates.copy()
        ridge_idx = np.flatnonzero(free)
    ridge_w = math.sqrt(opts.ridge) * RIDGE_LENGTH_M / scales[ridge_idx]
    return free, ridge_idx, ridge_w


def _error_model_options(error_model: ErrorModelOptions | str) -> ErrorModelOptions:
    """The error model options of ``build_problem(error_model=...)`` (options or a kind)."""
    if isinstance(error_model, str):
        return ErrorModelOptions(kind=error_model)  # type: ignore[arg-type]
    opts = error_model
    if not isinstance(opts, ErrorModelOptions):
        raise InvalidInput(
            "error_model must be ErrorModelOptions or a kind name", loc=["error_model"]
        )
    return opts


def _registration_guess(T_tracker_base_guess: ArrayLike | None) -> Array | None:
    """The checked (4,4) registration guess, or None."""
    if T_tracker_base_guess is None:
        return None
    Tguess = np.array(T_tracker_base_guess, dtype=float)
    if Tguess.shape != (4, 4) or not np.all(np.isfinite(Tguess)):
        raise InvalidInput(
            "T_tracker_base_guess must be a finite 4×4 matrix", loc=["T_tracker_base_guess"]
        )
    return Tguess


def _measurement_rows(
    ms: MeasurementSet,
) -> tuple[NDArray[np.int64], Array, Array, Array, int, OrientationRows | None]:
    """The residual layout and weights of the measured points (and orientations).

    Returns ``(rows (R_meas,) flat index into (m*k*3), measured (m, k, 3) m with 0 where
    unseen, weight per coordinate (m, k, 3) with 0 where unseen, weights of the rows (R_meas,),
    number of poses with at least one seen marker, the orientation rows or None)``; weights
    f/σ with RMS 1 (module docstring), ones without σ (f = 1); rotation rows f/σ_rot.
    """
    seen = ms.seen
    m, k = seen.shape
    rows = np.flatnonzero(np.repeat(seen[:, :, None], 3, axis=2).reshape(-1))
    meas0 = np.where(seen[..., None], ms.points, 0.0)
    factor = 1.0
    if ms.sigma is not None:
        wpt = 1.0 / ms.sigma  # (m, k)
        norm = math.sqrt(float(np.mean(wpt[seen] ** 2)))
        wpt = wpt / norm
        factor = 1.0 / norm
    else:
        wpt = np.ones((m, k))
    wgrid = np.where(seen[..., None], wpt[..., None], 0.0) * np.ones((1, 1, 3))
    wmeas = wgrid.reshape(-1)[rows]
    m_eff = int(seen.any(axis=1).sum())
    return rows, meas0, wgrid, wmeas, m_eff, orientation_rows(ms, factor)


def _select_parameters(
    model: RobotModel,
    ms: MeasurementSet,
    opts: ErrorModelOptions,
    em: ErrorModel,
    ev: ChainEvaluator,
    layout: tuple[NDArray[np.int64], Array, OrientationRows | None],
    m_eff: int,
    warnings: list[str],
) -> tuple[Identifiability, NDArray[np.bool_], NDArray[np.bool_]]:
    """Identifiability on the real poses and markers (and measured orientations) at x0:
    ``(info, identifiable (P,), candidates (P,))``; raises :class:`NotIdentifiable` when the
    poses give too few equations for what well-spread poses identify, and appends to
    ``warnings`` what they cannot tell."""
    rows, wmeas, orient = layout
    P = em.n_parameters
    scales = np.array([p.scale for p in em.parameters])
    x0 = np.zeros(P)
    Jp, _, _, axes = ev.jacobian_axes(x0, ())
    J0 = Jp.reshape(-1, P)[rows] * wmeas[:, None]
    if orient is not None and axes is not None:
        J0 = np.vstack([J0, orient.jacobian(axes[1]) * orient.weights[:, None]])
    n_rows = J0.shape[0]
    candidates = ~em.fixed
    # exact ties go to the registration, then the markers, then the geometry (which then keeps
    # its nominal values: the registration is kept out of the robot geometry)
    rank_of = {"registration": 0, "marker": 1}
    priority = np.array([rank_of.get(p.group, 2) for p in em.parameters])
    info, ident = analyze(
        J0, scales, em.names, candidates, n_poses=m_eff, rtol=opts.rank_rtol, priority=priority
    )
    info_gen = _generic_identifiability(model, opts, em, candidates, priority)
    L = info_gen.rank
    seen = ms.seen
    m = seen.shape[0]
    rows_per_pose = max(float(n_rows) / m, 1e-12)
    each = f"{float(seen.sum()) / m:g} marker(s)" + (" and orientations" if orient else "")
    if n_rows <= L:
        needed = math.floor(L / rows_per_pose) + 1
        raise NotIdentifiable(
            f"{m} pose(s) with {seen.sum()} measured point(s) give {n_rows} equations, too few "
            f"for the {L} identifiable parameters of this error model: at least {needed} poses "
            f"(with {each} each) are needed, more (e.g. "
            f"{max(2 * needed, needed + 10)}) for a useful calibration",
            loc=["measurements"],
        )
    if info.rank < L:
        lost = [n for n in info_gen.selected if n not in info.selected]
        warnings.append(
            f"the poses determine only {info.rank} of the {L} parameters that well-spread poses "
            f"identify; held at nominal in addition: {lost}"
        )
    return info, ident, candidates


def _generic_identifiability(
    model: RobotModel,
    opts: ErrorModelOptions,
    em: ErrorModel,
    candidates: NDArray[np.bool_],
    priority: NDArray[np.int64],
) -> Identifiability:
    """The generic identifiable count: the same model on well-spread random poses (seeded),
    all markers seen."""
    P = em.n_parameters
    scales = np.array([p.scale for p in em.parameters])
    n_gen = max(math.ceil(candidates.sum() / 3.0) + 10, 20)
    q_gen = model.random_configurations(n_gen, np.random.default_rng(0))
    ev_gen = ChainEvaluator.create(em.chain, q_gen, P)
    Jg, _, _, axes = ev_gen.jacobian_axes(np.zeros(P), ())
    J = Jg.reshape(-1, P)
    if axes is not None:  # every oriented marker's orientation measured too
        J = np.vstack([J, rows_jacobian(axes[1], axes[0])])
    info_gen, _ = analyze(
        J,
        scales,
        em.names,
        candidates,
        n_poses=n_gen,
        rtol=opts.rank_rtol,
        priority=priority,
    )
    return info_gen
