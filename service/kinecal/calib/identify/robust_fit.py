"""The robust fit of real data: a robust loss, then re-weighting with outlier flags (issue 7).

No hand-made exclusion list is needed. :func:`robust_fit` runs:

1. **Robust loss.** The solver with a soft-L1 (or Huber) loss (``LMOptions.loss``, IRLS inside
   the solvers' LM), so a few blunders cannot drag the fit: ``x₁``.
2. **Re-weighting with flags.** At the current fit every measured point (pose, marker) gets its
   error norm ``u`` (σ-weighted when the set carries σ) *studentised* by its leverage ``h`` (the
   mean diagonal of the hat matrix over its three rows): ``û = u / √(1 − h)`` for a point in the
   fit, ``û = u / √(1 + h)`` for an excluded one (a prediction). The robust scale is
   ``s = median(û of the points in the fit) / 1.5382`` (1.5382 = median of χ₃, so ``s`` estimates
   the per-axis σ the way 1.4826·MAD does for one axis; a 6-DoF point, whose norm also holds
   its three rotation rows, is divided by the median of χ₆ instead) and the threshold is
   ``τ = k · s``
   (``threshold_k`` = 5 by default: a Gaussian point exceeds it with probability 1.5e-5) unless
   an absolute ``threshold`` is given. Points with ``û > τ`` are flagged; a pose is an outlier
   *pose* when more than ``pose_fraction`` (½) of its seen markers are flagged (a bad joint
   reading moves every marker), otherwise its flagged markers are outlier *points*. Outlier poses
   and points get weight 0 and the plain least-squares fit is redone on the rest.
3. **Re-admission.** Step 2 is repeated on *all* points (the excluded ones as predictions) until
   the flags no longer change; anything flagged by the robust stage that fits the converged model
   is re-admitted and listed as such.

The final solve is an ordinary :func:`~kinecal.calib.identify.solve` on a
:class:`MaskedProblem` (the same problem with the flagged points removed), so its
:class:`~kinecal.calib.identify.result.CalibrationResult` is complete; :class:`RobustFit` adds
the flags,each with its error (m), the scale and threshold, and the statistics of all points.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..errors import InvalidInput
from ..option import check, option
from . import METHODS
from .base import Monitor, Problem, SolverOutput, gram, residual_layout, rng_from
from .masked import MaskedProblem
from .options import MAX_SEED, loss_options, with_loss
from .result_build import build_result
from .robust_result import FlaggedPoint, FlaggedPose, RobustFit

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

CHI3_MEDIAN = 1.5382
LOSSES = ("soft-l1", "huber")
#: Largest number of re-weighting rounds.
MAX_ROUNDS = 1_000
#: Rounds of the robust stage (step 1): a full fit, then two re-weighted Gauss-Newton steps
#: (its tolerance is never met, so no final polish: the plain fits that follow re-check every
#: flag and give the answer). One step fewer saves a Jacobian but can leave a good pose flagged
#: (a compliant fit with a payload ended with one 0.23 mm pose excluded that two steps keep).
ROBUST_STAGE_ROUNDS = 3
ROBUST_STAGE_TOL = 1e-300


@dataclass(frozen=True)
class RobustOptions:
    """Options of :func:`robust_fit` (defaults documented in the module docstring).

    ``method`` / ``solver_options``: the identifier of every solve (default ``"lm"``; options as
    its dataclass or a mapping, the loss fields are set here). ``loss``: ``"soft-l1"`` or
    ``"huber"`` for step 1; ``loss_k``: its threshold in robust scales. ``threshold_k``: flag
    points with studentised error > ``threshold_k`` × robust scale; ``threshold``: an absolute
    threshold instead (m; with σ the errors are σ-weighted with the problem's weights, which
    are normalised to RMS 1, so still metres). ``pose_fraction``: a pose is an outlier
    when more than this fraction of its seen markers are flagged. ``max_rounds``: re-weighting
    rounds (flags stable earlier in practice). ``exclude``: pose ids to start excluded (e.g. an
    old hand-made list); like every flag they are re-admitted when they fit.
    """

    method: str = option("lm", doc="identifier of every solve", choices=tuple(sorted(METHODS)))
    solver_options: Any = option(
        None, doc="options of the identifier (its dataclass or a mapping); the loss is set here"
    )
    loss: str = option("soft-l1", doc="robust loss of the first solve", choices=LOSSES)
    loss_k: float = option(3.0, doc="threshold of the loss in robust scales", gt=0, le=1e3)
    threshold_k: float = option(
        5.0, doc="flag points with studentised error above this many robust scales", gt=0, le=1e3
    )
    threshold: float | None = option(
        None, doc="absolute flag threshold instead of threshold_k", unit="m", gt=0, le=1e3
    )
    pose_fraction: float = option(
        0.5, doc="a pose is an outlier when more than this fraction of its markers are flagged",
        ge=0, lt=1,
    )  # fmt: skip
    max_rounds: int = option(10, doc="re-weighting rounds", ge=1, le=MAX_ROUNDS)
    seed: int | None = option(
        None, doc="seed of every solve (null: the solver options' seed)", ge=0, le=MAX_SEED
    )
    exclude: tuple[str, ...] = option(
        (), doc="pose ids to start excluded (re-admitted when they fit)", max_items=1_000_000
    )

    def __post_init__(self) -> None:
        if isinstance(self.exclude, list):
            object.__setattr__(self, "exclude", tuple(self.exclude))
        check(self)


def point_errors(problem: Problem, x: FloatArray) -> FloatArray:
    """Unweighted error norm per point ``(m, k)`` at ``x`` (m), NaN where a marker was not seen:
    the ``e`` of :func:`point_scores` without the leverages (no Jacobian, no inverse)."""
    ms = problem.measurements
    m, k = np.asarray(ms.points).shape[:2]
    pose, marker = residual_layout(problem)
    r = np.asarray(problem.residuals(x), dtype=float)
    measured = _point_rows(problem, pose)
    pid = (pose * k + marker)[measured]
    e2 = np.bincount(pid, weights=r[measured] ** 2, minlength=m * k)
    cnt = np.bincount(pid, minlength=m * k)
    return np.where(cnt > 0, np.sqrt(e2), np.nan).reshape(m, k)


def point_scores(
    problem: Problem, x: FloatArray, keep: BoolArray, *, jacobian: FloatArray | None = None
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(u, û, e)`` per point ``(m, k)`` at ``x``: weighted error norm, studentised error
    (module docstring; leverage from the points in ``keep``) and unweighted error norm (m).
    NaN where a marker was not seen. ``jacobian``: (R, P) at ``x`` or near it (the solver's
    last one: leverages move only to second order with x), default ``problem.jacobian(x)``."""
    ms = problem.measurements
    m, k = np.asarray(ms.points).shape[:2]
    pose, marker = residual_layout(problem)
    w = np.asarray(problem.weights, dtype=float)
    r = np.asarray(problem.residuals(x), dtype=float)
    free = np.flatnonzero(np.asarray(problem.free, dtype=bool))
    J0 = problem.jacobian(x) if jacobian is None else jacobian
    J = np.asarray(J0, dtype=float)[:, free] * w[:, None]
    measured = pose >= 0  # prior (ridge) rows: in the fit, belong to no point
    rows_in = np.where(measured, keep[np.maximum(pose, 0), np.maximum(marker, 0)], True)
    d = np.linalg.norm(J[rows_in], axis=0)
    d = np.where(d > 0, d, 1.0)
    Js = J / d
    A = np.linalg.pinv(gram(Js[rows_in]), rcond=1e-12, hermitian=True)
    Jm = Js[measured]
    hdiag = np.einsum("rp,rp->r", Jm @ A, Jm)  # diag(Js A Jsᵀ) without the (R, R) matrix
    pid = (pose * k + marker)[measured]
    n = m * k
    wr, rm = (w * r)[measured], r[measured]
    u2 = np.bincount(pid, weights=wr**2, minlength=n)
    metres = _point_rows(problem, pose)[measured]  # the rows of e (rotation rows are rad)
    e2 = np.bincount(pid[metres], weights=rm[metres] ** 2, minlength=n)
    cnt = np.bincount(pid, minlength=n)
    h = np.bincount(pid, weights=hdiag, minlength=n) / np.maximum(cnt, 1)
    seen = cnt > 0
    inside = keep.reshape(-1)
    factor = np.where(inside, np.sqrt(np.clip(1.0 - h, 1e-6, None)), np.sqrt(1.0 + h))
    u = np.where(seen, np.sqrt(u2), np.nan)
    uh = np.where(seen, np.sqrt(u2) / factor, np.nan)
    if np.any(cnt[seen] != 3):  # 6-DoF points: to the scale of a point's three rows
        uh = np.where(cnt == 3, uh, uh * CHI3_MEDIAN / _chi_median(cnt))
    e = np.where(seen, np.sqrt(e2), np.nan)
    return u.reshape(m, k), uh.reshape(m, k), e.reshape(m, k)


