"""From a solver's output to a :class:`~kinecal.calib.identify.result.CalibrationResult`
(:func:`build_result`): per-point errors and residuals, the parameter covariance (σ² (JᵀJ)⁻¹ on
the free parameters, SI), the statistics before and after and, with measured orientations, the
rotation errors before and after and the identified marker frames.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from .base import (
    BoolArray,
    FloatArray,
    MeasurementsLike,
    Problem,
    SolverOutput,
    gram,
    residual_layout,
)
from .irls import outlier_flags
from .iso9283 import AccuracyTest, accuracy_test, group_visits
from .metrics import error_statistics, point_errors
from .options import Options, loss_options, options_to_dict
from .result import CalibrationResult, ParameterResult, Statistics
from .rotation_result import identified_marker_rotations, rotation_statistics
from .verdict import assess


def _errors(problem: Problem, x: FloatArray, ms: MeasurementsLike) -> FloatArray:
    """(m, k, 3) predicted − measured (m, NaN unseen); uses the problem's cached evaluators
    (``problem.errors``) when it has them."""
    fast = getattr(problem, "errors", None)
    if fast is not None:
        if ms is problem.measurements:
            return np.asarray(fast(x), dtype=float)
        return np.asarray(fast(x, ms), dtype=float)
    pred = np.asarray(problem.predict(x, np.asarray(ms.q)))
    return point_errors(pred, np.asarray(ms.points))


def _residuals_from_errors(problem: Problem, x: FloatArray, errors: FloatArray) -> FloatArray:
    """``problem.residuals(x)`` (R,) taken from the training errors (m, k, 3) when every row is
    a measurement row (pose-major, marker, axis x y z); else evaluated."""
    pose, marker = residual_layout(problem)
    if pose.size == 0 or np.any(pose < 0) or pose.size % 3:
        return np.asarray(problem.residuals(x), dtype=float)
    axis = getattr(problem, "row_axis", None)
    ax = np.tile(np.arange(3), pose.size // 3) if axis is None else np.asarray(axis)
    if ax.size and int(ax.max()) > 2:  # rotation rows of measured orientations
        return np.asarray(problem.residuals(x), dtype=float)
    return np.asarray(errors, dtype=float)[pose, marker, ax]


def _spd_inverse(N: FloatArray) -> FloatArray:
    """Inverse of a symmetric positive semi-definite matrix: Cholesky when it is definite (the
    free set is the identifiable one), else the pseudo-inverse. (LAPACK's multithreaded
    eigen/SVD routines are ~100x slower than Cholesky on small matrices on a loaded machine.)"""
    try:
        L = np.linalg.cholesky(N)
        if np.min(np.abs(np.diag(L))) > 1e-7 * np.max(np.abs(np.diag(L))):
            Li = np.linalg.inv(L)
            return np.asarray(Li.T @ Li, dtype=float)
    except np.linalg.LinAlgError:
        pass
    return np.asarray(np.linalg.pinv(N, rcond=1e-12, hermitian=True), dtype=float)


def covariance(
    problem: Problem,
    x: FloatArray,
    robust_weights: FloatArray | None = None,
    residuals: FloatArray | None = None,
) -> tuple[FloatArray, float | None, str]:
    """``(cov (p, p), sigma, source)`` of the free parameters at ``x`` (module docstring);
    ``residuals``: ``problem.residuals(x)`` when already computed."""
    free = np.flatnonzero(np.asarray(problem.free, dtype=bool))
    w = np.asarray(problem.weights, dtype=float)
    if robust_weights is not None:
        w = w * np.sqrt(robust_weights)
    J = np.asarray(problem.jacobian(x), dtype=float)[:, free] * w[:, None]
    r0 = problem.residuals(x) if residuals is None else residuals
    r = np.asarray(r0, dtype=float) * w
    R, p = J.shape
    d = np.linalg.norm(J, axis=0)
    d = np.where(d > 0, d, 1.0)
    Js = J / d
    cov_s = _spd_inverse(gram(Js))
    cov = cov_s / np.outer(d, d)
    sig = problem.measurements.sigma
    if sig is not None:
        # weights are ∝ 1/σ (any normalisation): a weighted residual w·r has the standard
        # deviation σ_ref = w·σ (the same for every row), so cov = σ_ref² (JᵀWJ)⁻¹.
        pose, marker = residual_layout(problem)
        axis = getattr(problem, "row_axis", None)
        meas = pose >= 0  # point rows (rotation rows have their own σ, the same w·σ)
        if axis is not None:
            meas[: len(axis)] &= np.asarray(axis) < 3
        w0 = np.asarray(problem.weights, dtype=float)[meas]
        sigma_rows = np.asarray(sig, dtype=float)[pose[meas], marker[meas]]
        s_ref = float(np.median(w0 * sigma_rows))
        return s_ref**2 * cov, s_ref, "given"
    dof = R - p
    s2 = float(r @ r) / dof if dof > 0 else float("nan")
    return s2 * cov, math.sqrt(s2) if math.isfinite(s2) else None, "estimated"


def _parameter_results(
    problem: Problem, x: FloatArray, free: BoolArray, cov: FloatArray
) -> list[ParameterResult]:
    """Per parameter: nominal, identified value (free and identifiable ones), delta and the
    standard deviation from the covariance of the free parameters (SI)."""
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    unident = set(problem.identifiability.unidentifiable)
    free_idx = {int(i): j for j, i in enumerate(np.flatnonzero(free))}
    params = []
    for i, spec in enumerate(problem.parameters):
        delta = float(x[i])
        params.append(
            ParameterResult(
                name=spec.name,
                group=spec.group,
                unit=spec.unit,
                nominal=float(spec.nominal),
                identified=(
                    float(spec.nominal) + delta
                    if bool(free[i]) and spec.name not in unident
                    else None
                ),
                delta=delta,
                std=float(std[free_idx[i]]) if i in free_idx and spec.name not in unident else None,
                identifiable=spec.name not in unident,
                estimated=bool(free[i]),
            )
        )
    return params


def build_result(
    problem: Problem,
    out: SolverOutput,
    *,
    method: str,
    options: Options,
    solve_s: float,
    t_start: float,
) -> CalibrationResult:
    """Assemble a :class:`CalibrationResult` from a solver's output."""
    x = np.array(out.x, dtype=float)
    x.flags.writeable = False
    x0 = np.asarray(problem.x0, dtype=float)
    free = np.asarray(problem.free, dtype=bool)
    ms = problem.measurements
    val = problem.validation
    res = _errors(problem, x, ms)
    res0 = _errors(problem, x0, ms)
    r_x = _residuals_from_errors(problem, x, res)
    r_x0 = _residuals_from_errors(problem, x0, res0)
    cov, sigma, source = covariance(problem, x, out.robust_weights, r_x)
    params = _parameter_results(problem, x, free, cov)
    stats = Statistics(
        train_before=error_statistics(res0),
        train_after=error_statistics(res),
        validation_before=error_statistics(_errors(problem, x0, val)) if val is not None else None,
        validation_after=error_statistics(_errors(problem, x, val)) if val is not None else None,
    )
    loss = loss_options(options)
    outlier_k = 5.0 if loss is None else float(loss.outlier_k)
    flags = outlier_flags(problem, x, outlier_k, residuals=r_x)
    flags.flags.writeable = False
    pts = np.asarray(ms.points)
    res = np.array(res, dtype=float)
    res.flags.writeable = False
    weighted = ms.sigma is not None
    n_poses = max(1, pts.shape[0])
    w = np.asarray(problem.weights, dtype=float)

    def cost(r: FloatArray) -> float:
        wr = w * r
        return float(wr @ wr) / n_poses

    cov.flags.writeable = False
    names = problem.names
    result = CalibrationResult(
        method=method,
        status=out.status,
        message=out.message,
        x=x,
        parameters=tuple(params),
        free_names=tuple(names[i] for i in np.flatnonzero(free)),
        covariance=cov,
        sigma=sigma,
        sigma_source=source,
        statistics=stats,
        pose_ids=tuple(ms.pose_ids),
        residuals=res,
        outliers=flags,
        markers=tuple(ms.markers),
        identifiability=problem.identifiability,
        history=out.history,
        iterations=out.iterations,
        cost_before=cost(r_x0),
        cost_after=cost(r_x),
        cost_unit="m^2 (weighted, weights RMS 1)" if weighted else "m^2",
        options=options_to_dict(options),
        timing_s=time.perf_counter() - t_start,
        solve_s=solve_s,
        problem=problem,
        accuracy_test=_accuracy_test(problem, x0, x, val),
        rotation_statistics=rotation_statistics(problem, x0, x),
        marker_rotations=identified_marker_rotations(problem, x),
    )
    return replace(result, verdict=assess(result))


def _accuracy_test(
    problem: Problem, x0: FloatArray, x: FloatArray, val: MeasurementsLike | None
) -> AccuracyTest | None:
    """The ISO 9283-style test of the validation poses visited more than once, None when no
    validation pose is repeated: commanded positions of the nominal model (``x0``) and of the
    calibrated one (``x``), in the measurement frame."""
    if val is None:
        return None
    q = np.asarray(val.q, dtype=float)
    if not any(len(g) > 1 for g in group_visits(q)):
        return None
    pts = np.asarray(val.points, dtype=float)
    return accuracy_test(
        q,
        pts,
        pts + _errors(problem, x0, val),
        pts + _errors(problem, x, val),
        pose_ids=list(val.pose_ids),
        markers=list(val.markers),
    )
