"""Position-only inverse kinematics for sampling plans: damped least squares, batched.

The solver finds joint configurations that put a tool point (``p_tool``, tool frame, m) on target
positions (base frame, m); the tool orientation is free. It is a Levenberg-style damped least
squares iteration on the 3 × n position Jacobian,

    Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ (p_target − p(q)),

run for every target and every restart at once (one batch of ``targets × restarts`` rows; no
Python loop over targets). Joint limits are kept by projection after every step; λ halves after
a step that lowers the error and grows after one that does not (the step is then rejected).
Restarts are staged (``first_stage`` seeds for every target, the rest only for targets still
unsolved) and a row that stalls far from its target stops early. Among the restarts that reach
the target, the one with the largest manipulability
``w = sqrt(det(J Jᵀ))`` (m³ for an all-revolute arm) is kept; a target is *reachable* only if it
is met within ``tolerance`` (m) and ``w`` is at least the threshold. Every reachable answer is
checked again with Pinocchio forward kinematics (:meth:`RobotModel.positions`), and so are the
other good restarts, kept as alternative solutions (``IKResult.solutions`` / ``solved``).

Kinematics in the loop use :class:`BatchedChain`, a vectorised numpy evaluation of the documented
chain ``Π_i [T_parent_joint_i · Joint_i(q_i)] · T_last_tool`` (tested against Pinocchio's
``RobotModel.positions`` / ``position_jacobian``). ``kinematics="pinocchio"`` runs the loop on the
model's own Pinocchio Jacobians instead (slower: Pinocchio has no batch API).

Seeds are drawn from ``numpy.random.default_rng(seed)``: the same call gives the same answer.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar, Literal

import numpy as np
from numpy.typing import NDArray

from ..arrays import read_only
from ..errors import InvalidInput
from ..option import check, option

if TYPE_CHECKING:  # pragma: no cover
    from .model import RobotModel

FloatArray = NDArray[np.float64]

#: Reasons an IK answer is not reachable.
REASONS = ("", "no-convergence", "singular", "fk-check")
#: Largest number of IK seeds per target (each is a row of every batched iteration).
MAX_RESTARTS = 1_000


@dataclass(frozen=True)
class IKOptions:
    """Options of :func:`solve_positions` (lengths in m, angles in rad).

    - ``tolerance``: a target counts as reached when ``|p(q) − target| ≤ tolerance`` (m).
    - ``restarts``: seeds per target (the first seed is the mid-range configuration when
      ``include_mid_seed``, the others uniform within the joint limits).
    - ``max_iterations``: damped-least-squares iterations per batch.
    - ``damping``: initial λ (m); ``damping_min`` / ``damping_max`` bound it (m); a row whose λ
      exceeds ``damping_max`` has stalled and stops.
    - ``max_step``: largest joint step per iteration (rad, or m for prismatic joints).
    - ``min_manipulability``: absolute threshold on ``sqrt(det(J Jᵀ))`` (m³ for revolute arms);
      ``None`` = ``relative_manipulability`` × the median manipulability of ``reference_samples``
      random configurations of the robot (a scale-free default: 2 % of a typical pose).
    - ``first_stage``: restarts tried first for every target; the rest only where none of
      those reached the target above the manipulability threshold.
    - ``check_tolerance``: the Pinocchio FK check of a reachable answer must agree to this (m).
    - ``kinematics``: ``"batched"`` (vectorised numpy chain, default) or ``"pinocchio"``.
    """

    LOC: ClassVar[tuple[str, ...]] = ("ik",)

    tolerance: float = option(1e-7, doc="a target is reached within this", unit="m", gt=0, le=1)
    restarts: int = option(8, doc="seeds per target", ge=1, le=MAX_RESTARTS)
    max_iterations: int = option(
        200, doc="damped-least-squares iterations per batch", ge=1, le=100_000
    )
    damping: float = option(1e-2, doc="initial damping λ", unit="m", gt=0, le=1e6)
    damping_min: float = option(1e-6, doc="smallest damping", unit="m", gt=0, le=1e6)
    damping_max: float = option(
        1e3, doc="a row whose damping exceeds this has stalled", unit="m", gt=0, le=1e12
    )
    max_step: float = option(
        0.5, doc="largest joint step per iteration (rad; m if prismatic)", gt=0, le=1e3
    )
    min_manipulability: float | None = option(
        None,
        doc="absolute manipulability threshold (m³ for revolute arms); null: relative",
        ge=0,
        le=1e9,
    )
    relative_manipulability: float = option(
        0.02, doc="threshold as a fraction of the median manipulability", ge=0, le=1
    )
    reference_samples: int = option(
        2000, doc="random configurations for the median manipulability", ge=10, le=1_000_000
    )
    include_mid_seed: bool = option(True, doc="the first seed is the mid-range configuration")
    first_stage: int = option(3, doc="restarts tried first for every target", ge=1, le=MAX_RESTARTS)
    check_tolerance: float = option(
        1e-6, doc="the Pinocchio FK check must agree to this", unit="m", gt=0, le=1
    )
    kinematics: Literal["batched", "pinocchio"] = option(
        "batched", doc="the chain evaluation: vectorised numpy or Pinocchio"
    )

    def __post_init__(self) -> None:
        check(self)
        relations = {
            "check_tolerance": self.check_tolerance >= self.tolerance,
            "damping_min": self.damping_min <= self.damping <= self.damping_max,
        }
        for name, ok in relations.items():
            if not ok:
                raise InvalidInput(
                    f"IK option {name}={getattr(self, name)!r} is out of range", loc=("ik", name)
                )


@dataclass(frozen=True)
class IKResult:
    """Answers of :func:`solve_positions` for M targets (SI: m, rad).

    ``q`` (M, n): the kept configuration (for an unreachable target: the closest approach found,
    within limits); ``positions`` (M, 3): its tool point by Pinocchio FK (base frame, m);
    ``errors`` (M,): distance to the target (m); ``reachable`` (M,) bool; ``manipulability``
    (M,): ``sqrt(det(J Jᵀ))`` at ``q``; ``reasons``: ``""`` when reachable, else
    ``"no-convergence"`` (no restart met the tolerance), ``"singular"`` (met only below the
    manipulability threshold) or ``"fk-check"`` (the Pinocchio check disagreed);
    ``min_manipulability``: the threshold used; ``iterations``: DLS iterations run;
    ``tolerance``: the convergence tolerance used (m).
    """

    q: FloatArray
    positions: FloatArray
    errors: FloatArray
    reachable: NDArray[np.bool_]
    manipulability: FloatArray
    reasons: tuple[str, ...]
    min_manipulability: float
    iterations: int
    tolerance: float
    #: (M, R, n) every restart's final configuration and (M, R) which of them reached the
    #: target above the threshold (other IK solutions, e.g. other elbow / wrist branches).
    solutions: FloatArray | None = None
    solved: NDArray[np.bool_] | None = None

    def take(self, rows: slice | NDArray[np.int64]) -> IKResult:
        """The answers of a subset of the targets."""
        return IKResult(
            q=read_only(self.q[rows]),
            positions=read_only(self.positions[rows]),
            errors=read_only(self.errors[rows]),
            reachable=read_only(self.reachable[rows]),
            manipulability=read_only(self.manipulability[rows]),
            reasons=tuple(np.asarray(self.reasons, dtype=object)[rows].tolist()),
            min_manipulability=self.min_manipulability,
            iterations=self.iterations,
            tolerance=self.tolerance,
            solutions=None if self.solutions is None else read_only(self.solutions[rows]),
            solved=None if self.solved is None else read_only(self.solved[rows]),
        )


def chain_arrays(model: RobotModel) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """The documented chain data of ``model`` as arrays: joint placements ``T_parent_joint``
    (n, 4, 4), unit joint axes (n, 3) and which joints are revolute (n,)."""
    T_parent = np.stack([np.asarray(j.T_parent_joint, dtype=float) for j in model.joints])
    axes = np.stack([np.asarray(j.axis, dtype=float) for j in model.joints])
    revolute = np.array([j.kind == "revolute" for j in model.joints], dtype=bool)
    return T_parent, axes / np.linalg.norm(axes, axis=1, keepdims=True), revolute


def forward_start(
    q: FloatArray, n: int
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """The start of a batched forward pass over joint values q (B, n): ``(q as (B, n) floats,
    rotations (B, 3, 3) = I, positions (B, 3) = 0, joint origins (B, n, 3) and world joint axes
    (B, n, 3) to fill)``."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    B = q.shape[0]
    R = np.broadcast_to(np.eye(3), (B, 3, 3)).copy()
    return q, R, np.zeros((B, 3)), np.empty((B, n, 3)), np.empty((B, n, 3))