def _chi_median(dof: NDArray[np.int64]) -> FloatArray:
    """Median of the χ distribution with ``dof`` degrees of freedom (1 where dof is 0)."""
    from scipy.stats import chi2

    out: FloatArray = np.sqrt(chi2.ppf(0.5, np.maximum(dof, 1)))
    return out


def _point_rows(problem: Problem, pose: NDArray[np.intp]) -> BoolArray:
    """(R,) True on the rows of measured points (m): not the ridge rows (pose -1), not the
    rotation rows of measured orientations (``row_axis`` 3..5, rad)."""
    rows = pose >= 0
    axis = getattr(problem, "row_axis", None)
    if axis is not None:
        ax = np.asarray(axis)
        rows[: ax.size] &= ax < 3
    return rows


def _solver_options(opts: RobustOptions, robust: bool) -> Any:
    cls, _ = METHODS[opts.method]
    base = opts.solver_options
    if base is None:
        o = cls()
    elif isinstance(base, Mapping):
        from . import options_from_dict

        o = options_from_dict(opts.method, base)
    else:
        o = base
    lo = loss_options(o)
    if lo is None:
        if robust:
            raise InvalidInput(
                f"method {opts.method!r} has no robust loss; use 'lm' or 'pso-lm'",
                loc=["options", "method"],
            )
        return o
    # the robust stage only has to tell the outliers apart (every flag is re-checked on the
    # plain fits that follow): a few warm-started re-weighting rounds
    changes: dict[str, Any] = (
        {
            "loss": opts.loss,
            "loss_k": opts.loss_k,
            "irls_tol": ROBUST_STAGE_TOL,
            "irls_iterations": min(lo.irls_iterations, ROBUST_STAGE_ROUNDS),
        }
        if robust
        else {"loss": "linear"}
    )
    return with_loss(o, **changes)


