"""Sampling plans: where to measure the arm before calibrating it (paper, section 5).

A plan is the list of joint configurations to command, in order, with the predicted tool
positions and a statement of how well they will identify the chosen error model.

The paper's layered Fibonacci hemisphere:

- layers, equidistant (eq 17): ``r_k = r_min + (k/m)(r_max − r_min)``; the m outer boundaries
  are the layers, outermost first (:func:`layer_radii`);
- allocation "outer-dense, inner-sparse" (eq 18):
  ``N_k = ⌈N (1 − α) α^(k−1) / (1 − α^m)⌉``, k = 1 the outermost, with three roundings
  (:func:`allocate`) and the constraints ``N ≥ m(m+1)/2``, ``N_1 > … > N_m``, ``N_m ≥ 3``;
- Fibonacci points on each layer (eqs 19–21): ``θ_i = 2π i/φ``, ``ϕ_i = arccos(1 − 2i/(2N_k))``,
  ``p_i = r (sin ϕ_i cos θ_i, sin ϕ_i sin θ_i, cos ϕ_i)``: one hemisphere, equal area per point
  (:func:`fibonacci_hemisphere`), about a chosen centre and axis (default: the one of the
  robot's workspace that reaches the most targets, :func:`choose_hemisphere`).

Targets become joint configurations by position-only IK (:mod:`kinecal.calib.ik`); unreachable
targets are reported per point and handled by an explicit policy (``drop``, ``nearest``,
``fail``). The other strategies are ``random`` (uniform within the joint limits, optionally kept
to the Cartesian shell ``r_min ≤ |p − c| ≤ r_max``) and ``optimal`` (greedy + exchange selection
from a candidate pool maximising D-optimality, i.e. O1, of the identification Jacobian of the
chosen error model, markers and registration included). Validation poses are generated
separately (random by default).

Everything is SI (m, rad) inside; :meth:`SamplingPlan.to_json` / :meth:`SamplingPlan.to_csv`
convert at the boundary.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import NDArray

from .errors import InvalidInput, NotIdentifiable
from .ik import BatchedChain, IKOptions, IKResult, manipulability, solve_positions
from .units import angle_scale, length_scale

if TYPE_CHECKING:  # pragma: no cover
    from .error_model import ErrorModelOptions
    from .model import RobotModel

FloatArray = NDArray[np.float64]

GOLDEN_RATIO = (1.0 + math.sqrt(5.0)) / 2.0
ROUNDINGS: tuple[str, ...] = ("paper", "ceil", "largest-remainder")
STRATEGIES: tuple[str, ...] = ("fibonacci", "random", "optimal")
POLICIES: tuple[str, ...] = ("drop", "nearest", "fail")
VALIDATION_STRATEGIES: tuple[str, ...] = ("random", "fibonacci")
CRITERIA: tuple[str, ...] = ("o1", "condition")
CONFIGURATIONS: tuple[str, ...] = ("observability", "manipulability")
CENTRES: tuple[str, ...] = ("base", "shoulder")

#: Axis candidates of the automatic hemisphere choice, in order of preference on ties
#: (the paper's +z first).
AXIS_CANDIDATES: tuple[tuple[str, tuple[float, float, float]], ...] = (
    ("+z", (0.0, 0.0, 1.0)),
    ("-z", (0.0, 0.0, -1.0)),
    ("+x", (1.0, 0.0, 0.0)),
    ("-x", (-1.0, 0.0, 0.0)),
    ("+y", (0.0, 1.0, 0.0)),
    ("-y", (0.0, -1.0, 0.0)),
)


def _readonly(a: NDArray) -> NDArray:
    a = np.array(a, copy=True)
    a.flags.writeable = False
    return a


# ----------------------------------------------------------------------------- eqs 17 and 18
def layer_radii(r_min: float, r_max: float, layers: int) -> FloatArray:
    """Layer radii (m), outermost first: ``r_k = r_min + (k/m)(r_max − r_min)``, k = m..1 (eq 17).

    ``r_min = 0.27, r_max = 0.85, layers = 4`` gives 0.850, 0.705, 0.560, 0.415 m.
    """
    if not (isinstance(layers, int | np.integer) and layers >= 1):
        raise InvalidInput(f"layers must be an integer ≥ 1, got {layers!r}", loc=("layers",))
    if not (math.isfinite(r_min) and math.isfinite(r_max)):
        raise InvalidInput("r_min and r_max must be finite (m)", loc=("r_min",))
    if r_min < 0:
        raise InvalidInput(f"r_min must be ≥ 0, got {r_min} m", loc=("r_min",))
    if not r_max > r_min:
        raise InvalidInput(
            f"r_max ({r_max} m) must be greater than r_min ({r_min} m)", loc=("r_max",)
        )
    k = np.arange(layers, 0, -1, dtype=float)
    return _readonly(r_min + (k / layers) * (r_max - r_min))


def allocation_shares(points: int, layers: int, attenuation: float) -> FloatArray:
    """The real-valued shares of eq 18, ``N (1 − α) α^(k−1) / (1 − α^m)``, k = 1..m (sum N)."""
    _check_allocation_inputs(points, layers, attenuation)
    k = np.arange(1, layers + 1, dtype=float)
    a = attenuation
    return _readonly(points * (1.0 - a) * a ** (k - 1.0) / (1.0 - a**layers))


def _check_allocation_inputs(points: int, layers: int, attenuation: float) -> None:
    if not (isinstance(layers, int | np.integer) and layers >= 1):
        raise InvalidInput(f"layers must be an integer ≥ 1, got {layers!r}", loc=("layers",))
    if not (isinstance(points, int | np.integer) and points >= 1):
        raise InvalidInput(f"points must be an integer ≥ 1, got {points!r}", loc=("points",))
    if not (0.0 < attenuation < 1.0):
        raise InvalidInput(
            f"constraint 0 < α < 1 violated: attenuation α = {attenuation} "
            "(0.6–0.8 recommended: 0.75 ± 0.05 for precision, 0.65 ± 0.05 for real time)",
            loc=("attenuation",),
        )


def allocate(
    points: int, layers: int, attenuation: float = 0.7, rounding: str = "paper"
) -> tuple[int, ...]:
    """Points per layer, outermost first (eq 18), rounded and checked against the constraints.

    Roundings: ``"paper"`` (default) ceilings for the outer m − 1 layers and the remainder to the
    innermost (18/13/9/5 for N = 45, m = 4, α = 0.7); ``"ceil"`` the literal ceilings (18/13/9/7,
    which sums to 47, not 45); ``"largest-remainder"`` floors plus one point for the largest
    fractional parts (sums to N). Raises :class:`InvalidInput` naming the violated constraint
    (``N ≥ m(m+1)/2``, ``N_1 > N_2 > … > N_m``, ``N_m ≥ 3``, ``0 < α < 1``).
    """
    _check_allocation_inputs(points, layers, attenuation)
    need = layers * (layers + 1) // 2
    if points < need:
        raise InvalidInput(
            f"constraint N ≥ m(m+1)/2 violated: N = {points} points for m = {layers} layers "
            f"needs at least {need}",
            loc=("points",),
        )
    if rounding not in ROUNDINGS:
        raise InvalidInput(
            f"unknown rounding {rounding!r}; expected one of {list(ROUNDINGS)}", loc=("rounding",)
        )
    raw = np.asarray(allocation_shares(points, layers, attenuation))
    eps = 1e-9
    if rounding == "ceil":
        counts = [math.ceil(v - eps) for v in raw]
    elif rounding == "paper":
        outer = [math.ceil(v - eps) for v in raw[:-1]]
        counts = [*outer, points - sum(outer)]
    else:
        floors = [math.floor(v + eps) for v in raw]
        rest = points - sum(floors)
        order = sorted(range(layers), key=lambda i: (-(raw[i] - floors[i]), i))
        for i in order[:rest]:
            floors[i] += 1
        counts = floors
    if counts[-1] < 3:
        raise InvalidInput(
            f"constraint N_m ≥ 3 violated: the innermost layer gets {counts[-1]} points "
            f"(allocation {tuple(counts)} with rounding {rounding!r}); use more points, fewer "
            "layers or a larger attenuation",
            loc=("points",),
        )
    for k in range(layers - 1):
        if not counts[k] > counts[k + 1]:
            raise InvalidInput(
                f"constraint N_1 > N_2 > … > N_m violated: layer {k + 1} gets {counts[k]} and "
                f"layer {k + 2} gets {counts[k + 1]} (allocation {tuple(counts)} with rounding "
                f"{rounding!r}); use more points or a smaller attenuation",
                loc=("attenuation",),
            )
    return tuple(int(c) for c in counts)


# ------------------------------------------------------------------------------ eqs 19 to 21
def _unit(v: Sequence[float] | FloatArray, name: str) -> FloatArray:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise InvalidInput(f"{name} must be 3 finite numbers", loc=(name,))
    norm = float(np.linalg.norm(a))
    if norm < 1e-12:
        raise InvalidInput(f"{name} must not be the zero vector", loc=(name,))
    return a / norm


def hemisphere_frame(axis: Sequence[float] | FloatArray) -> FloatArray:
    """Rotation (3, 3) whose third column is the unit ``axis`` (columns e1, e2, axis).

    ``+z`` gives the identity, so the paper's formulas hold unchanged in the base frame.
    """
    a = _unit(axis, "axis")
    helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = helper - (helper @ a) * a
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    return np.column_stack([e1, e2, a])


def fibonacci_hemisphere(
    count: int,
    radius: float,
    *,
    centre: Sequence[float] | FloatArray = (0.0, 0.0, 0.0),
    axis: Sequence[float] | FloatArray = (0.0, 0.0, 1.0),
) -> FloatArray:
    """``count`` Fibonacci points (m) on the hemisphere of ``radius`` about ``centre`` (eqs 19–21).

    ``θ_i = 2π i / φ``, ``ϕ_i = arccos(1 − 2i / (2N))``, ``p_i = r (sin ϕ cos θ, sin ϕ sin θ,
    cos ϕ)`` in the frame of :func:`hemisphere_frame` (``axis`` = local z), i = 0..N − 1; the
    heights ``cos ϕ_i = 1 − i/N`` are equally spaced, so each point stands for the same area
    (Archimedes), and every point has ``(p − c) · axis ≥ 0``.
    """
    if not (isinstance(count, int | np.integer) and count >= 0):
        raise InvalidInput(f"count must be an integer ≥ 0, got {count!r}", loc=("count",))
    if not (math.isfinite(radius) and radius > 0):
        raise InvalidInput(f"radius must be > 0 (m), got {radius}", loc=("radius",))
    c = np.asarray(centre, dtype=float).reshape(3)
    R = hemisphere_frame(axis)
    i = np.arange(count, dtype=float)
    theta = 2.0 * np.pi * i / GOLDEN_RATIO
    phi = np.arccos(1.0 - 2.0 * i / (2.0 * max(count, 1)))
    local = radius * np.column_stack(
        [np.sin(phi) * np.cos(theta), np.sin(phi) * np.sin(theta), np.cos(phi)]
    )
    return _readonly(c + local @ R.T)


def layered_targets(
    radii: Sequence[float] | FloatArray,
    counts: Sequence[int],
    *,
    centre: Sequence[float] | FloatArray = (0.0, 0.0, 0.0),
    axis: Sequence[float] | FloatArray = (0.0, 0.0, 1.0),
) -> tuple[FloatArray, NDArray[np.int64]]:
    """All Fibonacci targets (N, 3) in m, layer by layer, and their layer numbers (N,), 1-based."""
    radii = np.asarray(radii, dtype=float)
    if len(radii) != len(counts):
        raise InvalidInput("one count per layer radius is required", loc=("counts",))
    pts = [
        fibonacci_hemisphere(int(n), float(r), centre=centre, axis=axis)
        for r, n in zip(radii, counts, strict=True)
    ]
    layer = np.concatenate([np.full(int(n), k + 1) for k, n in enumerate(counts)])
    return _readonly(np.vstack(pts) if pts else np.zeros((0, 3))), _readonly(layer.astype(np.int64))


# ---------------------------------------------------------------------------------- hemisphere
@dataclass(frozen=True, eq=False)
class Hemisphere:
    """The hemisphere a Fibonacci plan uses: ``centre`` (3,) in the base frame (m), unit ``axis``
    (3,) in the base frame (points satisfy ``(p − centre) · axis ≥ 0``), a ``label`` such as
    ``"base +z"`` and ``source``: ``"given"`` (an option) or ``"auto"`` (:func:`choose_hemisphere`).
    """

    centre: FloatArray
    axis: FloatArray
    label: str
    source: Literal["given", "auto"]


@dataclass(frozen=True)
class HemisphereReach:
    """One row of the hemisphere survey: how many of the plan's targets IK reaches there."""

    label: str
    centre: tuple[float, float, float]
    axis: tuple[float, float, float]
    reachable: int
    total: int


