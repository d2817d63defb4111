"""Classical linearised least squares: undamped Gauss–Newton on the identification Jacobian.

``Δx = −J⁺ e`` on the free, weighted, column-scaled Jacobian (SVD pseudo-inverse with relative
cut-off ``rcond``), repeated until the cost stops changing. No damping and no line search: this
is the baseline the paper compares with, and it can diverge far from the solution (status
``"diverged"``: the best iterate is returned).
"""

from __future__ import annotations

import numpy as np

from .base import FreeView, Monitor, Problem, SolverOutput, gram
from .options import LSOptions


def _gauss_newton_step(Js: np.ndarray, wr: np.ndarray, rcond: float) -> np.ndarray:
    """``−Js⁺ e`` by the normal equations (Cholesky) when well conditioned, else SVD."""
    N = gram(Js)
    try:
        L = np.linalg.cholesky(N)
        dg = np.abs(np.diag(L))
        if np.min(dg) > np.sqrt(rcond) * np.max(dg):
            y = np.linalg.solve(L, -(Js.T @ wr))
            return np.asarray(np.linalg.solve(L.T, y))
    except np.linalg.LinAlgError:
        pass
    return np.asarray(np.linalg.lstsq(Js, -wr, rcond=rcond)[0])


def solve_ls(
    problem: Problem, opts: LSOptions, monitor: Monitor, rng: np.random.Generator
) -> SolverOutput:
    """The ``ls`` identifier."""
    del rng
    view = FreeView(problem)
    z = view.z0
    wr = view.wres(z)
    f = view.objective(wr)
    best_z, best_f = z, f
    status, reason = "max-iterations", f"reached max_iterations = {opts.max_iterations}"
    it = 0
    for it in range(1, opts.max_iterations + 1):
        J = view.wjac(z)
        d = np.linalg.norm(J, axis=0)
        d = np.where(d > 0, d, 1.0)
        s = _gauss_newton_step(J / d, wr, opts.rcond)
        z = z + s / d
        wr = view.wres(z)
        f_new = view.objective(wr)
        monitor.step("ls", it, f_new)
        if not np.isfinite(f_new):
            status, reason = "diverged", "non-finite cost"
            break
        if f_new < best_f:
            best_z, best_f = z, f_new
        rel = abs(f - f_new) / max(f, 1e-300)
        small = float(np.linalg.norm(s)) <= opts.xtol * (float(np.linalg.norm(d * z)) + opts.xtol)
        if f_new > 10.0 * best_f and it > 2:
            status, reason = "diverged", "cost grew tenfold over the best iterate"
            break
        f = f_new
        if rel < opts.ftol or small:
            status = "converged"
            reason = "relative cost change below ftol" if rel < opts.ftol else "step below xtol"
            break
    return SolverOutput(
        x=view.full(best_z),
        status=status,
        message=f"ls: {reason} after {it} Gauss-Newton steps",
        iterations=it,
        history=tuple(monitor.history),
    )