def asks_for_loss(options: Mapping[str, Any] | None) -> bool:
    """Whether solver options (a JSON-like mapping) choose a robust loss themselves (``loss``,
    PSO-LM's ``lm.loss`` or ``{"lm": {"loss": ...}}``): then the caller runs one solve with that
    loss instead of the default robust fit."""
    if not options:
        return False
    lm = options.get("lm")
    return "loss" in options or "lm.loss" in options or (isinstance(lm, Mapping) and "loss" in lm)


def robust_by_default(method: str, options: Mapping[str, Any] | None) -> bool:
    """Whether the default identification of ``method`` is the robust fit: yes for the
    identifiers with a robust loss (``lm``, ``pso-lm``) unless the options choose a loss
    themselves (:func:`asks_for_loss`); ``ls`` and ``pso`` run one plain solve."""
    entry = METHODS.get(method)
    if entry is None or loss_options(entry[0]()) is None:
        return False
    return not asks_for_loss(options)


def _recent_jacobian(problem: Problem) -> FloatArray | None:
    """The Jacobian the problem evaluated last (at the solver's last iterate), if it keeps one."""
    last = getattr(problem, "last_jacobian", None)
    return None if last is None else last()


def _flags(
    uh: FloatArray, seen: BoolArray, keep: BoolArray, opts: RobustOptions
) -> tuple[BoolArray, BoolArray, float, float]:
    """(point flags (m,k), pose flags (m,), scale, threshold) from studentised errors."""
    inside = uh[keep & seen]
    scale = float(np.median(inside)) / CHI3_MEDIAN if inside.size else 0.0
    scale = scale if scale > 0 else float(np.finfo(float).tiny)
    tau = opts.threshold if opts.threshold is not None else opts.threshold_k * scale
    point = seen & (np.nan_to_num(uh, nan=0.0) > tau)
    n_seen = seen.sum(axis=1)
    pose = point.sum(axis=1) > opts.pose_fraction * np.maximum(n_seen, 1)
    return point, pose, scale, tau