def named_centres(model: RobotModel) -> dict[str, FloatArray]:
    """Candidate hemisphere centres in the base frame (m).

    ``base``: the base frame origin. ``shoulder``: the point of the first joint axis closest to
    the second joint axis at q = 0 (their intersection for most arms; for parallel axes the foot
    of the second joint origin on the first axis).
    """
    base = np.zeros(3)
    joints = model.joints
    T1 = np.asarray(joints[0].T_parent_joint, dtype=float)
    o1, u1 = T1[:3, 3], T1[:3, :3] @ _unit(joints[0].axis, "axis")
    if len(joints) < 2:
        return {"base": base, "shoulder": o1.copy()}
    T2 = T1 @ np.asarray(joints[1].T_parent_joint, dtype=float)
    o2, u2 = T2[:3, 3], T2[:3, :3] @ _unit(joints[1].axis, "axis")
    w = o1 - o2
    b = float(u1 @ u2)
    denom = 1.0 - b * b
    if denom < 1e-9:
        t = float(-(w @ u1))
    else:
        d, e = float(u1 @ w), float(u2 @ w)
        t = (b * e - d) / denom
    return {"base": base, "shoulder": o1 + t * u1}


def resolve_centre(
    model: RobotModel, centre: Sequence[float] | str | None
) -> tuple[FloatArray, str] | None:
    """A centre option as (point in m, label); ``None`` stays None (automatic)."""
    if centre is None:
        return None
    if isinstance(centre, str):
        names = named_centres(model)
        if centre not in names:
            raise InvalidInput(
                f"unknown centre {centre!r}; expected one of {list(CENTRES)} or 3 numbers",
                loc=("centre",),
            )
        return names[centre], centre
    c = np.asarray(centre, dtype=float).reshape(-1)
    if c.shape != (3,) or not np.all(np.isfinite(c)):
        raise InvalidInput("centre must be 3 finite numbers (m, base frame)", loc=("centre",))
    return c, "custom centre"


def _axis_label(axis: FloatArray) -> str:
    for name, v in AXIS_CANDIDATES:
        if np.allclose(axis, v, atol=1e-12):
            return name
    return "axis ({:.3f}, {:.3f}, {:.3f})".format(*axis)


