"""Target compensation: joint values that put the *real* (calibrated) arm's tool on targets.

Most industrial controllers never load a corrected robot model; they are sent joint values
computed on it instead ("filter programs"). Given the nominal model, the calibrated model and
targets, :func:`compensate` returns, per target, the joint values ``q`` for which the calibrated
model puts the tool point (``p_tool``, tool frame) on the target, found by damped Newton steps
seeded from the nominal solution, so the arm stays on the nominal program's branch (elbow,
wrist and shoulder configuration) and a joint never jumps by a turn.

Targets are either

- joint configurations of a program taught on the nominal model (:func:`targets_from_joints`:
  the target is where the *nominal* model puts the tool, position and orientation), or
- Cartesian tool points (m), with or without orientation (rotation matrices), in the robot base
  frame (:func:`targets_from_points`; tracker-frame points are mapped with the calibration's
  ``T_tracker_base`` first), seeded by given joint values or by position IK on the nominal model.

Every step is vectorised over targets (:class:`PoseChain`); 10,000 targets take a fraction of a
second. A target the calibrated arm cannot reach within the tolerance (outside the workspace,
at a singularity, beyond a joint limit) is reported with its residual and a reason, never
returned as if it were reached. SI throughout: m, rad.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import NDArray

from .arrays import read_only
from .errors import InvalidInput
from .pose_chain import PoseChain, rotation_log
from .robot.ik import joint_limits

if TYPE_CHECKING:
    from .robot.model import RobotModel

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Upper bound on the number of targets of one call (memory: ~1 kB per target and iteration).
MAX_TARGETS = 200_000
#: A configuration whose weighted Jacobian has singular values below this ratio (smallest /
#: largest) is reported ``"singular"`` when its target is missed.
SINGULAR_RATIO = 0.02


@dataclass(frozen=True)
class CompensationOptions:
    """Options of :func:`compensate` (SI).

    - ``tolerance_m``: a target is reached when the calibrated model's tool point is within this
      distance of it (default 1 µm, far below any tracker's noise);
    - ``orientation_tolerance_rad``: the same for the orientation, when the target has one;
    - ``orientation_length_m``: the length that weighs an orientation error against a position
      error in the Newton step (an error of 1 rad counts like one of this many metres);
    - ``max_iterations``: Newton steps per target; ``damping``: Levenberg damping of each step
      (m², relative to the squared Jacobian scale);
    - ``max_step_rad``: largest joint change of one step (rad, or m for prismatic joints), so a
      step never leaves the seed's branch.
    """

    tolerance_m: float = 1e-6
    orientation_tolerance_rad: float = 1e-5
    orientation_length_m: float = 0.1
    max_iterations: int = 30
    damping: float = 1e-6
    max_step_rad: float = 0.2

    def __post_init__(self) -> None:
        positive = {
            "tolerance_m": self.tolerance_m,
            "orientation_tolerance_rad": self.orientation_tolerance_rad,
            "orientation_length_m": self.orientation_length_m,
            "max_step_rad": self.max_step_rad,
        }
        for name, value in positive.items():
            if not (isinstance(value, int | float) and np.isfinite(value) and value > 0):
                raise InvalidInput(f"{name} must be a positive number, got {value!r}", loc=[name])
        if not (np.isfinite(self.damping) and self.damping >= 0):
            raise InvalidInput(f"damping must be >= 0, got {self.damping!r}", loc=["damping"])
        it = self.max_iterations
        if isinstance(it, bool) or not isinstance(it, int) or not 1 <= it <= 1000:
            raise InvalidInput(
                f"max_iterations must be an integer in [1, 1000], got {it!r}",
                loc=["max_iterations"],
            )


@dataclass(frozen=True)
class Targets:
    """Targets of a compensation, base frame (SI).

    ``positions`` (N, 3) m; ``rotations`` (N, 3, 3) or None (position only); ``seeds`` (N, n)
    joint values to start from (rad / m): the nominal solution; ``ids`` one name per target.
    """

    positions: FloatArray
    rotations: FloatArray | None
    seeds: FloatArray
    ids: tuple[str, ...]

    @property
    def count(self) -> int:
        return int(self.positions.shape[0])


@dataclass(frozen=True)
class Compensation:
    """The compensated joint values and what the calibrated model predicts for them (SI).

    ``q`` (N, n): joint values to command (rad / m); ``q_nominal`` (N, n): the seeds (what the
    nominal model needs); ``positions`` (N, 3): where the calibrated model puts the tool point
    at ``q``; ``residual_m`` (N,): its distance to the target; ``orientation_residual_rad``
    (N,) or None; ``reached`` (N,): within the tolerances and the joint limits; ``reasons``:
    ``""`` for a reached target, else ``"joint-limit"`` (the solution would leave the limits),
    ``"singular"`` (a near-singular configuration: no small joint change moves the tool in some
    direction) or ``"no-convergence"`` (out of reach); ``nominal_error_m`` (N,): how far the
    calibrated model puts the tool from the target at the *uncompensated* joints ``q_nominal``.
    With a learned residual model (:func:`compensate`'s ``residual``) the predicted tool point
    is the calibrated model's plus the learned correction: ``positions``, ``residual_m`` and
    ``nominal_error_m`` include it, and ``residual_correction_m`` (N, 3) is the correction at
    ``q`` (base frame, m); None without a residual model.
    """

    ids: tuple[str, ...]
    joint_names: tuple[str, ...]
    q: FloatArray
    q_nominal: FloatArray
    positions: FloatArray
    residual_m: FloatArray
    orientation_residual_rad: FloatArray | None
    reached: BoolArray
    reasons: tuple[str, ...]
    nominal_error_m: FloatArray
    iterations: int
    options: CompensationOptions = field(default_factory=CompensationOptions)
    residual_correction_m: FloatArray | None = None

    @property
    def n_reached(self) -> int:
        return int(np.count_nonzero(self.reached))


def targets_from_joints(
    nominal: RobotModel,
    q_nominal: FloatArray,
    *,
    p_tool: Sequence[float] | FloatArray | None = None,
    orientation: bool = True,
    ids: Sequence[str] | None = None,
) -> Targets:
    """Targets of a program taught on the nominal model: where the nominal model puts the tool
    point (and its orientation, unless ``orientation=False``) at ``q_nominal`` (N, n)."""
    Q = _joint_array(nominal, q_nominal, "q")
    p, R, _ = PoseChain(nominal, p_tool).evaluate(Q)
    return Targets(
        positions=read_only(p),
        rotations=read_only(R) if orientation else None,
        seeds=read_only(Q),
        ids=_ids(ids, Q.shape[0]),
    )


def targets_from_points(
    nominal: RobotModel,
    positions: FloatArray,
    *,
    rotations: FloatArray | None = None,
    seeds: FloatArray | None = None,
    p_tool: Sequence[float] | FloatArray | None = None,
    T_tracker_base: FloatArray | None = None,
    ids: Sequence[str] | None = None,
    seed: int = 0,
) -> Targets:
    """Cartesian targets (N, 3) m, with optional orientations (N, 3, 3), in the base frame or,
    with ``T_tracker_base``, in the tracker frame (mapped into the base frame here).

    ``seeds`` (N, n): the nominal joint solutions to start from (the robot program's); without
    them the nominal solution is found by position IK on the nominal model (position targets
    only: with an orientation the branch cannot be chosen for the user, so seeds are required).
    """
    P = np.asarray(positions, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3 or not np.all(np.isfinite(P)):
        raise InvalidInput("target positions must be a finite (N, 3) array in m", loc=["xyz"])
    check_target_count(P.shape[0])
    Rt = None
    if rotations is not None:
        Rt = np.asarray(rotations, dtype=float)
        if Rt.shape != (P.shape[0], 3, 3) or not np.all(np.isfinite(Rt)):
            raise InvalidInput("target rotations must be finite (N, 3, 3)", loc=["orientation"])
        ortho = np.abs(Rt @ Rt.transpose(0, 2, 1) - np.eye(3)).max(axis=(1, 2))
        bad = np.flatnonzero((ortho > 1e-6) | (np.linalg.det(Rt) < 0))
        if bad.size:
            raise InvalidInput(
                f"target {int(bad[0]) + 1}: orientation is not a rotation", loc=["orientation"]
            )
    if T_tracker_base is not None:
        T = np.asarray(T_tracker_base, dtype=float)
        T_bt = np.linalg.inv(T)  # tracker -> base
        P = P @ T_bt[:3, :3].T + T_bt[:3, 3]
        if Rt is not None:
            Rt = T_bt[:3, :3] @ Rt
    if seeds is not None:
        Q = _joint_array(nominal, seeds, "seeds")
        if Q.shape[0] != P.shape[0]:
            raise InvalidInput(
                f"{Q.shape[0]} seed configurations for {P.shape[0]} targets", loc=["seeds"]
            )
    elif Rt is not None:
        raise InvalidInput(
            "targets with an orientation need the nominal joint values to start from (the"
            " robot program's configuration chooses the arm's branch)",
            loc=["seeds"],
        )
    else:
        from .robot.ik import solve_positions

        tool = None if p_tool is None else np.asarray(p_tool, dtype=float)
        ik = solve_positions(nominal, P, p_tool=tool, seed=seed)
        Q = np.array(ik.q, dtype=float)
    return Targets(
        positions=read_only(P),
        rotations=None if Rt is None else read_only(Rt),
        seeds=read_only(Q),
        ids=_ids(ids, P.shape[0]),
    )


#: Joint deflection of the real arm at commanded joints: ``q (N, n) -> Δq (N, n)`` (rad / m).
Deflection = Callable[[NDArray[np.float64]], NDArray[np.float64]]


class ResidualLike(Protocol):
    """A learned residual model: the tool point correction (N, 3) m, base frame, to add to the
    calibrated model's prediction at joint values (N, n)
    (:class:`~kinecal.calib.identify.residual_model.ResidualModel`)."""

    @property
    def used(self) -> bool: ...

    def predict(self, q: FloatArray) -> FloatArray: ...


#: Most passes of the residual-model fixed point (the correction varies slowly with q: it
#: stops once the correction at the new joints is within 1 % of the tolerance of the one
#: they were solved for, after two passes as a rule).
RESIDUAL_PASSES = 4


def compensate(
    calibrated: RobotModel,
    targets: Targets,
    *,
    p_tool: Sequence[float] | FloatArray | None = None,
    options: CompensationOptions | None = None,
    residual: ResidualLike | None = None,
    deflection: Deflection | None = None,
) -> Compensation:
    """Joint values for which ``calibrated`` puts the tool point on ``targets`` (see module).

    Damped Newton (Levenberg) on the calibrated chain, all targets at once, from the nominal
    solutions ``targets.seeds``; each step is clipped to ``max_step_rad`` and to the joint
    limits, and a target stops moving once it is within the tolerances.

    ``residual``: a learned residual model (used ones only): the real tool point is predicted
    as the calibrated model's plus ``residual.predict(q)``, so the joints solve
    ``p_calibrated(q) = target − correction(q)`` (a fixed point, :data:`RESIDUAL_PASSES`
    passes from the previous pass's joints) and the reported residuals include the correction.

    ``deflection``: the calibrated joint compliance, ``q (N, n) -> Δq (N, n)`` (rad / m; e.g.
    :func:`kinecal.calib.problem.compliance.deflection_of_document`): the real arm sits at
    ``q + Δq(q)`` when commanded ``q`` (gravity sag), so every evaluation of the calibrated chain
    is at the deflected joints and the joints returned are the ones to *command*.
    """
    if residual is None or not residual.used:
        return _compensate(
            calibrated, targets, p_tool=p_tool, options=options, deflection=deflection
        )
    o = options or CompensationOptions()
    P = np.asarray(targets.positions, dtype=float)
    Q = np.asarray(targets.seeds, dtype=float)
    comp = None
    total = 0
    corr = residual.predict(Q)
    for _ in range(RESIDUAL_PASSES):
        shifted = replace(targets, positions=read_only(P - corr), seeds=read_only(Q))
        comp = _compensate(calibrated, shifted, p_tool=p_tool, options=o, deflection=deflection)
        total += comp.iterations
        Q = np.asarray(comp.q)
        used, corr = corr, residual.predict(Q)
        # the fixed point: the correction at the new joints is the one they were solved for
        if np.abs(corr - used).max() <= 0.01 * o.tolerance_m:
            break
    assert comp is not None
    Q0 = np.asarray(targets.seeds, dtype=float)
    evaluate = _evaluator(PoseChain(calibrated, p_tool), deflection)
    p_real = evaluate(Q)[0] + corr
    res = np.linalg.norm(P - p_real, axis=1)
    reached = np.asarray(comp.reached) & (res <= o.tolerance_m)
    reasons = tuple(
        r if r or ok else "no-convergence" for r, ok in zip(comp.reasons, reached, strict=True)
    )
    p0 = evaluate(Q0)[0] + residual.predict(Q0)
    return replace(
        comp,
        q_nominal=read_only(Q0),
        positions=read_only(p_real),
        residual_m=read_only(res),
        reached=read_only(reached),
        reasons=reasons,
        nominal_error_m=read_only(np.linalg.norm(P - p0, axis=1)),
        iterations=total,
        residual_correction_m=read_only(corr),
    )


def _compensate(
    calibrated: RobotModel,
    targets: Targets,
    *,
    p_tool: Sequence[float] | FloatArray | None = None,
    options: CompensationOptions | None = None,
    deflection: Deflection | None = None,
) -> Compensation:
    """:func:`compensate` on the calibrated chain alone (deflected by ``deflection``).

    Long because it is one batched numerical kernel: the Levenberg loop, the tolerance test and
    the diagnosis of missed targets share the active set and its arrays (errors, Jacobians,
    costs, damping) and the error closure over the targets; cut apart, each step would pass the
    same half-dozen arrays back and forth.
    """
    o = options or CompensationOptions()
    Q0 = _joint_array(calibrated, targets.seeds, "seeds")
    N = Q0.shape[0]
    evaluate = _evaluator(PoseChain(calibrated, p_tool), deflection)
    lower, upper = joint_limits(calibrated)
    Pt = np.asarray(targets.positions, dtype=float)
    Rt = None if targets.rotations is None else np.asarray(targets.rotations, dtype=float)
    w = o.orientation_length_m

    def error(rows: NDArray[np.intp], Qr: FloatArray) -> tuple[FloatArray, FloatArray, BoolArray]:
        """Weighted error (B, 3 or 6), weighted Jacobian, within-tolerance flags at Qr."""
        p, R, J = evaluate(Qr)
        e_pos = Pt[rows] - p
        ok = np.linalg.norm(e_pos, axis=1) <= o.tolerance_m
        if Rt is None:
            return e_pos, J[:, :3], ok
        e_rot = rotation_log(Rt[rows] @ R.transpose(0, 2, 1))
        ok &= np.linalg.norm(e_rot, axis=1) <= o.orientation_tolerance_rad
        e = np.concatenate([e_pos, w * e_rot], axis=1)
        return e, np.concatenate([J[:, :3], w * J[:, 3:]], axis=1), ok

    Q = Q0.copy()
    rows = np.arange(N)
    e, J, ok = error(rows, Q)
    nominal_error = np.linalg.norm(e[:, :3], axis=1)
    f = np.einsum("bi,bi->b", e, e)
    lam = np.full(N, o.damping)
    iterations = 0
    # Levenberg steps on the targets not yet within tolerance: a step is kept only when it
    # lowers the error (then the damping relaxes), else the damping grows tenfold
    act = np.flatnonzero(~ok)
    e, J, f, lam = e[act], J[act], f[act], lam[act]
    while act.size and iterations < o.max_iterations:
        iterations += 1
        JJt = J @ J.transpose(0, 2, 1)
        scale = np.trace(JJt, axis1=1, axis2=2) / JJt.shape[1] + 1e-12
        A = JJt + (lam * scale)[:, None, None] * np.eye(JJt.shape[1])
        dq = (J.transpose(0, 2, 1) @ np.linalg.solve(A, e[:, :, None]))[:, :, 0]
        big = np.abs(dq).max(axis=1)
        dq *= np.minimum(1.0, o.max_step_rad / np.maximum(big, 1e-300))[:, None]
        trial = np.clip(Q[act] + dq, lower, upper)
        e_t, J_t, ok_t = error(act, trial)
        f_t = np.einsum("bi,bi->b", e_t, e_t)
        better = f_t < f
        Q[act[better]] = trial[better]
        e[better], J[better], f[better] = e_t[better], J_t[better], f_t[better]
        lam = np.where(better, np.maximum(lam * 0.1, 1e-12), lam * 10.0)
        keep = ~((better & ok_t) | (lam > 1e6))
        act, e, J, f, lam = act[keep], e[keep], J[keep], f[keep], lam[keep]
    p, R, _ = evaluate(Q)
    residual = np.linalg.norm(Pt - p, axis=1)
    reached = residual <= o.tolerance_m
    rot_res = None
    if Rt is not None:
        rot_res = np.linalg.norm(rotation_log(Rt @ R.transpose(0, 2, 1)), axis=1)
        reached &= rot_res <= o.orientation_tolerance_rad
    # why a target was missed: pinned at a joint limit, or at a (near) singular configuration
    # where no small joint change moves the tool in some direction, or neither
    at_limit = np.any((lower + 1e-12 >= Q) | (upper - 1e-12 <= Q), axis=1)
    singular = np.zeros(N, dtype=bool)
    missed = np.flatnonzero(~reached)
    if missed.size:
        _, J_end, _ = error(missed, Q[missed])
        sv = np.linalg.svd(J_end, compute_uv=False)
        singular[missed] = sv[:, -1] < SINGULAR_RATIO * sv[:, 0]
    reasons = tuple(
        "" if ok else "joint-limit" if lim else "singular" if sing else "no-convergence"
        for ok, lim, sing in zip(reached, at_limit, singular, strict=True)
    )
    return Compensation(
        ids=targets.ids,
        joint_names=tuple(calibrated.joint_names),
        q=read_only(Q),
        q_nominal=read_only(Q0),
        positions=read_only(p),
        residual_m=read_only(residual),
        orientation_residual_rad=None if rot_res is None else read_only(rot_res),
        reached=read_only(reached),
        reasons=reasons,
        nominal_error_m=read_only(nominal_error),
        iterations=iterations,
        options=o,
    )


def _evaluator(
    chain: PoseChain, deflection: Deflection | None
) -> Callable[[FloatArray], tuple[FloatArray, FloatArray, FloatArray]]:
    """``chain.evaluate`` at the commanded joints, or at the deflected ones ``q + Δq(q)``: the
    Jacobian is then the chain's at the deflected joints (the deflection's own derivative,
    ~1e-2 of it, is left out: the damped steps still converge, every step is checked on the
    exact error)."""
    if deflection is None:
        return chain.evaluate

    def evaluate(Q: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        return chain.evaluate(Q + np.asarray(deflection(Q), dtype=float))

    return evaluate


def check_target_count(n: int, loc: Sequence[str | int] = ("targets",)) -> None:
    """Refuse no targets, or more than :data:`MAX_TARGETS` in one call (``loc`` names them)."""
    if n == 0:
        raise InvalidInput("no targets given", loc=list(loc))
    if n > MAX_TARGETS:
        raise InvalidInput(
            f"{n} targets in one call; at most {MAX_TARGETS} are allowed", loc=list(loc)
        )


def _joint_array(model: RobotModel, q: FloatArray, what: str) -> FloatArray:
    Q = np.atleast_2d(np.asarray(q, dtype=float))
    if Q.ndim != 2 or Q.shape[1] != model.n_dof or not np.all(np.isfinite(Q)):
        raise InvalidInput(
            f"{what} must be a finite (N, {model.n_dof}) array of joint values (rad / m)",
            loc=[what],
        )
    check_target_count(Q.shape[0])
    return Q


def _ids(ids: Sequence[str] | None, n: int) -> tuple[str, ...]:
    if ids is None:
        return tuple(f"P{i + 1:04d}" for i in range(n))
    out = tuple(str(i) for i in ids)
    if len(out) != n:
        raise InvalidInput(f"{len(out)} target ids for {n} targets", loc=["pose_id"])
    if len(set(out)) != n:
        raise InvalidInput("target ids must be unique", loc=["pose_id"])
    return out