class BatchedChain:
    """Vectorised numpy kinematics of a :class:`RobotModel` chain (base frame, SI).

    Uses only the documented chain data (``joints[i].T_parent_joint``, ``axis``, ``kind`` and
    ``T_last_tool``), so it can be checked against Pinocchio (``RobotModel.positions`` and
    ``position_jacobian``) in a test.
    """

    def __init__(self, model: RobotModel) -> None:
        self.n = int(model.n_dof)
        self.T_parent, self.axes, self.revolute = chain_arrays(model)
        self.T_last_tool = np.asarray(model.T_last_tool, dtype=float)

    def evaluate(
        self, q: FloatArray, p_tool: FloatArray | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """Tool point positions (B, 3) and position Jacobians (B, 3, n), base frame, m."""
        q, R, t, origins, axes_w = forward_start(q, self.n)
        for i in range(self.n):
            Tp = self.T_parent[i]
            t = t + R @ Tp[:3, 3]
            R = R @ Tp[:3, :3]
            u = self.axes[i]
            origins[:, i] = t
            axes_w[:, i] = R @ u
            qi = q[:, i]
            if not self.revolute[i]:
                t = t + qi[:, None] * axes_w[:, i]
                continue
            c, s = np.cos(qi)[:, None], np.sin(qi)[:, None]
            if u[2] == 1.0:  # rotation about local z: mix the first two columns
                c0, c1 = R[:, :, 0].copy(), R[:, :, 1]
                R[:, :, 0] = c * c0 + s * c1
                R[:, :, 1] = c * c1 - s * c0
            else:
                K = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
                R = R + s[:, :, None] * (R @ K) + (1.0 - c)[:, :, None] * (R @ (K @ K))
        Tl = self.T_last_tool
        p_local = Tl[:3, 3] + (
            Tl[:3, :3] @ (np.zeros(3) if p_tool is None else np.asarray(p_tool, dtype=float))
        )
        p = t + R @ p_local
        lever = p[:, None, :] - origins
        rev = np.cross(axes_w, lever)
        J = np.where(self.revolute[None, :, None], rev, axes_w).transpose(0, 2, 1)
        return p, np.ascontiguousarray(J)


def manipulability(J: FloatArray) -> FloatArray:
    """``sqrt(det(J Jᵀ))`` of position Jacobians J (B, 3, n); 0 where rank-deficient."""
    JJt = J @ J.transpose(0, 2, 1)
    det = np.linalg.det(JJt)
    return np.sqrt(np.clip(det, 0.0, None))


def reference_manipulability(
    model: RobotModel, *, samples: int = 2000, seed: int = 0, p_tool: FloatArray | None = None
) -> float:
    """Median manipulability (m³ for revolute arms) of ``samples`` seeded random configurations."""
    rng = np.random.default_rng(seed)
    q = np.asarray(model.random_configurations(samples, rng), dtype=float)
    _, J = BatchedChain(model).evaluate(q, p_tool)
    return float(np.median(manipulability(J)))


def _kinematics(model: RobotModel, options: IKOptions, p_tool: FloatArray | None):
    if options.kinematics == "batched":
        chain = BatchedChain(model)

        def kin(q: FloatArray) -> tuple[FloatArray, FloatArray]:
            return chain.evaluate(q, p_tool)

    else:

        def kin(q: FloatArray) -> tuple[FloatArray, FloatArray]:
            q2 = np.atleast_2d(q)
            p = np.asarray(model.positions(q2, p_tool), dtype=float).reshape(-1, 3)
            J = np.asarray(model.position_jacobian(q2, p_tool), dtype=float)
            return p, J.reshape(-1, 3, q2.shape[1])

    return kin


def joint_limits(model: RobotModel) -> tuple[FloatArray, FloatArray]:
    """(lower (n,), upper (n,)) joint limits, rad / m."""
    lower = np.asarray(model.lower, dtype=float)
    upper = np.asarray(model.upper, dtype=float)
    return lower, upper


def _seeds(
    model: RobotModel, count: int, restarts: int, rng: np.random.Generator, mid: bool
) -> FloatArray:
    """(count * restarts, n) seeds, target-major: rows r*? are grouped per target."""
    lower, upper = joint_limits(model)
    n = lower.shape[0]
    seeds = np.asarray(model.random_configurations(count * restarts, rng), dtype=float)
    seeds = seeds.reshape(count, restarts, n)
    if mid:
        lo = np.where(np.isfinite(lower), lower, -np.pi)
        hi = np.where(np.isfinite(upper), upper, np.pi)
        seeds[:, 0, :] = 0.5 * (lo + hi)
    return seeds.reshape(count * restarts, n)


def dls(
    kin,
    targets: FloatArray,
    q0: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    options: IKOptions,
) -> tuple[FloatArray, FloatArray, int]:
    """Batched damped least squares from q0 (B, n) towards targets (B, 3).

    Returns the final configurations (B, n), their errors (B,) in m and the iterations run.
    """
    Q = np.clip(np.array(q0, dtype=float), lower, upper)
    P, J = kin(Q)
    E = targets - P
    err = np.linalg.norm(E, axis=1)
    lam = np.full(Q.shape[0], options.damping)
    alive = np.ones(Q.shape[0], dtype=bool)
    err_mark = err.copy()
    eye3 = np.eye(3)
    it = 0
    for it in range(1, options.max_iterations + 1):
        if it % 10 == 0:
            # a row that is far from its target and gained < 1 % in 10 iterations has stalled
            # (converging to a closest approach): stop it; restarts cover other basins
            alive &= ~((err > 1e3 * options.tolerance) & (err > 0.99 * err_mark))
            err_mark = err.copy()
        active = np.flatnonzero(alive & (err > options.tolerance) & (lam <= options.damping_max))
        if active.size == 0:
            break
        Ja, Ea, la = J[active], E[active], lam[active]
        A = Ja @ Ja.transpose(0, 2, 1) + (la**2)[:, None, None] * eye3
        y = np.linalg.solve(A, Ea[:, :, None])[:, :, 0]
        dq = np.einsum("bij,bi->bj", Ja, y)
        big = np.max(np.abs(dq), axis=1)
        scale = np.where(big > options.max_step, options.max_step / np.maximum(big, 1e-300), 1.0)
        Qn = np.clip(Q[active] + dq * scale[:, None], lower, upper)
        Pn, Jn = kin(Qn)
        En = targets[active] - Pn
        errn = np.linalg.norm(En, axis=1)
        ok = errn < err[active]
        acc = active[ok]
        Q[acc], J[acc], E[acc], err[acc] = Qn[ok], Jn[ok], En[ok], errn[ok]
        lam[acc] = np.maximum(lam[acc] * 0.5, options.damping_min)
        rej = active[~ok]
        lam[rej] = lam[rej] * 3.0
    return Q, err, it


def _staged_restarts(
    kin,  # the (positions, jacobians) function of _kinematics
    targets: FloatArray,
    q0: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    options: IKOptions,
    w_min: float,
) -> tuple[FloatArray, FloatArray, FloatArray, int]:
    """Damped least squares from the seeds ``q0`` (M, R, n) in two stages: the first
    ``options.first_stage`` seeds of every target, then the remaining seeds only for the targets
    without a good answer yet. Returns (Q (M, R, n), error (M, R) m, manipulability (M, R),
    iterations); seeds never run keep error inf."""
    M, R, n = q0.shape
    Q = np.array(q0)
    err = np.full((M, R), np.inf)
    w = np.zeros((M, R))
    iterations = 0
    first = min(R, options.first_stage)
    todo = np.arange(M)
    for cols in (np.arange(first), np.arange(first, R)):
        if todo.size == 0 or cols.size == 0:
            continue
        seeds_s = q0[np.ix_(todo, cols)].reshape(-1, n)
        tg = np.repeat(targets[todo], cols.size, axis=0)
        Qs, es, its = dls(kin, tg, seeds_s, lower, upper, options)
        iterations += its
        _, Js = kin(Qs)
        Q[np.ix_(todo, cols)] = Qs.reshape(todo.size, cols.size, n)
        err[np.ix_(todo, cols)] = es.reshape(todo.size, cols.size)
        w[np.ix_(todo, cols)] = manipulability(Js).reshape(todo.size, cols.size)
        solved = np.any((err <= options.tolerance) & (w >= w_min), axis=1)
        todo = np.flatnonzero(~solved)
    return Q, err, w, iterations


def _no_targets(n: int, w_min: float, options: IKOptions) -> IKResult:
    """The IK result of no targets (empty arrays of the right shapes)."""
    return IKResult(
        q=read_only(np.zeros((0, n))),
        positions=read_only(np.zeros((0, 3))),
        errors=read_only(np.zeros(0)),
        reachable=read_only(np.zeros(0, dtype=bool)),
        manipulability=read_only(np.zeros(0)),
        reasons=(),
        min_manipulability=w_min,
        iterations=0,
        tolerance=options.tolerance,
    )


def _reasons(
    reachable: NDArray[np.bool_], best_good: NDArray[np.bool_], met: NDArray[np.bool_]
) -> list[str]:
    """Why each target is unreachable ("" when reachable): the chosen solution failed the
    Pinocchio check (``fk-check``), every converged restart was singular (``singular``), or
    none converged (``no-convergence``)."""
    reasons: list[str] = []
    for i in range(reachable.shape[0]):
        if reachable[i]:
            reasons.append("")
        elif best_good[i]:
            reasons.append("fk-check")
        elif met[i].any():
            reasons.append("singular")
        else:
            reasons.append("no-convergence")
    return reasons


def solve_positions(
    model: RobotModel,
    targets: FloatArray,
    *,
    p_tool: FloatArray | None = None,
    options: IKOptions | None = None,
    seed: int = 0,
    seeds: FloatArray | None = None,
) -> IKResult:
    """Position-only IK for every target (M, 3) in the base frame (m).

    ``p_tool`` (3,) is the tool-frame point (m) to place (default: the tool frame origin).
    ``seeds`` (M, R, n) overrides the random restarts. Deterministic for a given ``seed``.
    """
    options = options or IKOptions()
    targets = np.atleast_2d(np.asarray(targets, dtype=float))
    if targets.ndim != 2 or targets.shape[1] != 3 or not np.all(np.isfinite(targets)):
        raise InvalidInput("IK targets must be a finite (M, 3) array in m", loc=("targets",))
    M = targets.shape[0]
    lower, upper = joint_limits(model)
    n = lower.shape[0]
    rng = np.random.default_rng(seed)
    if options.min_manipulability is None:
        w_min = options.relative_manipulability * reference_manipulability(
            model, samples=options.reference_samples, seed=seed, p_tool=p_tool
        )
    else:
        w_min = float(options.min_manipulability)
    if M == 0:
        return _no_targets(n, w_min, options)
    if seeds is None:
        q0 = _seeds(model, M, options.restarts, rng, options.include_mid_seed)
        q0 = q0.reshape(M, options.restarts, n)
    else:
        q0 = np.asarray(seeds, dtype=float)
        if q0.ndim != 3 or q0.shape[0] != M or q0.shape[2] != n:
            raise InvalidInput(f"IK seeds must be (M={M}, R, n={n})", loc=("seeds",))
    kin = _kinematics(model, options, p_tool)
    Q, err, w, iterations = _staged_restarts(kin, targets, q0, lower, upper, options, w_min)
    met = err <= options.tolerance
    good = met & (w >= w_min)
    # Pick: among good restarts the largest manipulability; else among met the largest w;
    # else the closest approach.
    score = np.where(good, 2.0 + w, np.where(met, 1.0 + w / (1.0 + w), -err))
    best = np.argmax(score, axis=1)
    rows = np.arange(M)
    q_best = Q[rows, best].copy()
    cont = np.array([bool(getattr(j, "continuous", False)) for j in model.joints], dtype=bool)
    if cont.any():
        q_best[:, cont] = (q_best[:, cont] + np.pi) % (2.0 * np.pi) - np.pi
        Q[:, :, cont] = (Q[:, :, cont] + np.pi) % (2.0 * np.pi) - np.pi
    # the other good restarts are kept as alternative solutions, checked by Pinocchio too
    good0 = good.copy()
    alt = np.argwhere(good)
    if alt.size:
        p_alt = np.asarray(model.positions(Q[alt[:, 0], alt[:, 1]], p_tool), dtype=float)
        e_alt = np.linalg.norm(p_alt.reshape(-1, 3) - targets[alt[:, 0]], axis=1)
        good[alt[:, 0], alt[:, 1]] = e_alt <= options.check_tolerance
    p_check = np.asarray(model.positions(q_best, p_tool), dtype=float).reshape(M, 3)
    e_check = np.linalg.norm(p_check - targets, axis=1)
    reachable = good0[rows, best] & (e_check <= options.check_tolerance)
    reasons = _reasons(reachable, good0[rows, best], met)
    return IKResult(
        q=read_only(q_best),
        positions=read_only(p_check),
        errors=read_only(e_check),
        reachable=read_only(reachable),
        manipulability=read_only(w[rows, best]),
        reasons=tuple(reasons),
        min_manipulability=w_min,
        iterations=iterations,
        tolerance=options.tolerance,
        solutions=read_only(Q),
        solved=read_only(good & reachable[:, None]),
    )