def choose_hemisphere(
    model: RobotModel,
    radii: Sequence[float] | FloatArray,
    counts: Sequence[int],
    *,
    centre: Sequence[float] | str | None = None,
    axis: Sequence[float] | FloatArray | None = None,
    p_tool: FloatArray | None = None,
    ik: IKOptions | None = None,
    seed: int = 0,
) -> tuple[Hemisphere, tuple[HemisphereReach, ...], IKResult, FloatArray]:
    """Pick the hemisphere (centre, axis) on which IK reaches the most of the plan's targets.

    Candidates are the given centre/axis or, when left automatic, the centres ``base`` and
    ``shoulder`` (:func:`named_centres`) and the six base-frame axes ±x, ±y, ±z. Every candidate's
    targets are solved by IK in one batch; the survey reports the reachable count of each. Ties
    go to the earlier candidate (base before shoulder, +z first: the paper's choice when it
    works). Returns the choice, the survey, the IK answers and the targets (N, 3) of the choice.
    """
    ik = ik or IKOptions()
    given_c = resolve_centre(model, centre)
    centres = (
        [given_c]
        if given_c is not None
        else [(c, name) for name, c in named_centres(model).items()]
    )
    if given_c is None and np.allclose(centres[0][0], centres[1][0], atol=1e-9):
        centres = centres[:1]
    if axis is not None:
        a = _unit(axis, "axis")
        axes = [(_axis_label(a), a)]
    else:
        axes = [(name, np.asarray(v)) for name, v in AXIS_CANDIDATES]
    cands: list[tuple[FloatArray, str, FloatArray, str]] = [
        (c, cname, a, aname) for c, cname in centres for aname, a in axes
    ]
    blocks = [layered_targets(radii, counts, centre=c, axis=a)[0] for c, _, a, _ in cands]
    total = blocks[0].shape[0]
    answer = solve_positions(model, np.vstack(blocks), p_tool=p_tool, options=ik, seed=seed)
    reach = np.asarray(answer.reachable).reshape(len(cands), total)
    counts_ok = reach.sum(axis=1)
    best = int(np.argmax(counts_ok))
    survey = tuple(
        HemisphereReach(
            label=f"{cname} {aname}",
            centre=(float(c[0]), float(c[1]), float(c[2])),
            axis=(float(a[0]), float(a[1]), float(a[2])),
            reachable=int(counts_ok[i]),
            total=total,
        )
        for i, (c, cname, a, aname) in enumerate(cands)
    )
    c, cname, a, aname = cands[best]
    source: Literal["given", "auto"] = (
        "given" if (given_c is not None and axis is not None) else "auto"
    )
    hemi = Hemisphere(
        centre=_readonly(c), axis=_readonly(a), label=f"{cname} {aname}", source=source
    )
    chosen = answer.take(slice(best * total, (best + 1) * total))
    return hemi, survey, chosen, blocks[best]