def robust_fit(
    problem: Problem,
    options: RobustOptions | None = None,
    *,
    progress: Any = None,
    cancel: Any = None,
) -> RobustFit:
    """Robust calibration of ``problem`` with outlier flags and re-admission (module docs).

    Every stage is warm-started from the previous one's parameters and the solver runs without
    building intermediate results; the one :class:`CalibrationResult` at the end carries the
    whole convergence history and ``timing_s`` of the whole robust fit."""
    t_start = time.perf_counter()
    opts = options or RobustOptions()
    _, fn = METHODS[opts.method]
    monitor = Monitor(progress, cancel)
    monitor.check()
    ms = problem.measurements
    pts = np.asarray(ms.points)
    seen = ~np.isnan(pts[:, :, 0])
    unknown = sorted(set(opts.exclude) - set(ms.pose_ids))
    if unknown:
        raise InvalidInput(f"exclude: unknown pose ids {unknown}", loc=["options", "exclude"])
    solve_s = 0.0

    def run(target: Problem, solver_options: Any) -> SolverOutput:
        nonlocal solve_s
        t0 = time.perf_counter()
        out = fn(target, solver_options, monitor, rng_from(opts.seed))
        solve_s += time.perf_counter() - t0
        return out

    first = run(problem, _solver_options(opts, robust=True))
    x = np.asarray(first.x, dtype=float)
    keep_all = seen.copy()
    _, uh, _ = point_scores(problem, x, keep_all, jacobian=_recent_jacobian(problem))
    point, pose, scale, tau = _flags(uh, seen, keep_all, opts)
    pose = pose | np.isin(np.asarray(ms.pose_ids), list(opts.exclude))
    robust_flagged = {
        (int(i), int(j)) for i, j in zip(*np.nonzero(point | pose[:, None] & seen), strict=True)
    }
    linear = _solver_options(opts, robust=False)
    rounds_ = _reweighting_rounds(problem, run, linear, opts, x, seen, point, pose)
    target, out, keep, point, pose, scale, tau, uh, stable, rounds = rounds_
    assert out is not None
    result = build_result(
        target, out, method=opts.method, options=linear, solve_s=solve_s, t_start=t_start
    )
    x = np.array(result.x, dtype=float)
    e = point_errors(problem, x)
    ids = tuple(ms.pose_ids)
    markers = tuple(ms.markers)
    out_poses, out_points = _flagged(ids, markers, e, uh / scale, point, pose, seen)
    excluded = seen & ~keep
    readmitted = tuple(f"{ids[i]}/{markers[j]}" for i, j in sorted(robust_flagged) if keep[i, j])
    x.flags.writeable = False
    e.flags.writeable = False
    excluded.flags.writeable = False
    # the whole robust fit, flags and scores included
    result = dataclasses.replace(result, timing_s=time.perf_counter() - t_start)
    return RobustFit(
        result=result,
        problem=problem,
        x=x,
        outlier_poses=out_poses,
        outlier_points=out_points,
        excluded=excluded,
        readmitted=readmitted,
        scale=scale,
        threshold=tau,
        weighted=ms.sigma is not None,
        errors=e,
        rounds=rounds,
        stable=stable,
    )


