"""Points against 6-DoF measurements on the same truth, poses and noise.

A tracker probe or a motion-capture body reports the orientation of the marker frame beside
its position. :func:`compare` measures what the three extra rows per pose buy, for one robot:

* ``points``: the positions only (the orientations of the same readings dropped);
* ``6-dof``: positions and orientations, the marker frame's rotation in the tool frame unknown
  (``<marker>.rx/.ry/.rz`` identified, the truth a random rotation);
* ``6-dof, rotation held``: the same with the marker frame's rotation known to be the identity
  (the truth) and ``<marker>.r*`` held, so the orientations also observe the tool frame's own
  rotation (θ6 of a DH arm). ``build_problem`` takes no rotation guess: it holds a fixed marker
  rotation at its starting value, the chordal mean of the measured orientations on the
  *nominal* model, which is off by the nominal model's mean orientation error (tenths of a
  degree for millimetre errors). The identifiability of this kind is what a known rotation
  gives; its accuracy is that of the rotation held at the guess, not at the truth.

Like with like: per seed one perturbed truth, one set of training poses (the first ``n`` of
them for a pose count ``n``), one draw of the point noise (the same points in every kind), one
set of validation poses. For every pose count and kind a :class:`Row` tells how many parameters
the poses identify (all and geometry only: neither registration nor marker), whether
:func:`~kinecal.calib.problem.build.build_problem` refused, the condition number and O1 of the
scaled identification Jacobian, and after ``lm`` the position error of the marker on the
validation poses against the truth (mm) and the rotation error of the tool frame (deg; what
a controller would get for the tool's orientation). A :class:`KindSummary` per kind names the
parameters well-spread poses identify and the smallest pose count that identifies them all.

SI inside; the rows carry mm and degrees where their names say so.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..calib.data.measurements import MeasurementSet
from ..calib.errors import NotIdentifiable
from ..calib.identify import solve
from ..calib.problem.build import build_problem
from ..calib.problem.calibration_problem import CalibrationProblem
from ..calib.problem.error_model import ErrorModelOptions, default_kind
from ..calib.robot import registry as robots
from ..calib.robot.model import RobotModel
from .simulate import perturb_model, simulate

Array = NDArray[np.float64]

POINTS, SIX_DOF, HELD = "points", "6-dof", "6-dof, rotation held"
KINDS: tuple[str, ...] = (POINTS, SIX_DOF, HELD)
#: The marker (a probe tip, a body's origin) in the tool frame, m.
MARKER: tuple[float, float, float] = (0.02, 0.01, 0.06)
#: Poses of the generic identifiability (well spread, random) and the pose-count scan's limit.
GENERIC_POSES = 60
#: The registration of tracker-frame robots: 2 m away, turned 35° about z.
TRACKER_YAW = math.radians(35.0)
TRACKER_AT = (2.0, 0.3, 0.1)
NON_GEOMETRY = ("registration", "marker")


@dataclass(frozen=True)
class Row:
    """One kind of measurement at one pose count and seed (see the module docstring).

    ``identifiable`` and ``identifiable_geometry`` are 0 and the accuracy NaN when
    ``refused`` (``build_problem`` raised :class:`NotIdentifiable`). ``validation_rms_mm`` is
    the RMS per coordinate of the validation position errors, ``predicted_rms_mm`` what the
    fit's own covariance predicts for it (:func:`predicted_rms`); ``rotation_residual`` the RMS
    training rotation error after the fit over σ_rot (NaN for points).
    """

    robot: str
    kind: str
    seed: int
    n_poses: int
    sigma_mm: float
    sigma_rotation_deg: float
    n_parameters: int
    refused: bool
    identifiable: int
    identifiable_geometry: int
    generic: int
    condition_number: float
    o1: float
    validation_mean_mm: float
    validation_max_mm: float
    validation_rms_mm: float
    predicted_rms_mm: float
    tool_rotation_mean_deg: float
    rotation_residual: float
    converged: bool


@dataclass(frozen=True)
class KindSummary:
    """What one kind of measurement identifies on well-spread poses (:data:`GENERIC_POSES`).

    Attributes:
        selected: the identifiable parameters (QR pivot order).
        geometry: those of the robot geometry (not registration, not marker).
        gained: identifiable here but not from points alone.
        min_poses: per seed, the smallest pose count (first poses of the training order) that
            ``build_problem`` accepts and that identifies all ``len(selected)`` parameters
            (0 when none up to :data:`GENERIC_POSES` does).
    """

    robot: str
    kind: str
    n_parameters: int
    selected: tuple[str, ...]
    geometry: tuple[str, ...]
    gained: tuple[str, ...]
    min_poses: tuple[int, ...]


@dataclass(frozen=True)
class Comparison:
    rows: tuple[Row, ...]
    kinds: tuple[KindSummary, ...]


@dataclass(frozen=True, eq=False)
class Campaign:
    """One seed: the truth, the training sets per kind (all poses) and the validation truth."""

    truth: RobotModel
    train: dict[str, MeasurementSet]
    q_val: Array
    val_exact: MeasurementSet
    T_tracker_base: Array


def error_options(model: RobotModel, ms: MeasurementSet, kind: str) -> ErrorModelOptions:
    """The error model of ``kind``: the robot's default; for a held marker rotation every
    marker's ``.r*`` held (:func:`build` checks that this holds exactly the three rotation
    parameters per marker)."""
    if kind != HELD:
        return ErrorModelOptions(kind=default_kind(model))
    return ErrorModelOptions(
        kind=default_kind(model), fixed=tuple(f"{name}.r*" for name in ms.markers)
    )


def _held_rotations(problem: CalibrationProblem) -> None:
    held = {p.name for p, f in zip(problem.parameters, problem.fixed, strict=True) if f}
    want = {f"{n}.r{a}" for n in problem.measurements.markers for a in "xyz"}
    if held != want:
        raise AssertionError(f"marker rotation held: held {sorted(held)}, expected {sorted(want)}")


def _points_only(ms: MeasurementSet) -> MeasurementSet:
    """The same readings without their orientations."""
    return ms.replaced(orientations=None, sigma_rotation=None)


def _random_rotation(rng: np.random.Generator) -> Array:
    """A rotation vector of a random direction and angle in [0, π), rad."""
    u = rng.standard_normal(3)
    out: Array = u / np.linalg.norm(u) * rng.uniform(0.0, math.pi)
    return out


def tracker_registration(model: RobotModel) -> Array:
    """Identity for DH robots (base frame), else the tracker 2 m away (tracker frame)."""
    T = np.eye(4)
    if model.dh is None:
        T[:3, :3] = pin.exp3(np.array([0.0, 0.0, TRACKER_YAW]))
        T[:3, 3] = TRACKER_AT
    return T


def campaign(
    nominal: RobotModel,
    seed: int,
    n_train: int,
    *,
    sigma: float,
    sigma_rotation: float,
    n_validation: int,
) -> Campaign:
    """The seed's truth (``perturb_model``), training sets of every kind on the same poses and
    point noise, and the exact validation readings."""
    truth = perturb_model(nominal, np.random.default_rng([seed, 0]))
    q = nominal.random_configurations(n_train, np.random.default_rng([seed, 1]))
    q_val = nominal.random_configurations(n_validation, np.random.default_rng([seed, 2]))
    R_marker = _random_rotation(np.random.default_rng([seed, 3]))
    T = tracker_registration(nominal)
    common: dict[str, Any] = {
        "sigma": sigma,
        "markers": np.array([MARKER]),
        "T_tracker_base": T,
        "frame": "base" if nominal.dh is not None else "tracker",
        "attach_sigma": True,
        "orientation_sigma": sigma_rotation,
    }
    free = simulate(
        truth, q, rng=np.random.default_rng([seed, 4]), **common, marker_rotations=[R_marker]
    )
    held = simulate(truth, q, rng=np.random.default_rng([seed, 4]), **common)
    if not np.array_equal(free.measurements.points, held.measurements.points):
        raise AssertionError("the kinds must share the point noise")
    val = simulate(truth, q_val, rng=np.random.default_rng([seed, 5]), **common)
    train = {
        POINTS: _points_only(free.measurements),
        SIX_DOF: free.measurements,
        HELD: held.measurements,
    }
    return Campaign(truth, train, q_val, val.exact, T)


def build(model: RobotModel, ms: MeasurementSet, kind: str) -> CalibrationProblem | None:
    """The problem of ``kind`` on ``ms``, or None when ``build_problem`` refuses."""
    try:
        problem = build_problem(model, ms, error_model=error_options(model, ms, kind))
    except NotIdentifiable:
        return None
    if kind == HELD:
        _held_rotations(problem)
    return problem


def geometry_names(problem: CalibrationProblem, names: Sequence[str]) -> tuple[str, ...]:
    """The robot-geometry parameters among ``names``."""
    group = {p.name: p.group for p in problem.parameters}
    return tuple(n for n in names if group[n] not in NON_GEOMETRY)


def min_poses(model: RobotModel, ms: MeasurementSet, kind: str, rank: int) -> int:
    """The smallest n whose first n poses ``build_problem`` accepts with ``rank`` identified
    (0 when none of the set's poses do)."""
    for n in range(1, ms.n_poses + 1):
        p = build(model, ms.subset(range(n)), kind)
        if p is not None and p.identifiability.rank >= rank:
            return n
    return 0


def tool_rotation_deg(problem: CalibrationProblem, x: Array, c: Campaign) -> Array:
    """(N,) angle between the identified and the true tool frame in the measurement frame at
    the validation poses, deg."""
    R_true = c.T_tracker_base[:3, :3] @ c.truth.fk(c.q_val)[:, :3, :3]
    R_cal = problem.T_tracker_base(x)[:3, :3] @ problem.apply(x).fk(c.q_val)[:, :3, :3]
    cos = (np.einsum("nab,nab->n", R_true, R_cal) - 1.0) / 2.0
    out: Array = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    return out


def predicted_rms(problem: CalibrationProblem, x: Array, covariance: Array, q: Array) -> float:
    """The RMS per coordinate of the position errors at poses ``q`` that the covariance of the
    free parameters predicts, ``sqrt(trace(J C Jᵀ) / rows)`` (m), J the derivatives of the
    predicted positions by central differences (steps of 1e-3 column scales)."""
    free = np.flatnonzero(problem.free)
    cols = []
    for i in free:
        h = 1e-3 * float(problem.scales[i])
        xp, xm = np.array(x, dtype=float), np.array(x, dtype=float)
        xp[i] += h
        xm[i] -= h
        cols.append((problem.predict(xp, q) - problem.predict(xm, q)).reshape(-1) / (2 * h))
    J = np.stack(cols, axis=1)
    return math.sqrt(float(np.einsum("ri,ij,rj->", J, covariance, J)) / J.shape[0])


def evaluate(nominal: RobotModel, c: Campaign, kind: str, n: int, generic: int, seed: int) -> Row:
    """Build, identify (``lm``) and validate one kind on the first ``n`` poses."""
    ms = c.train[kind].subset(range(n))
    problem = build(nominal, ms, kind)
    sig = float(ms.sigma[0, 0]) if ms.sigma is not None else math.nan
    srot = math.nan if ms.sigma_rotation is None else float(ms.sigma_rotation[0, 0])
    nan = math.nan
    head: dict[str, Any] = {
        "robot": nominal.name,
        "kind": kind,
        "seed": seed,
        "n_poses": n,
        "sigma_mm": sig * 1e3,
        "sigma_rotation_deg": math.degrees(srot),
        "generic": generic,
    }
    if problem is None:
        P = build(nominal, c.train[kind], kind)
        return Row(
            **head,
            n_parameters=0 if P is None else P.n_parameters,
            refused=True,
            identifiable=0,
            identifiable_geometry=0,
            condition_number=nan,
            o1=nan,
            validation_mean_mm=nan,
            validation_max_mm=nan,
            validation_rms_mm=nan,
            predicted_rms_mm=nan,
            tool_rotation_mean_deg=nan,
            rotation_residual=nan,
            converged=False,
        )
    info = problem.identifiability
    result = solve(problem, "lm")
    x = result.x
    e = problem.errors(x, c.val_exact)
    err = np.linalg.norm(e, axis=-1)
    rot = problem.rotation_errors(x)
    return Row(
        **head,
        n_parameters=problem.n_parameters,
        refused=False,
        identifiable=info.rank,
        identifiable_geometry=len(geometry_names(problem, info.selected)),
        condition_number=info.condition_number,
        o1=info.o1,
        validation_mean_mm=float(np.nanmean(err)) * 1e3,
        validation_max_mm=float(np.nanmax(err)) * 1e3,
        validation_rms_mm=float(np.sqrt(np.nanmean(e**2))) * 1e3,
        predicted_rms_mm=predicted_rms(problem, x, result.covariance, c.q_val) * 1e3,
        tool_rotation_mean_deg=float(np.mean(tool_rotation_deg(problem, x, c))),
        rotation_residual=(nan if kind == POINTS else float(np.sqrt(np.nanmean(rot**2))) / srot),
        converged=result.converged,
    )


def compare(
    robot: str | RobotModel,
    poses: Sequence[int],
    seeds: Sequence[int],
    *,
    sigma: float = 1e-5,
    sigma_rotation: float = math.radians(0.01),
    n_validation: int = 60,
    kinds: Sequence[str] = KINDS,
) -> Comparison:
    """Points against 6-DoF on the same truths, poses and noise (module docstring).

    Args:
        robot: a bundled robot's name or a model (DH robots in the base frame with the ``dh``
            model; others in a tracker frame with registration and ``joint-placement``).
        poses: training pose counts.
        seeds: one campaign each (truth, poses, noise).
        sigma: point σ per axis, m (default 0.01 mm, a laser tracker).
        sigma_rotation: orientation σ per axis, rad (default 0.01°, a tracker probe; 0.1° is
            a motion-capture body).
        n_validation: random validation poses per seed (errors against the truth).
    """
    nominal = robots.load(robot) if isinstance(robot, str) else robot
    n_train = max(max(poses), GENERIC_POSES)
    rows: list[Row] = []
    found: dict[str, tuple[CalibrationProblem, list[int]]] = {}
    for seed in seeds:
        c = campaign(
            nominal,
            seed,
            n_train,
            sigma=sigma,
            sigma_rotation=sigma_rotation,
            n_validation=n_validation,
        )
        for kind in kinds:
            full = build(nominal, c.train[kind].subset(range(GENERIC_POSES)), kind)
            assert full is not None, f"{kind}: {GENERIC_POSES} poses must identify"
            rank = full.identifiability.rank
            found.setdefault(kind, (full, []))[1].append(
                min_poses(nominal, c.train[kind], kind, rank)
            )
            rows += [evaluate(nominal, c, kind, n, rank, seed) for n in poses]
    return Comparison(tuple(rows), _summaries(nominal.name, found))


def _summaries(
    robot: str, found: dict[str, tuple[CalibrationProblem, list[int]]]
) -> tuple[KindSummary, ...]:
    base = set(found[POINTS][0].identifiability.selected) if POINTS in found else set()
    out = []
    for kind, (problem, counts) in found.items():
        sel = problem.identifiability.selected
        out.append(
            KindSummary(
                robot=robot,
                kind=kind,
                n_parameters=problem.n_parameters,
                selected=sel,
                geometry=geometry_names(problem, sel),
                gained=tuple(n for n in sel if n not in base) if base else (),
                min_poses=tuple(counts),
            )
        )
    return tuple(out)