# ------------------------------------------------------------------------------------ options
@dataclass(frozen=True)
class PlanOptions:
    """Options of :func:`build_plan` (lengths in m, angles in rad; defaults are the paper's).

    - ``strategy``: ``"fibonacci"`` (layered hemisphere), ``"random"`` or ``"optimal"``.
    - ``points`` N training poses; ``layers`` m; ``r_min`` / ``r_max`` (m) of eq 17;
      ``attenuation`` α and ``rounding`` of eq 18 (see :func:`allocate`).
    - ``validation``: number of validation poses, drawn separately with
      ``validation_strategy`` (``"random"``: uniform in the joint limits, kept to the shell when
      ``shell``; ``"fibonacci"``: Fibonacci points half-way between the layers, on the plan's
      hemisphere; unreachable ones are reported and not commanded, ``"fail"`` raises).
      0 = none.
    - ``centre``: hemisphere / shell centre in the base frame — 3 numbers (m), ``"base"``,
      ``"shoulder"`` or ``None`` (automatic: :func:`choose_hemisphere`; the random shell then
      uses ``base``). ``axis``: the hemisphere axis (3 numbers, base frame) or ``None``
      (automatic).
    - ``unreachable``: policy for Fibonacci targets IK cannot reach: ``"drop"`` (reported, not
      commanded), ``"nearest"`` (replaced by the nearest reachable point of the same layer and
      hemisphere, reported) or ``"fail"`` (raise :class:`InvalidInput` listing them).
    - ``shell``: keep random / candidate poses to ``r_min ≤ |p − centre| ≤ r_max``.
    - ``candidates``: pool size of the ``optimal`` strategy (random poses, ``shell`` applies);
      ``criterion``: ``"o1"`` (D-optimal greedy + exchange; maximises det(JᵀJ), i.e. O1) or
      ``"condition"`` (default: that D-optimal set, then exchanges that lower the condition
      number; D-optimality alone does not always beat random poses on the condition number).
    - ``configuration``: which IK solution commands a Fibonacci target (the orientation is
      free, so a target has several: elbow / wrist branches, wrist angles):
      ``"manipulability"`` the one farthest from a singularity; ``"observability"`` (default)
      among the solutions above the manipulability threshold, the combination that maximises
      ``criterion`` over the whole plan (coordinate exchange, one solution per target).
    - ``error_model``: the error model of the identifiability figures (``ErrorModelOptions``
      or its kind, ``"dh"`` / ``"joint-placement"``; ``None`` = ``"dh"`` for DH robots else
      ``"joint-placement"``); ``frame``: ``"base"`` or ``"tracker"`` (registration identified);
      ``markers``: marker offsets in the tool frame (m), the first is the point the targets are
      for; ``marker_names`` optional.
    - ``seed``: every random draw (IK restarts, random poses, pools) derives from it.
    - ``ik``: :class:`~kinecal.calib.ik.IKOptions`.
    """

    strategy: str = "fibonacci"
    points: int = 45
    layers: int = 4
    r_min: float = 0.270
    r_max: float = 0.850
    attenuation: float = 0.7
    rounding: str = "paper"
    validation: int = 10
    validation_strategy: str = "random"
    centre: tuple[float, float, float] | str | None = None
    axis: tuple[float, float, float] | None = None
    unreachable: str = "nearest"
    shell: bool = False
    candidates: int = 1000
    criterion: str = "condition"
    configuration: str = "observability"
    error_model: ErrorModelOptions | str | None = None
    frame: str = "base"
    markers: tuple[tuple[float, float, float], ...] = ((0.0, 0.0, 0.0),)
    marker_names: tuple[str, ...] | None = None
    seed: int = 0
    ik: IKOptions = field(default_factory=IKOptions)

    def __post_init__(self) -> None:
        choices = {
            "strategy": STRATEGIES,
            "unreachable": POLICIES,
            "validation_strategy": VALIDATION_STRATEGIES,
            "criterion": CRITERIA,
            "configuration": CONFIGURATIONS,
            "rounding": ROUNDINGS,
            "frame": ("base", "tracker"),
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise InvalidInput(
                    f"unknown {name} {getattr(self, name)!r}; expected one of {list(allowed)}",
                    loc=(name,),
                )
        if not (isinstance(self.points, int) and self.points >= 1):
            raise InvalidInput(
                f"points must be an integer ≥ 1, got {self.points!r}", loc=("points",)
            )
        if not (isinstance(self.validation, int) and self.validation >= 0):
            raise InvalidInput(
                f"validation must be an integer ≥ 0, got {self.validation!r}", loc=("validation",)
            )
        if not (isinstance(self.candidates, int) and self.candidates >= 1):
            raise InvalidInput("candidates must be an integer ≥ 1", loc=("candidates",))
        layer_radii(self.r_min, self.r_max, self.layers)
        if len(self.markers) == 0:
            raise InvalidInput("at least one marker offset is required", loc=("markers",))
        for i, m in enumerate(self.markers):
            a = np.asarray(m, dtype=float)
            if a.shape != (3,) or not np.all(np.isfinite(a)):
                raise InvalidInput(
                    "a marker offset is 3 finite numbers (m, tool frame)", loc=("markers", i)
                )
        if self.marker_names is not None and len(self.marker_names) != len(self.markers):
            raise InvalidInput("one marker name per marker offset", loc=("marker_names",))
        if self.axis is not None:
            _unit(self.axis, "axis")


# ------------------------------------------------------------------------------------- result
@dataclass(frozen=True, eq=False)
class PlannedPose:
    """One pose of a plan (SI).

    ``pose_id`` (``T001``…, validation ``V001``…); ``set``: ``"train"`` or ``"validation"``;
    ``q`` (n,) in rad (m for prismatic joints); ``target`` (3,) base frame, m (for random and
    optimal poses the tool point of ``q``); ``predicted`` (3,) the tool point by Pinocchio FK,
    m; ``layer``: 1-based layer (1 = outermost) or the shell band a random pose falls in, None
    outside; ``reachable``; ``manipulability`` ``sqrt(det(J Jᵀ))`` (m³ for revolute arms);
    ``error`` ``|predicted − target|`` (m); ``replaced_target``: the original target when the
    ``nearest`` policy replaced it; ``reason``: why a pose is unreachable (``""`` otherwise).
    Unreachable poses are reported, never commanded (:meth:`SamplingPlan.to_csv` leaves them out).
    """

    pose_id: str
    set: Literal["train", "validation"]
    q: FloatArray
    target: FloatArray
    predicted: FloatArray
    layer: int | None
    reachable: bool
    manipulability: float
    error: float
    replaced_target: FloatArray | None = None
    reason: str = ""


@dataclass(frozen=True)
class LayerCount:
    """Per layer: radius (m), the allocated count, how many are reachable as planned, how many
    were replaced by the nearest reachable point, and how many were dropped."""

    layer: int
    radius: float
    allocated: int
    reachable: int
    replaced: int
    dropped: int


@dataclass(frozen=True)
class PlanIdentifiability:
    """How well the training poses identify the error model (the problem's identifiability).

    ``condition_number`` and ``o1`` (``(σ1···σL)^(1/L)/√m``) of the column-scaled
    identification Jacobian at nominal; ``rank`` of ``n_parameters``; ``unidentifiable`` names.
    """

    error_model: str
    frame: str
    markers: int
    rank: int
    n_parameters: int
    condition_number: float
    o1: float
    unidentifiable: tuple[str, ...]


@dataclass(frozen=True, eq=False)
class PlanSummary:
    """Counts and figures of a plan (SI)."""

    strategy: str
    requested: int
    train: int
    validation: int
    reachable: int
    unreachable: tuple[str, ...]
    replaced: tuple[str, ...]
    allocation: tuple[int, ...]
    rounding: str
    radii: FloatArray
    layers: tuple[LayerCount, ...]
    hemisphere: Hemisphere | None
    survey: tuple[HemisphereReach, ...]
    shell_centre: FloatArray | None
    identifiability: PlanIdentifiability | None
    min_manipulability: float
    ik_tolerance: float
    elapsed_s: float
    notes: tuple[str, ...] = ()


def _pt(v: FloatArray | None, s: float) -> list[float] | None:
    return None if v is None else [float(x / s) for x in v]


@dataclass(frozen=True, eq=False)
class SamplingPlan:
    """A sampling plan: poses to command, in order (train, then validation), and a summary."""

    robot: str
    joint_names: tuple[str, ...]
    joint_kinds: tuple[str, ...]
    options: PlanOptions
    poses: tuple[PlannedPose, ...]
    summary: PlanSummary

    def select(
        self, which: str = "train", *, reachable_only: bool = True
    ) -> tuple[PlannedPose, ...]:
        """Poses of one set (``"train"``, ``"validation"`` or ``"all"``)."""
        return tuple(
            p
            for p in self.poses
            if (which == "all" or p.set == which) and (p.reachable or not reachable_only)
        )

    def q(self, which: str = "train") -> FloatArray:
        """Joint configurations (k, n) of the reachable poses of one set (rad / m)."""
        sel = self.select(which)
        return _readonly(np.array([p.q for p in sel]).reshape(len(sel), len(self.joint_names)))

    def _joint_scales(self, angle_unit: str, length_unit: str) -> FloatArray:
        a, m = angle_scale(angle_unit), length_scale(length_unit)
        return np.array([a if k == "revolute" else m for k in self.joint_kinds])

    def to_json(self, angle_unit: str = "deg", length_unit: str = "mm") -> dict[str, Any]:
        """JSON-safe dict; joint values in ``angle_unit`` (prismatic in ``length_unit``),
        positions in ``length_unit``; the units are named in the output."""
        ls = length_scale(length_unit)
        js = self._joint_scales(angle_unit, length_unit)
        s = self.summary
        o = self.options
        ident = s.identifiability
        hemi = s.hemisphere
        return {
            "robot": self.robot,
            "strategy": s.strategy,
            "units": {"angle": angle_unit, "length": length_unit},
            "joint_names": list(self.joint_names),
            "options": {
                "points": o.points,
                "layers": o.layers,
                "r_min": o.r_min / ls,
                "r_max": o.r_max / ls,
                "attenuation": o.attenuation,
                "rounding": o.rounding,
                "validation": o.validation,
                "validation_strategy": o.validation_strategy,
                "unreachable": o.unreachable,
                "shell": o.shell,
                "candidates": o.candidates,
                "criterion": o.criterion,
                "configuration": o.configuration,
                "frame": o.frame,
                "seed": o.seed,
                "markers": [_pt(np.asarray(m), ls) for m in o.markers],
            },
            "summary": {
                "requested": s.requested,
                "train": s.train,
                "validation": s.validation,
                "reachable": s.reachable,
                "unreachable": list(s.unreachable),
                "replaced": list(s.replaced),
                "allocation": list(s.allocation),
                "rounding": s.rounding,
                "radii": [float(r) / ls for r in s.radii],
                "layers": [
                    {
                        "layer": c.layer,
                        "radius": c.radius / ls,
                        "allocated": c.allocated,
                        "reachable": c.reachable,
                        "replaced": c.replaced,
                        "dropped": c.dropped,
                    }
                    for c in s.layers
                ],
                "hemisphere": None
                if hemi is None
                else {
                    "label": hemi.label,
                    "source": hemi.source,
                    "centre": _pt(hemi.centre, ls),
                    "axis": [float(x) for x in hemi.axis],
                },
                "hemisphere_survey": [
                    {
                        "label": h.label,
                        "centre": _pt(np.asarray(h.centre), ls),
                        "axis": list(h.axis),
                        "reachable": h.reachable,
                        "total": h.total,
                    }
                    for h in s.survey
                ],
                "shell_centre": _pt(s.shell_centre, ls),
                "identifiability": None
                if ident is None
                else {
                    "error_model": ident.error_model,
                    "frame": ident.frame,
                    "markers": ident.markers,
                    "rank": ident.rank,
                    "n_parameters": ident.n_parameters,
                    "condition_number": _finite(ident.condition_number),
                    "o1": ident.o1,
                    "unidentifiable": list(ident.unidentifiable),
                },
                "min_manipulability_m3": s.min_manipulability,
                "ik_tolerance_m": s.ik_tolerance,
                "elapsed_s": s.elapsed_s,
                "notes": list(s.notes),
            },
            "poses": [
                {
                    "pose_id": p.pose_id,
                    "set": p.set,
                    "q": [float(v / f) for v, f in zip(p.q, js, strict=True)],
                    "target": _pt(p.target, ls),
                    "predicted": _pt(p.predicted, ls),
                    "layer": p.layer,
                    "reachable": p.reachable,
                    "manipulability_m3": p.manipulability,
                    "error": p.error / ls,
                    "replaced_target": _pt(p.replaced_target, ls),
                    "reason": p.reason,
                }
                for p in self.poses
            ],
        }

    def to_csv(self, angle_unit: str = "deg", *, length_unit: str = "mm") -> str:
        """``pose_id,<joint names>`` for every reachable pose, train then validation, joint
        values in ``angle_unit`` (prismatic joints in ``length_unit``): what a robot program
        reads. Unreachable poses are left out (they are in :meth:`to_json`)."""
        js = self._joint_scales(angle_unit, length_unit)
        lines = [",".join(["pose_id", *self.joint_names])]
        for p in self.select("all"):
            lines.append(
                ",".join([p.pose_id, *(repr(float(v / f)) for v, f in zip(p.q, js, strict=True))])
            )
        return "\n".join(lines) + "\n"


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


# --------------------------------------------------------------------------------- strategies
def _band(distance: FloatArray, radii: FloatArray, r_min: float) -> list[int | None]:
    """Layer band of each distance: layer k when r_{k+1} < d ≤ r_k (r_{m+1} = r_min)."""
    inner = np.append(radii[1:], r_min)
    out: list[int | None] = []
    for d in distance:
        hit = np.flatnonzero((d <= radii + 1e-12) & (d >= inner - 1e-12))
        out.append(int(hit[-1]) + 1 if hit.size else None)
    return out


def random_configurations(
    model: RobotModel,
    count: int,
    rng: np.random.Generator,
    *,
    min_manipulability: float = 0.0,
    p_tool: FloatArray | None = None,
    shell: tuple[FloatArray, float, float] | None = None,
    max_draws: int = 200_000,
) -> FloatArray:
    """``count`` configurations (count, n) uniform within the joint limits (rad / m), kept only
    where the manipulability is ≥ ``min_manipulability`` and, with ``shell = (centre, r_min,
    r_max)`` (m), where the tool point lies in ``r_min ≤ |p − centre| ≤ r_max``. Raises
    :class:`InvalidInput` when fewer than ``count`` pass within ``max_draws`` draws."""
    chain = BatchedChain(model)
    kept: list[FloatArray] = []
    have = drawn = 0
    batch = max(256, 4 * count)
    while have < count and drawn < max_draws:
        Q = np.asarray(model.random_configurations(batch, rng), dtype=float)
        drawn += batch
        P, J = chain.evaluate(Q, p_tool)
        ok = manipulability(J) >= min_manipulability
        if shell is not None:
            d = np.linalg.norm(P - shell[0], axis=1)
            ok &= (d >= shell[1]) & (d <= shell[2])
        take = Q[ok][: count - have]
        kept.append(take)
        have += take.shape[0]
    if have < count:
        where = (
            ""
            if shell is None
            else (f" with the tool point {shell[1]:.4g}–{shell[2]:.4g} m from the centre")
        )
        raise InvalidInput(
            f"only {have} of {count} random configurations within the joint limits{where} and "
            f"above the manipulability threshold in {drawn} draws; widen the shell",
            loc=("r_min",),
        )
    return np.vstack(kept)


def _resolve_error_model(model: RobotModel, error_model: Any) -> Any:
    if error_model is None:
        return "dh" if getattr(model, "dh", None) is not None else "joint-placement"
    return error_model


def _measurements(model: RobotModel, q: FloatArray, options: PlanOptions):
    """Noise-free measurements of the markers at q (nominal robot; points in the base frame)."""
    from .measurements import MeasurementSet

    T = np.asarray(model.fk(q), dtype=float).reshape(-1, 4, 4)
    offs = np.asarray(options.markers, dtype=float)
    pts = np.einsum("mij,kj->mki", T[:, :3, :3], offs) + T[:, None, :3, 3]
    names = options.marker_names
    if names is None:
        names = ("marker",) if len(offs) == 1 else tuple(f"m{i + 1}" for i in range(len(offs)))
    return MeasurementSet.create(
        model.joint_names, q, pts, frame=options.frame, markers=list(names)
    )


def plan_identifiability(
    model: RobotModel, q: FloatArray, options: PlanOptions
) -> PlanIdentifiability:
    """Identifiability of the error model from the poses q (m, n) with the plan's markers."""
    from .problem import build_problem

    em = _resolve_error_model(model, options.error_model)
    prob = build_problem(model, _measurements(model, q, options), error_model=em)
    ident = prob.identifiability
    kind = em if isinstance(em, str) else str(getattr(em, "kind", em))
    return PlanIdentifiability(
        error_model=kind,
        frame=options.frame,
        markers=len(options.markers),
        rank=int(ident.rank),
        n_parameters=int(ident.n_parameters),
        condition_number=float(ident.condition_number),
        o1=float(ident.o1),
        unidentifiable=tuple(ident.unidentifiable),
    )


def pose_blocks(model: RobotModel, q: FloatArray, options: PlanOptions) -> FloatArray:
    """Per-pose blocks (C, 3k, L) of the column-scaled identification Jacobian at nominal,
    restricted to the identifiable parameters the problem chooses on all C poses."""
    from .problem import build_problem

    em = _resolve_error_model(model, options.error_model)
    prob = build_problem(model, _measurements(model, q, options), error_model=em)
    J = np.asarray(prob.jacobian(prob.x0), dtype=float)
    scale = np.asarray(prob.scales, dtype=float)
    free = np.asarray(prob.free, dtype=bool)
    C = q.shape[0]
    rows = 3 * len(options.markers)
    if J.shape[0] != C * rows:
        raise InvalidInput(
            "the identification Jacobian has an unexpected row count", loc=("markers",)
        )
    return (J[:, free] * scale[free]).reshape(C, rows, int(free.sum()))


def _logdet_gain(Minv: FloatArray, B: FloatArray) -> FloatArray:
    """log det(I + B M⁻¹ Bᵀ) for every block B (C, r, L): the log-det gain of adding it."""
    S = (B @ Minv) @ B.transpose(0, 2, 1) + np.eye(B.shape[1])
    sign, logdet = np.linalg.slogdet(S)
    return np.where(sign > 0, logdet, -np.inf)


def _cond(blocks: FloatArray, idx: Sequence[int]) -> float:
    A = blocks[list(idx)].reshape(-1, blocks.shape[2])
    s = np.linalg.svd(A, compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 0 else math.inf


def _cond_batch(M: FloatArray) -> FloatArray:
    """Condition numbers of J for a stack of information matrices JᵀJ (K, L, L)."""
    ev = np.linalg.eigvalsh(M)
    lo = ev[:, 0]
    return np.where(lo > 0, np.sqrt(ev[:, -1] / np.where(lo > 0, lo, 1.0)), np.inf)


def select_d_optimal(
    blocks: FloatArray, count: int, *, criterion: str = "o1", max_passes: int = 6
) -> list[int]:
    """Choose ``count`` of the C pose blocks (C, r, L): greedy D-optimal growth, then Fedorov
    exchange passes (swap a chosen pose for a candidate when that raises det(JᵀJ)); with
    ``criterion="condition"`` further exchanges that lower the condition number. Deterministic."""
    C, _, L = blocks.shape
    if count > C:
        raise InvalidInput(f"{count} poses requested from a pool of {C}", loc=("candidates",))
    info = np.einsum("cil,cik->clk", blocks, blocks)
    ridge = 1e-9 * max(float(np.trace(info.sum(axis=0))) / max(L, 1), 1e-300)
    M = ridge * np.eye(L)
    chosen: list[int] = []
    free = np.ones(C, dtype=bool)
    for _ in range(count):
        gain = _logdet_gain(np.linalg.inv(M), blocks)
        gain[~free] = -np.inf
        j = int(np.argmax(gain))
        chosen.append(j)
        free[j] = False
        M = M + info[j]
    for _ in range(max_passes):
        swapped = False
        for pos in range(count):
            j = chosen[pos]
            Mm = M - info[j]
            gain = _logdet_gain(np.linalg.inv(Mm), blocks)
            gain[~free] = -np.inf
            c = int(np.argmax(gain))
            g_keep = float(_logdet_gain(np.linalg.inv(Mm), blocks[j : j + 1])[0])
            if gain[c] > g_keep + 1e-9:
                chosen[pos] = c
                free[j], free[c] = True, False
                M = Mm + info[c]
                swapped = True
        if not swapped:
            break
    if criterion == "condition":
        best = _cond(blocks, chosen)
        for _ in range(max_passes):
            improved = False
            for pos in range(count):
                # among the candidates that best keep det (top 64 by gain) for this position,
                # the one giving the lowest condition number (all evaluated at once)
                Mm = M - info[chosen[pos]]
                pool = np.flatnonzero(free)
                gain = _logdet_gain(np.linalg.inv(Mm), blocks[pool])
                cands = pool[np.argsort(-gain, kind="stable")[:64]]
                kappa = _cond_batch(Mm[None] + info[cands])
                k = int(np.argmin(kappa))
                if kappa[k] < best * (1 - 1e-9):
                    c = int(cands[k])
                    free[chosen[pos]], free[c] = True, False
                    chosen[pos], M, best, improved = c, Mm + info[c], float(kappa[k]), True
            if not improved:
                break
    return chosen


def select_per_target(
    blocks: FloatArray,
    groups: Sequence[Sequence[int]],
    start: Sequence[int],
    *,
    criterion: str = "condition",
    max_passes: int = 6,
) -> list[int]:
    """One block per group (a target's alternative IK solutions) maximising det(JᵀJ) by
    coordinate exchange from ``start``; with ``criterion="condition"`` then lowering the
    condition number the same way. ``blocks`` (C, r, L); returns one block index per group."""
    info = np.einsum("cil,cik->clk", blocks, blocks)
    L = blocks.shape[2]
    ridge = 1e-9 * max(float(np.trace(info.sum(axis=0))) / max(L, 1), 1e-300)
    chosen = [int(c) for c in start]
    M = ridge * np.eye(L) + info[chosen].sum(axis=0)
    multi = [g for g in range(len(groups)) if len(groups[g]) > 1]
    for _ in range(max_passes):
        changed = False
        for g in multi:
            Mm = M - info[chosen[g]]
            cand = np.asarray(groups[g])
            gain = _logdet_gain(np.linalg.inv(Mm), blocks[cand])
            c = int(cand[int(np.argmax(gain))])
            keep = float(gain[list(cand).index(chosen[g])])
            if c != chosen[g] and float(np.max(gain)) > keep + 1e-9:
                chosen[g], M, changed = c, Mm + info[c], True
        if not changed:
            break
    if criterion == "condition":
        best = _cond(blocks, chosen)
        k_start = _cond(blocks, start)
        if k_start < best:  # descend from whichever is better conditioned
            chosen, best = [int(c) for c in start], k_start
            M = ridge * np.eye(L) + info[chosen].sum(axis=0)
        for _ in range(max_passes):
            changed = False
            for g in multi:
                cand = np.asarray(groups[g])
                Mm = M - info[chosen[g]]
                kappa = _cond_batch(Mm[None] + info[cand])
                k = int(np.argmin(kappa))
                if int(cand[k]) != chosen[g] and kappa[k] < best * (1 - 1e-9):
                    chosen[g], M, best, changed = (
                        int(cand[k]),
                        Mm + info[cand[k]],
                        float(kappa[k]),
                        True,
                    )
            if not changed:
                break
    return chosen


def _choose_configurations(
    model: RobotModel,
    poses: list[PlannedPose],
    alt: IKResult,
    row: NDArray[np.int64],
    rows_ok: set[int],
    o: PlanOptions,
    p_tool: FloatArray,
) -> list[PlannedPose]:
    """Swap each reachable Fibonacci pose's configuration for the alternative IK solution of
    the same target (``alt`` row ``row[i]`` for the poses in ``rows_ok``) that serves the plan's
    identifiability best (:func:`select_per_target`)."""
    qs: list[FloatArray] = []
    groups: list[list[int]] = []
    start: list[int] = []
    owners: list[int] = []
    for i, p in enumerate(poses):
        if not p.reachable:
            continue
        cands = [np.asarray(p.q)]
        if i in rows_ok and alt.solutions is not None and alt.solved is not None:
            for q in alt.solutions[row[i]][alt.solved[row[i]]]:
                if np.max(np.abs(q - p.q)) > 1e-6 and all(
                    np.max(np.abs(q - c)) > 1e-6 for c in cands
                ):
                    cands.append(np.asarray(q))
        start.append(len(qs))
        groups.append(list(range(len(qs), len(qs) + len(cands))))
        qs.extend(cands)
        owners.append(i)
    if len(owners) == 0 or all(len(g) == 1 for g in groups):
        return poses
    Q = np.array(qs)
    try:
        blocks = pose_blocks(model, Q, o)
    except NotIdentifiable:
        return poses
    chosen = select_per_target(blocks, groups, start, criterion=o.criterion)
    pick = Q[chosen]
    pred = np.asarray(model.positions(pick, p_tool), dtype=float).reshape(-1, 3)
    _, J = BatchedChain(model).evaluate(pick, p_tool)
    w = manipulability(J)
    out = list(poses)
    for k, i in enumerate(owners):
        p = poses[i]
        if chosen[k] == start[k]:
            continue
        out[i] = _pose(
            p.pose_id,
            p.set,
            pick[k],
            p.target,
            pred[k],
            p.layer,
            True,
            w[k],
            p.reason,
            p.replaced_target,
        )
    return out


# ------------------------------------------------------------------------------------- plan
def _pose(
    pid: str,
    which: str,
    q: FloatArray,
    target: FloatArray,
    pred: FloatArray,
    layer: int | None,
    ok: bool,
    w: float,
    reason: str = "",
    replaced: FloatArray | None = None,
) -> PlannedPose:
    return PlannedPose(
        pose_id=pid,
        set=which,  # type: ignore[arg-type]
        q=_readonly(q),
        target=_readonly(target),
        predicted=_readonly(pred),
        layer=layer,
        reachable=bool(ok),
        manipulability=float(w),
        error=float(np.linalg.norm(np.asarray(pred) - np.asarray(target))),
        replaced_target=None if replaced is None else _readonly(replaced),
        reason=reason,
    )


def _fail_unreachable(ids: Sequence[str], where: str, details: Sequence[str]) -> InvalidInput:
    return InvalidInput(
        f"{len(ids)} target(s) unreachable on {where} (policy 'fail'): {', '.join(ids)}",
        errors=[{"loc": ["poses", i], "msg": d} for i, d in zip(ids, details, strict=True)],
    )


def _nearest_replacements(
    model: RobotModel,
    hemi: Hemisphere,
    radius: float,
    count: int,
    used: FloatArray,
    missing: FloatArray,
    p_tool: FloatArray,
    ik: IKOptions,
    seed: int,
) -> list[tuple[FloatArray, FloatArray, FloatArray, float] | None]:
    """For each missing target (M, 3) of one layer, the nearest reachable point of a dense
    Fibonacci pool on the same layer and hemisphere, kept apart from the ``used`` points.

    Returns per missing target ``(point, q, predicted, manipulability)`` or None. Pool points
    are tried nearest first, in growing rings (IK only where needed)."""
    pool = np.asarray(
        fibonacci_hemisphere(max(400, 20 * count), radius, centre=hemi.centre, axis=hemi.axis)
    )
    spacing = 0.5 * radius * math.sqrt(2.0 * math.pi / max(count, 1))
    dist = np.linalg.norm(pool[None, :, :] - missing[:, None, :], axis=2)  # (M, P)
    order = np.argsort(dist, axis=1, kind="stable")
    status = np.zeros(pool.shape[0], dtype=np.int8)  # 0 untried, 1 reachable, -1 not
    sol: dict[int, tuple[FloatArray, FloatArray, float]] = {}
    ring = 48
    from dataclasses import replace

    # the pool is dense: a few restarts per pool point suffice (a neighbour will do)
    ik = replace(ik, restarts=min(3, ik.restarts), first_stage=min(3, ik.restarts))
    for lo in range(0, pool.shape[0], ring):
        # one IK batch per ring: the next `ring` nearest pool points of every missing target
        cand = np.unique(order[:, lo : lo + ring])
        cand = cand[status[cand] == 0]
        if cand.size:
            ans = solve_positions(model, pool[cand], p_tool=p_tool, options=ik, seed=seed + lo)
            status[cand] = np.where(ans.reachable, 1, -1)
            for k in np.flatnonzero(ans.reachable):
                sol[int(cand[k])] = (ans.q[k], ans.positions[k], float(ans.manipulability[k]))
        if all(np.any(status[order[m_i, : lo + ring]] == 1) for m_i in range(len(missing))):
            break
    taken = [np.asarray(u) for u in used]
    out: list[tuple[FloatArray, FloatArray, FloatArray, float] | None] = []
    for m_i in range(missing.shape[0]):
        ok = [int(idx) for idx in order[m_i] if status[idx] == 1]
        pick = next(
            (idx for idx in ok if all(np.linalg.norm(pool[idx] - u) >= spacing for u in taken)),
            ok[0] if ok else None,
        )
        if pick is None:
            out.append(None)
            continue
        status[pick] = -1
        taken.append(pool[pick])
        q, pred, w = sol[pick]
        out.append((pool[pick], q, pred, w))
    return out


def _fibonacci_train(
    model: RobotModel,
    o: PlanOptions,
    radii: FloatArray,
    counts: tuple[int, ...],
    p_tool: FloatArray,
    ik: IKOptions,
    notes: list[str],
) -> tuple[list[PlannedPose], Hemisphere, tuple[HemisphereReach, ...], list[LayerCount]]:
    hemi, survey, ans, targets = choose_hemisphere(
        model, radii, counts, centre=o.centre, axis=o.axis, p_tool=p_tool, ik=ik, seed=o.seed
    )
    _, layer = layered_targets(radii, counts, centre=hemi.centre, axis=hemi.axis)
    ids = [f"T{i + 1:03d}" for i in range(len(targets))]
    bad = [i for i in range(len(targets)) if not ans.reachable[i]]
    if bad and o.unreachable == "fail":
        raise _fail_unreachable(
            [ids[i] for i in bad],
            f"hemisphere {hemi.label}",
            [
                f"layer {layer[i]} target {np.round(targets[i] * 1e3, 3).tolist()} mm: "
                f"{ans.reasons[i]}, closest approach {ans.errors[i] * 1e3:.3f} mm"
                for i in bad
            ],
        )
    poses = [
        _pose(
            ids[i],
            "train",
            ans.q[i],
            targets[i],
            ans.positions[i],
            int(layer[i]),
            bool(ans.reachable[i]),
            ans.manipulability[i],
            ans.reasons[i],
        )
        for i in range(len(targets))
    ]
    replaced = {k: 0 for k in range(1, len(radii) + 1)}
    if bad and o.unreachable == "nearest":
        for k in sorted({int(layer[i]) for i in bad}):
            miss = [i for i in bad if layer[i] == k]
            used = np.array(
                [targets[i] for i in range(len(targets)) if layer[i] == k and ans.reachable[i]]
            ).reshape(-1, 3)
            reps = _nearest_replacements(
                model,
                hemi,
                float(radii[k - 1]),
                counts[k - 1],
                used,
                targets[miss],
                p_tool,
                ik,
                o.seed + k,
            )
            for i, rep in zip(miss, reps, strict=True):
                if rep is None:
                    poses[i] = _pose(
                        ids[i],
                        "train",
                        ans.q[i],
                        targets[i],
                        ans.positions[i],
                        k,
                        False,
                        ans.manipulability[i],
                        "no reachable point on this layer",
                    )
                    continue
                point, q, pred, w = rep
                poses[i] = _pose(ids[i], "train", q, point, pred, k, True, w, replaced=targets[i])
                replaced[k] += 1
        notes.append(
            f"{sum(replaced.values())} unreachable target(s) replaced by the nearest "
            "reachable point of the same layer"
        )
    elif bad:
        notes.append(f"{len(bad)} unreachable target(s) dropped (reported, not commanded)")
    if o.configuration == "observability":
        # every restart on the chosen hemisphere's reachable targets: alternative solutions
        from dataclasses import replace

        ok = [i for i in range(len(targets)) if poses[i].reachable and i not in bad]
        if ok:
            alt = solve_positions(
                model,
                targets[ok],
                p_tool=p_tool,
                options=replace(ik, first_stage=ik.restarts),
                seed=o.seed + 7,
            )
            full = np.zeros(len(targets), dtype=int)
            full[ok] = np.arange(len(ok))
            poses = _choose_configurations(model, poses, alt, full, set(ok), o, p_tool)
    layers = [
        LayerCount(
            layer=k,
            radius=float(radii[k - 1]),
            allocated=counts[k - 1],
            reachable=sum(
                1
                for i, p in enumerate(poses)
                if layer[i] == k and p.reachable and p.replaced_target is None
            ),
            replaced=replaced[k],
            dropped=sum(1 for i, p in enumerate(poses) if layer[i] == k and not p.reachable),
        )
        for k in range(1, len(radii) + 1)
    ]
    return poses, hemi, survey, layers


def _random_set(
    model: RobotModel,
    count: int,
    prefix: str,
    which: str,
    rng: np.random.Generator,
    o: PlanOptions,
    radii: FloatArray,
    shell_c: FloatArray,
    p_tool: FloatArray,
    w_min: float,
    q: FloatArray | None = None,
) -> list[PlannedPose]:
    if q is None:
        shell = (shell_c, o.r_min, o.r_max) if o.shell else None
        q = random_configurations(
            model, count, rng, min_manipulability=w_min, p_tool=p_tool, shell=shell
        )
    pred = np.asarray(model.positions(q, p_tool), dtype=float).reshape(-1, 3)
    _, J = BatchedChain(model).evaluate(q, p_tool)
    w = manipulability(J)
    bands = _band(np.linalg.norm(pred - shell_c, axis=1), radii, o.r_min)
    return [
        _pose(f"{prefix}{i + 1:03d}", which, q[i], pred[i], pred[i], bands[i], True, w[i])
        for i in range(q.shape[0])
    ]


def _fibonacci_validation(
    model: RobotModel,
    o: PlanOptions,
    radii: FloatArray,
    hemi: Hemisphere | None,
    p_tool: FloatArray,
    ik: IKOptions,
    notes: list[str],
) -> list[PlannedPose]:
    """Validation targets half-way between the layers, counts split evenly (outer first)."""
    m = len(radii)
    half = 0.5 * (o.r_max - o.r_min) / m
    mid = radii - half
    counts = [o.validation // m + (1 if k < o.validation % m else 0) for k in range(m)]
    keep = [k for k in range(m) if counts[k] > 0]
    if hemi is None:
        hemi, _, _, _ = choose_hemisphere(
            model,
            mid[keep],
            [counts[k] for k in keep],
            centre=o.centre,
            axis=o.axis,
            p_tool=p_tool,
            ik=ik,
            seed=o.seed + 101,
        )
    targets, layer = layered_targets(
        mid[keep], [counts[k] for k in keep], centre=hemi.centre, axis=hemi.axis
    )
    # rotate the validation points half a golden turn so they do not repeat training azimuths
    R = hemisphere_frame(hemi.axis)
    ang = math.pi / GOLDEN_RATIO
    Rz = np.array(
        [[math.cos(ang), -math.sin(ang), 0], [math.sin(ang), math.cos(ang), 0], [0, 0, 1.0]]
    )
    targets = hemi.centre + (targets - hemi.centre) @ R @ Rz.T @ R.T
    ans = solve_positions(model, targets, p_tool=p_tool, options=ik, seed=o.seed + 202)
    ids = [f"V{i + 1:03d}" for i in range(len(targets))]
    bad = [i for i in range(len(targets)) if not ans.reachable[i]]
    if bad and o.unreachable == "fail":
        raise _fail_unreachable(
            [ids[i] for i in bad],
            f"hemisphere {hemi.label} (validation)",
            [ans.reasons[i] for i in bad],
        )
    if bad:
        notes.append(f"{len(bad)} validation target(s) unreachable: reported, not commanded")
    band = [int(np.asarray(keep)[lk - 1]) + 1 for lk in layer]
    return [
        _pose(
            ids[i],
            "validation",
            ans.q[i],
            targets[i],
            ans.positions[i],
            band[i],
            bool(ans.reachable[i]),
            ans.manipulability[i],
            ans.reasons[i],
        )
        for i in range(len(targets))
    ]


def build_plan(model: RobotModel, options: PlanOptions | None = None) -> SamplingPlan:
    """Build a sampling plan for ``model`` (see :class:`PlanOptions`; SI).

    Fibonacci: allocation (eq 18) over the layers (eq 17), Fibonacci targets (eqs 19–21) on the
    hemisphere of :func:`choose_hemisphere`, IK, the unreachable policy. Random: uniform joint
    configurations (optionally in the shell). Optimal: :func:`select_d_optimal` over a pool of
    ``candidates`` random poses, on the identification Jacobian of the error model. Then the
    validation poses and the identifiability of the training poses.
    """
    t0 = time.perf_counter()
    o = options or PlanOptions()
    radii = np.asarray(layer_radii(o.r_min, o.r_max, o.layers))
    p_tool = np.asarray(o.markers[0], dtype=float)
    w_min = o.ik.min_manipulability
    if w_min is None:
        from .ik import reference_manipulability

        w_min = o.ik.relative_manipulability * reference_manipulability(
            model, samples=o.ik.reference_samples, seed=o.seed, p_tool=p_tool
        )
    ik = _replace_ik(o.ik, w_min)
    streams = np.random.SeedSequence(o.seed).spawn(3)
    rng_train, rng_val, rng_pool = (np.random.default_rng(s) for s in streams)
    notes: list[str] = []
    hemi: Hemisphere | None = None
    survey: tuple[HemisphereReach, ...] = ()
    counts: tuple[int, ...] = ()
    given_c = resolve_centre(model, o.centre)
    shell_c = given_c[0] if given_c is not None else np.zeros(3)
    if o.strategy == "fibonacci":
        counts = allocate(o.points, o.layers, o.attenuation, o.rounding)
        train, hemi, survey, layer_counts = _fibonacci_train(
            model, o, radii, counts, p_tool, ik, notes
        )
        shell_c = np.asarray(hemi.centre)
        best = max(survey, key=lambda h: h.reachable)
        if best.reachable < best.total:
            notes.append(
                f"no surveyed hemisphere reaches all {best.total} targets at these radii; the best,"
                f" {best.label}, reaches {best.reachable}"
            )
        if sum(counts) != o.points:
            notes.append(
                f"rounding {o.rounding!r} allocates {sum(counts)} points for the "
                f"{o.points} requested"
            )
    else:
        if o.strategy == "random":
            train = _random_set(
                model, o.points, "T", "train", rng_train, o, radii, shell_c, p_tool, w_min
            )
        else:
            shell = (shell_c, o.r_min, o.r_max) if o.shell else None
            pool = random_configurations(
                model,
                max(o.candidates, o.points),
                rng_pool,
                min_manipulability=w_min,
                p_tool=p_tool,
                shell=shell,
            )
            idx = select_d_optimal(pose_blocks(model, pool, o), o.points, criterion=o.criterion)
            train = _random_set(
                model,
                o.points,
                "T",
                "train",
                rng_train,
                o,
                radii,
                shell_c,
                p_tool,
                w_min,
                q=pool[idx],
            )
            notes.append(
                f"{o.points} poses chosen from {pool.shape[0]} candidates "
                f"(criterion {o.criterion!r})"
            )
        bands = [p.layer for p in train]
        layer_counts = [
            LayerCount(
                layer=k,
                radius=float(radii[k - 1]),
                allocated=0,
                reachable=sum(1 for b in bands if b == k),
                replaced=0,
                dropped=0,
            )
            for k in range(1, o.layers + 1)
        ]
    if o.validation == 0:
        val: list[PlannedPose] = []
    elif o.validation_strategy == "random":
        val = _random_set(
            model, o.validation, "V", "validation", rng_val, o, radii, shell_c, p_tool, w_min
        )
    else:
        val = _fibonacci_validation(model, o, radii, hemi, p_tool, ik, notes)
    q_train = np.array([p.q for p in train if p.reachable]).reshape(-1, model.n_dof)
    ident = None
    try:
        ident = plan_identifiability(model, q_train, o) if q_train.shape[0] else None
    except NotIdentifiable as exc:
        notes.append(f"identifiability not computed: {exc}")
    poses = tuple(train + val)
    summary = PlanSummary(
        strategy=o.strategy,
        requested=o.points,
        train=sum(1 for p in train if p.reachable),
        validation=sum(1 for p in val if p.reachable),
        reachable=sum(1 for p in poses if p.reachable),
        unreachable=tuple(p.pose_id for p in poses if not p.reachable),
        replaced=tuple(p.pose_id for p in poses if p.replaced_target is not None),
        allocation=counts,
        rounding=o.rounding,
        radii=_readonly(radii),
        layers=tuple(layer_counts),
        hemisphere=hemi,
        survey=survey,
        shell_centre=_readonly(shell_c),
        identifiability=ident,
        min_manipulability=float(w_min),
        ik_tolerance=ik.tolerance,
        elapsed_s=time.perf_counter() - t0,
        notes=tuple(notes),
    )
    return SamplingPlan(
        robot=model.name,
        joint_names=tuple(model.joint_names),
        joint_kinds=tuple(j.kind for j in model.joints),
        options=o,
        poses=poses,
        summary=summary,
    )


def _replace_ik(ik: IKOptions, w_min: float) -> IKOptions:
    from dataclasses import replace

    return replace(ik, min_manipulability=float(w_min))