class _Rounds(NamedTuple):
    """The outcome of the re-weighting rounds of :func:`robust_fit`."""

    target: Problem
    output: SolverOutput
    keep: BoolArray
    point: BoolArray
    pose: BoolArray
    scale: float
    tau: float
    uh: FloatArray
    stable: bool
    rounds: int


def _reweighting_rounds(
    problem: Problem,
    run: Callable[[Problem, Any], SolverOutput],
    linear: Any,
    opts: RobustOptions,
    x: FloatArray,
    seen: BoolArray,
    point: BoolArray,
    pose: BoolArray,
) -> _Rounds:
    """Step 2–3 of the module docs: the plain fit on the points not flagged, re-flagging all
    points at each fit, until the flags no longer change (or cycle, or ``max_rounds``)."""
    history: list[tuple[frozenset[tuple[int, int]], frozenset[int]]] = []
    out: SolverOutput | None = None
    target: Problem = problem
    keep = seen & ~point & ~pose[:, None]
    stable = False
    rounds = 0
    scale = tau = 0.0
    uh = np.zeros(seen.shape)
    for rounds in range(1, opts.max_rounds + 1):
        target = MaskedProblem(problem, keep, start=x, start_jacobian=_recent_jacobian(problem))
        out = run(target, linear)
        target.start_jacobian = None  # the result's covariance: the Jacobian at its own x
        x = np.asarray(out.x, dtype=float)
        _, uh, _ = point_scores(problem, x, keep, jacobian=_recent_jacobian(problem))
        point, pose, scale, tau = _flags(uh, seen, keep, opts)
        new_keep = seen & ~point & ~pose[:, None]
        state = (
            frozenset((int(i), int(j)) for i, j in zip(*np.nonzero(point), strict=True)),
            frozenset(int(i) for i in np.flatnonzero(pose)),
        )
        if np.array_equal(new_keep, keep):
            stable = True
            break
        if state in history or rounds == opts.max_rounds:
            # cycling between flag sets, or out of rounds: keep the last fit and its flags
            break
        history.append(state)
        keep = new_keep
    assert out is not None
    return _Rounds(target, out, keep, point, pose, scale, tau, uh, stable, rounds)


def _flagged(
    ids: tuple[str, ...],
    markers: tuple[str, ...],
    e: FloatArray,
    score: FloatArray,
    point: BoolArray,
    pose: BoolArray,
    seen: BoolArray,
) -> tuple[tuple[FlaggedPose, ...], tuple[FlaggedPoint, ...]]:
    """The outlier poses (with every seen marker's error, m) and the outlier points of other
    poses (error m, score in units of the robust scale)."""
    k = seen.shape[1]
    out_poses = tuple(
        FlaggedPose(
            pose_id=ids[i],
            index=int(i),
            errors={markers[j]: float(e[i, j]) for j in range(k) if seen[i, j]},
            markers=tuple(markers[j] for j in range(k) if point[i, j]),
        )
        for i in np.flatnonzero(pose)
    )
    out_points = tuple(
        FlaggedPoint(
            pose_id=ids[i],
            index=int(i),
            marker=markers[j],
            error=float(e[i, j]),
            score=float(score[i, j]),
        )
        for i, j in zip(*np.nonzero(point & ~pose[:, None]), strict=True)
    )
    return out_poses, out_points


def inject_blunders(
    points: FloatArray,
    poses: Sequence[int],
    size: float,
    rng: np.random.Generator,
) -> FloatArray:
    """Copy of ``points (m, k, 3)`` with every marker of ``poses`` moved by ``size`` (m) in a
    random direction (a blunder: wrong target, bumped tracker)."""
    out = np.array(points, dtype=float)
    for i in poses:
        d = rng.normal(size=3)
        out[i] += size * d / np.linalg.norm(d)
    return out
